"""`graspsim bench`: the structure of its numbers, their counts, and that the physics floor replays the same
grasp (same phases, about the same simulated steps) on a model holding only the robot, gripper and object.

Tiny attempt counts; no assertion on any time beyond "it was measured" (speed is the bench's to show)."""

from __future__ import annotations

import json

import pytest

from graspsim.cli import main
from graspsim.config import AttemptConfig
from graspsim.errors import SpecError
from graspsim.grasp import GraspPose
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.sensors.camera import CAMERAS
from graspsim.studies.bench import (
    BENCH_SECTIONS,
    BenchRequest,
    PhysicsFloor,
    booked_physics,
    execution_phases,
    format_bench,
    measure_render,
    measure_workers,
    parse_skip,
    run_bench,
    worker_counts,
)

ORACLE = PolicyRef("oracle", ())
STEP_TOLERANCE = 0.1  # the floor's object settles on nominal properties first: a few steps of stall may differ


@pytest.fixture(scope="module")
def bench() -> dict:
    """Phases, floor and machine of three oracle attempts (render and workers have their own tests)."""
    request = BenchRequest(AttemptConfig(), ORACLE, attempts=3, skip=frozenset({"render", "workers"}))
    return run_bench(request)


def _positive(value: object) -> bool:
    return isinstance(value, (int, float)) and value > 0


@pytest.mark.slow  # bench: a bench of three attempts
def test_phases_has_every_phase_of_every_attempt(bench):
    phases = bench["phases"]
    assert phases["attempts"] == 3 and sum(phases["categories"].values()) == 3
    expected = ["reset", "render", "policy", "plan", "open", "pregrasp", "descend", "close", "lift", "hold", "total"]
    assert list(phases["phases"]) == expected  # the oracle's grasps run every phase, in this order
    for phase, spread in phases["phases"].items():
        assert spread["n"] == 3, phase
        assert _positive(spread["median_ms"]), phase
        assert spread["median_ms"] <= spread["p90_ms"] <= spread["max_ms"], phase
    total = phases["phases"]["total"]["median_ms"]
    assert total >= phases["phases"]["hold"]["median_ms"]
    assert _positive(phases["scene_build_s"]) and _positive(phases["attempts_per_s"])


@pytest.mark.slow  # bench
def test_floor_replays_the_same_phases_and_steps(bench):
    floor = bench["floor"]
    assert floor["replayed"] == 3 and floor["not_replayed"] == 0
    assert floor["harness_physics"] is True  # every record carries `physics`
    assert floor["floor_rigs"] == len({a["target"] for a in floor["per_attempt"]})
    for attempt in floor["per_attempt"]:
        assert attempt["floor_phases"] == attempt["harness_phases"], attempt
        assert attempt["floor_phase_reached"] == attempt["harness_phase_reached"] == "done", attempt
        assert attempt["harness_steps"] > 1000  # the oracle's grasp: several simulated seconds at 2 ms
        assert abs(attempt["floor_steps"] - attempt["harness_steps"]) <= STEP_TOLERANCE * attempt["harness_steps"]
    stepped = ["reset", "open", "pregrasp", "descend", "close", "lift", "hold"]
    assert list(floor["phases"]) == [*stepped, "total"]  # render, policy and plan step no physics
    total = floor["phases"]["total"]
    assert total["floor_steps"] == pytest.approx(sum(floor["phases"][p]["floor_steps"] for p in stepped), rel=0.1)
    for phase, row in floor["phases"].items():
        assert row["n"] == 3, phase
        assert _positive(row["floor_ms"]) and _positive(row["harness_ms"]), phase
        assert row["overhead_ms"] == pytest.approx(row["harness_ms"] - row["floor_ms"], abs=2e-3), phase
        assert row["sim_s"] == pytest.approx(row["floor_steps"] * floor["timestep_s"]), phase
        assert abs(row["floor_steps"] - row["harness_steps"]) <= STEP_TOLERANCE * row["harness_steps"] + 1, phase
    assert floor["phases"]["hold"]["sim_s"] >= AttemptConfig().scoring.hold_s  # the hold holds its 2 s


