"""`graspsim sensitivity`: the benchmark's own calibration curves.

The ground-truth grasp (`oracle-spoiled`, graspsim_policies/baselines.py) is spoiled on purpose by a known amount along
one axis at a time (rotation, centre shift in a direction drawn from the attempt's seed, opening too narrow or
too wide), N attempts per point.  The curves say how the score responds to the kind of error a network
makes: how far off a grasp may be and still count, and so what a difference between two success rates means.
The opening error is relative to the oracle's opening (the target's narrowest extent plus a 2 cm margin; the
executor pre-shapes the jaws `ExecutionConfig.opening_margin_m` wider still, 1 cm by default), so at −3 cm the
jaws open to the object's own width and below that they come down on it.

Every point is an ordinary run directory, `OUT/<axis>/<value>/`, so an interrupted sweep resumes through the
journal, and every point runs the same attempts (seed, index): the points are paired, and a difference
between two of them is the error's effect, not another draw of scenes.  The sweep writes
`OUT/sensitivity.json` and `OUT/sensitivity.png`; `sensitivity_report` and `plot_sensitivity` build them from
the points' summaries alone, so they can be rebuilt from finished runs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import graspsim
from graspsim.atomic import replacing, write_json
from graspsim.config import AttemptConfig
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef
from graspsim.protocol.request import RunRequest

POLICY = "oracle-spoiled"
PROTOCOL = "sensitivity"
REPORT_FILE = "sensitivity.json"
PLOT_FILE = "sensitivity.png"


@dataclass(frozen=True)
class Axis:
    """One way to spoil the grasp: the policy argument it sets, the unit its values are written in."""

    name: str
    argument: str  # SpoiledOraclePolicy's keyword
    unit: str
    per_unit: float  # the argument's value for one unit (cm -> m: 0.01)
    low: float
    high: float
    default_points: tuple[float, ...]
    label: str

    def argument_value(self, value: float) -> float:
        """The policy argument for a value in the axis's unit (the JSON and the folders keep the unit's)."""
        return round(value * self.per_unit, 9)


AXES: dict[str, Axis] = {
    a.name: a
    for a in (
        Axis("rotation", "rotation_deg", "deg", 1.0, 0.0, 90.0, (0, 10, 20, 30, 45, 60, 90), "rotation error (°)"),
        Axis("shift", "shift_m", "cm", 0.01, 0.0, 10.0, (0, 0.5, 1, 1.5, 2, 3, 4), "centre shift (cm)"),
        Axis(
            "opening",
            "opening_error_m",
            "cm",
            0.01,
            -10.0,
            10.0,
            (-5, -4, -3, -2, -1, 0, 1, 2, 4),
            "opening error (cm; < 0 too narrow)",
        ),
    )
}


def default_points() -> dict[str, tuple[float, ...]]:
    return {name: tuple(float(v) for v in axis.default_points) for name, axis in AXES.items()}


def parse_points(texts: Sequence[str], source: str = "--points") -> dict[str, tuple[float, ...]]:
    """`AXIS=V1,V2,...` (repeatable) in the axis's unit; axes not named keep their default points."""
    points = default_points()
    for text in texts:
        name, sep, raw = text.partition("=")
        name = name.strip()
        if name not in AXES:
            raise SpecError("command line", source, text, f"unknown axis {name!r}; axes: {', '.join(AXES)}")
        axis = AXES[name]
        try:
            values = tuple(float(v) for v in raw.split(",") if v.strip())
        except ValueError:
            raise SpecError("command line", source, text, f"expected {name}=V1,V2,... (numbers, {axis.unit})") from None
        if not sep or not values:
            raise SpecError("command line", source, text, f"expected {name}=V1,V2,... (numbers, {axis.unit})")
        bad = [v for v in values if not axis.low <= v <= axis.high]  # nan fails both comparisons
        if bad:
            raise SpecError(
                "command line", source, text, f"{name} values must lie in [{axis.low:g}, {axis.high:g}] {axis.unit}"
            )
        points[name] = tuple(sorted(set(values)))
    return points


def value_text(value: float) -> str:
    """A point's value as its folder name and label: 10, 0.5, -3."""
    return f"{value:g}"


@dataclass(frozen=True)
class SensitivityRequest:
    config: AttemptConfig
    attempts: int = 100
    seed: int = 0
    points: Mapping[str, tuple[float, ...]] = field(default_factory=default_points)

    def point(self, axis: str, value: float) -> RunRequest:
        """The run of one point: the spoiled oracle with this axis's error, the same seed as every point."""
        ref = PolicyRef(POLICY, ((AXES[axis].argument, AXES[axis].argument_value(value)),))
        return RunRequest(self.config, ref, self.attempts, self.seed, protocol=PROTOCOL)

    def each_point(self) -> Iterator[tuple[str, float]]:
        for axis, values in self.points.items():
            for value in values:
                yield axis, value


PointDone = Callable[[str, float, dict[str, Any]], None]


def run_sensitivity(
    request: SensitivityRequest,
    out_dir: str | Path,
    workers: int = 1,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    on_point: PointDone | None = None,
    backend: Any = None,
) -> dict[str, Any]:
    """Run (or resume) every point into out_dir/<axis>/<value>/, then write sensitivity.json and .png.
    backend: where the attempts run (its caller closes it), else a kept-Rig backend of `workers`."""
    from graspsim.protocol.backends import kept_rig_backend
    from graspsim.protocol.runner import run_protocol

    out = Path(out_dir)
    own = backend is None
    backend = kept_rig_backend(workers) if own else backend  # every point has the same config: one scene
    summaries: dict[str, list[tuple[float, dict[str, Any]]]] = {axis: [] for axis in request.points}
    try:
        for axis, value in request.each_point():
            point_dir = out / axis / value_text(value)
            summary = run_protocol(request.point(axis, value), point_dir, on_record=on_record, backend=backend)
            summaries[axis].append((value, summary))
            if on_point:
                on_point(axis, value, summary)
    finally:
        if own:
            backend.close()
    report = sensitivity_report(summaries, request.config, request.attempts, request.seed)
    write_json(out / REPORT_FILE, report)  # whole or not at all (graspsim.atomic), as the plot below
    plot_sensitivity(report, out / PLOT_FILE)
    return report


