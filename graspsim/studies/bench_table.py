"""`graspsim bench`'s tables: the result dict as the lines the command prints."""

from __future__ import annotations

from typing import Any


def _cell(value: Any, width: int, digits: int = 1) -> str:
    if value is None:
        return f"{'-':>{width}}"
    if isinstance(value, float):
        return f"{value:>{width}.{digits}f}"
    return f"{value!s:>{width}}"


def _machine_lines(m: dict[str, Any]) -> list[str]:
    load = " ".join(f"{x:g}" for x in m["load_average_at_start"] or [])
    return [
        f"machine: {m['cpu_model']}, {m['cpus_usable']} of {m['cpu_count']} CPUs usable, load {load} at start",
        f"  python {m['python']}, mujoco {m['mujoco']}, numpy {m['numpy']}, torch {m['torch']}, "
        f"MUJOCO_GL={m['mujoco_gl']} ({m.get('gl_renderer') or 'renderer not read'}), {m['date']}",
    ]


def _phase_lines(p: dict[str, Any]) -> list[str]:
    d = p["decomposition"]
    lines = [
        f"scene build {p['scene_build_s']:.2f} s, policy load {p['policy_load_s']:.2f} s "
        f"(CoACD runs {d['coacd_runs']}, cache hits {d['cache_hits']})",
        f"{'phase':<14}{'median ms':>10}{'p90 ms':>9}{'max ms':>9}{'n':>5}",
    ]
    for phase, s in p["phases"].items():
        lines.append(f"{phase:<14}{_cell(s['median_ms'], 10)}{_cell(s['p90_ms'], 9)}{_cell(s['max_ms'], 9)}{s['n']:>5}")
    categories = ", ".join(f"{k} {v}" for k, v in p["categories"].items())
    lines.append(f"{p['attempts']} attempts, {p['attempts_per_s']} attempts/s in one process: {categories}")
    return lines


def _floor_lines(f: dict[str, Any]) -> list[str]:
    extra = f"{'harness mj ms':>14}{'steps':>7}" if f["harness_physics"] else ""
    lines = [
        "physics floor: the same grasp on a model with only the robot, the gripper and the object (mj_step time)",
        f"{'phase':<14}{'harness ms':>11}{'floor ms':>9}{'overhead':>9}{'ratio':>7}{'sim s':>7}{'steps':>7}{extra}",
    ]
    for phase, r in f["phases"].items():
        line = (
            f"{phase:<14}{_cell(r['harness_ms'], 11)}{_cell(r['floor_ms'], 9)}{_cell(r['overhead_ms'], 9)}"
            f"{_cell(r['ratio'], 7)}{_cell(r['sim_s'], 7, 2)}{_cell(r['floor_steps'], 7, 0)}"
        )
        if f["harness_physics"]:
            line += f"{_cell(r.get('harness_mj_step_ms'), 14)}{_cell(r.get('harness_steps'), 7, 0)}"
        lines.append(line)
    note = "" if f["harness_physics"] else "; the records carry no `physics`: harness mj_step time not shown"
    lines.append(
        f"{f['replayed']} attempts replayed ({f['not_replayed']} executed no grasp) on {f['floor_rigs']} floor rigs "
        f"(built in {f['floor_build_s']:.2f} s); the floor steps {f['floor_steps_per_s']} steps/s{note}"
    )
    return lines


_RENDER_COLUMNS = (
    ("rgb", "rgb"),
    ("depth", "depth"),
    ("rgb_depth", "rgb+d"),
    ("depth_only", "d only"),
    ("segmentation", "seg"),
    ("colour_model", "colour"),
    ("depth_noise", "noise"),
    ("attempt_capture", "attempt"),
)


def _render_lines(r: dict[str, Any]) -> list[str]:
    head = "".join(f"{title:>8}" for _, title in _RENDER_COLUMNS)
    lines = [
        f"render: median ms of {r['repeats']} (GL renderer {r['gl_renderer'] or 'not read'}); "
        "attempt: the Rig's whole RGB-D capture (with the look's passes and artefacts); total: rgb+d + colour + noise",
        f"{'camera':<11}{'size':>9}{head}{'total':>8}",
    ]
    for row in r["rows"]:
        cells = "".join(_cell((row[key] or {}).get("median_ms"), 8) for key, _ in _RENDER_COLUMNS)
        size = f"{row['width']}x{row['height']}"
        lines.append(f"{row['camera']:<11}{size:>9}{cells}{_cell(row['capture_and_models_ms'], 8)}")
    return lines


def _worker_lines(w: dict[str, Any]) -> list[str]:
    s = w["start"]

    def mb(kb: int | None) -> str:
        return "-" if kb is None else f"{kb / 1024:.0f} MB"

    lines = [
        f"one worker: start-up {s['startup_s']:.2f} s (interpreter and imports {s['interpreter_and_imports_s']:.2f}, "
        f"set-up {s['worker_setup_s']:.2f}, rig {s['rig_build_s']:.2f}, policy {s['policy_load_s']:.2f})",
        f"  resident {mb(s['rss_after_build_kb'])} built, {mb(s['rss_after_attempts_kb'])} after {s['attempts']} "
        f"attempts (peak {mb(s['peak_rss_kb'])})",
        f"{'backend':<8}{'workers':<9}{'attempts':>9}{'wall s':>8}{'per s':>8}{'steady/s':>9}{'speedup':>8}"
        f"{'steady':>8}",
    ]
    for t in w["throughput"]:
        lines.append(
            f"{t.get('backend', 'local'):<8}{t['workers']:<9}{t['attempts']:>9}{_cell(t['wall_s'], 8, 2)}"
            f"{_cell(t['attempts_per_s'], 8, 2)}"
            f"{_cell(t['steady_attempts_per_s'], 9, 2)}{_cell(t['speedup'], 8, 2)}{_cell(t['steady_speedup'], 8, 2)}"
        )
    return lines


def format_bench(result: dict[str, Any]) -> str:
    """The bench's dict as readable tables, one block per section measured."""
    blocks = []
    for key, lines in (
        ("machine", _machine_lines),
        ("phases", _phase_lines),
        ("floor", _floor_lines),
        ("render", _render_lines),
        ("workers", _worker_lines),
    ):
        if key in result:
            blocks.append("\n".join(lines(result[key])))
    if result.get("skipped"):
        blocks.append(f"skipped: {', '.join(result['skipped'])}")
    return "\n\n".join(blocks)


__all__ = ["format_bench"]