def test_floor_rig_holds_only_the_target(ec66_rig):
    policy = load_policy(ORACLE)
    record = run_attempt(ec66_rig, policy, 0, 1)
    floor = PhysicsFloor(ec66_rig.config)
    replay = floor.replay(record, ec66_rig.scene)
    assert replay is not None
    rig = floor.rigs[record["scenario"]["target"]]
    assert [o.id for o in rig.scene.objects] == [record["scenario"]["target"]]
    assert rig.scene.model.nbody < ec66_rig.scene.model.nbody
    assert set(replay["physics"]) == set(record["physics"])  # the same phases stepped, settling included
    settled = booked_physics(record)["reset"][0]  # settling ends once the object rests: about as soon on both
    assert replay["physics"]["reset"]["steps"] > 0 and abs(replay["physics"]["reset"]["steps"] - settled) <= 50
    assert execution_phases(replay["timings"]) == execution_phases(record["timings"])
    assert floor.replay({**record, "pose": None}, ec66_rig.scene) is None  # no grasp executed, nothing to replay


def test_grasp_pose_round_trips_through_the_record():
    pose = GraspPose((0.0123456, -0.05, 0.03), 0.7, 0.05, 0.1, 0.045, 0.09)
    assert GraspPose.from_dict(pose.to_dict()).to_dict() == pose.to_dict()


@pytest.mark.slow  # every camera preset rendered at two sizes
def test_render_rows_cover_every_preset_at_both_sizes():
    render = measure_render(AttemptConfig(), seed=0, repeats=1)
    sizes = [(row["camera"], row["width"], row["height"]) for row in render["rows"]]
    expected = []
    for name, spec in CAMERAS.items():
        expected += [(name, spec.width, spec.height), (name, 224, 224)]
    assert sizes == expected
    for row in render["rows"]:
        for stage in ("rgb", "depth", "rgb_depth", "segmentation", "colour_model", "depth_noise"):
            assert row[stage]["n"] == 1 and _positive(row[stage]["median_ms"]), (row["camera"], stage)
        assert row["depth_only"] is None or _positive(row["depth_only"]["median_ms"])
        assert row["mount"] == CAMERAS[row["camera"]].mount  # each preset on its own mount


@pytest.mark.slow  # a process pool
def test_workers_start_and_scale_through_the_backend():
    workers = measure_workers(BenchRequest(AttemptConfig(), ORACLE, attempts=2, workers_max=2, workers_attempts=3))
    start = workers["start"]
    assert start["attempts"] == 2
    assert start["startup_s"] > start["rig_build_s"] > 0  # spawning and importing come on top of the build
    assert start["rss_after_build_kb"] > 0 and start["rss_after_attempts_kb"] > 0
    assert start["peak_rss_kb"] >= start["rss_after_attempts_kb"]
    runs = workers["throughput"]
    assert [run["workers"] for run in runs] == [1, 2]
    assert all(run["attempts"] == 3 and _positive(run["attempts_per_s"]) for run in runs)
    assert runs[0]["speedup"] == 1.0 and _positive(runs[1]["speedup"])


def test_worker_counts_double_up_to_the_maximum():
    assert worker_counts(1) == [1]
    assert worker_counts(2) == [1, 2]
    assert worker_counts(5) == [1, 2, 4, 5]


@pytest.mark.slow  # a bench of the floor
def test_skip_leaves_sections_out():
    assert parse_skip("render, workers") == {"render", "workers"}
    assert parse_skip(None) == frozenset()
    with pytest.raises(SpecError, match="unknown section 'gpu'"):
        parse_skip("render,gpu")
    skip = frozenset(set(BENCH_SECTIONS) - {"floor"})
    result = run_bench(BenchRequest(AttemptConfig(), ORACLE, attempts=1, skip=skip))
    assert set(result) == {"request", "skipped", "floor"}  # the attempts ran for the floor, phases not shown
    assert result["skipped"] == sorted(skip) and result["floor"]["replayed"] == 1


@pytest.mark.slow  # bench
def test_table_shows_each_measured_section(bench):
    table = format_bench(bench)
    assert "scene build" in table and "physics floor" in table and "machine:" in table
    assert "render:" not in table and "one worker" not in table
    assert "skipped: render, workers" in table
    for phase in bench["floor"]["phases"]:
        assert any(line.startswith(phase) for line in table.splitlines()), phase


def test_cli_json_parses_and_is_written(tmp_path, capsys):
    out = tmp_path / "bench" / "result.json"
    argv = ["bench", "--attempts", "1", "--skip", "floor,render,workers", "--json", "--out", str(out)]
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(out.read_text())
    assert set(printed) == {"request", "skipped", "machine", "phases"}
    assert printed["phases"]["attempts"] == 1 and printed["request"]["policy"]["spec"] == "oracle"
    assert printed["machine"]["cpu_count"] >= 1 and printed["machine"]["mujoco"]


def test_cli_refuses_an_unknown_section(capsys):
    assert main(["bench", "--skip", "render,nope"]) == 2
    assert "--skip 'render,nope': unknown section 'nope'" in capsys.readouterr().err