def _falls_within_intervals(points: list[dict[str, Any]]) -> bool:
    """Whether the curve falls as the error grows, within the intervals: walking away from the smallest
    |error| on each side, no point's rate is above the upper Wilson bound of the point before it."""
    centre = min(range(len(points)), key=lambda k: abs(points[k]["value"]))
    sides = (points[centre:], points[centre::-1])
    return all(b["rate"] <= a["ci95"][1] for side in sides for a, b in zip(side, side[1:], strict=False))


def _point_row(value: float, summary: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "value": value,
        "attempts": summary["attempts"],
        "successes": summary["successes"],
        "rate": summary["success_rate"],
        "ci95": list(summary["ci95"]),
        "outcomes": {k: n for k, n in summary["outcomes"].items() if n},
    }


def sensitivity_report(
    summaries: Mapping[str, Sequence[tuple[float, Mapping[str, Any]]]],
    config: AttemptConfig,
    attempts: int,
    seed: int,
) -> dict[str, Any]:
    """sensitivity.json from the points' run summaries ({axis: [(value, summary.json), ...]}): per axis its
    points (value, attempts, successes, rate, Wilson ci95, outcome counts), in increasing value."""
    axes = {}
    for name, rows in summaries.items():
        axis = AXES[name]
        points = [_point_row(value, summary) for value, summary in sorted(rows, key=lambda r: r[0])]
        scored = [p for p in points if p["rate"] is not None]
        axes[name] = {
            "argument": axis.argument,
            "unit": axis.unit,
            "label": axis.label,
            "points": points,
            "falls_within_ci95": _falls_within_intervals(scored) if scored else None,
        }
    return {
        "protocol": PROTOCOL,
        "policy": POLICY,
        "graspsim_version": graspsim.__version__,
        "objects": config.scene.objects,
        "robot": config.scene.robot,
        "layout": config.scene.layout,
        "attempts_per_point": attempts,
        "seed": seed,
        "config": config.to_dict(),
        "axes": axes,
    }


def plot_sensitivity(report: Mapping[str, Any], path: str | Path) -> Path:
    """One panel per axis: success rate against the error, the Wilson 95 % intervals as error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = report["axes"]
    fig, panels = plt.subplots(1, len(axes), figsize=(4.2 * len(axes), 3.8), squeeze=False, sharey=True)
    for panel, (name, axis) in zip(panels[0], axes.items(), strict=True):
        points = [p for p in axis["points"] if p["rate"] is not None]
        x = [p["value"] for p in points]
        y = [100 * p["rate"] for p in points]
        below = [100 * (p["rate"] - p["ci95"][0]) for p in points]
        above = [100 * (p["ci95"][1] - p["rate"]) for p in points]
        panel.errorbar(x, y, yerr=[below, above], fmt="o-", capsize=3, color="tab:blue", ecolor="tab:gray")
        panel.set_xlabel(axis["label"])
        panel.set_title(name)
        panel.set_ylim(-3, 103)
        panel.grid(alpha=0.3)
    panels[0][0].set_ylabel("success rate (%), Wilson 95 % CI")
    title = (
        f"graspsim sensitivity: the ground-truth grasp spoiled on purpose; objects {Path(report['objects']).stem}, "
        f"robot {report['robot']}, {report['layout']}, N = {report['attempts_per_point']} per point"
    )
    fig.suptitle("\n".join([title, *_other_settings(report)]))
    fig.tight_layout()
    path = Path(path)
    try:
        with replacing(path) as tmp:  # the temporary name keeps .png: matplotlib picks the format by it
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path


def _other_settings(report: Mapping[str, Any]) -> list[str]:
    """A line naming every other config field that is not its default (the light, the grip force, a shake),
    so two figures of different set-ups never look alike; none where there is nothing to say."""
    from graspsim.report.summary import config_differences

    named = {"objects", "robot", "layout"}
    rest = [f"{name} {value}" for name, value in config_differences(report["config"]) if name not in named]
    return [f"not default: {', '.join(rest)}"] if rest else []


def format_report(report: Mapping[str, Any]) -> str:
    """The curves as a table: one line per point."""
    lines = [f"{'axis':<10}{'error':>8}  {'success':>9}  {'rate':>7}  95 % CI     outcomes"]
    for name, axis in report["axes"].items():
        for p in axis["points"]:
            rate = "-" if p["rate"] is None else f"{100 * p['rate']:.1f}%"
            ci = f"{100 * p['ci95'][0]:.0f}-{100 * p['ci95'][1]:.0f} %"
            others = ", ".join(f"{k} {n}" for k, n in p["outcomes"].items() if k != "success")
            error = f"{value_text(p['value'])} {axis['unit']}"
            row = f"{name:<10}{error:>8}  {p['successes']:>4}/{p['attempts']:<4}  {rate:>7}  {ci:<11} {others}"
            lines.append(row.rstrip())
    return "\n".join(lines)


__all__ = [
    "AXES",
    "PLOT_FILE",
    "POLICY",
    "REPORT_FILE",
    "Axis",
    "SensitivityRequest",
    "default_points",
    "format_report",
    "parse_points",
    "plot_sensitivity",
    "run_sensitivity",
    "sensitivity_report",
]
