"""`graspsim sensitivity`: the spoiled oracle along each axis, one run directory per point, JSON and a plot."""

from __future__ import annotations

import json

import cv2
import pytest

from graspsim.cli import main
from graspsim.config import AttemptConfig, SceneConfig
from graspsim.errors import SpecError
from graspsim.report.summary import wilson_interval
from graspsim.studies.sensitivity import (
    AXES,
    default_points,
    format_report,
    parse_points,
    plot_sensitivity,
    sensitivity_report,
)


def _summary(successes: int, n: int, **failures: int) -> dict:
    lo, hi = wilson_interval(successes, n)
    outcomes = {"success": successes, "missed": 0, "collision": 0, "slipped": 0, **failures}
    rate = successes / n
    return {"attempts": n, "successes": successes, "success_rate": rate, "ci95": [lo, hi], "outcomes": outcomes}


def test_the_report_and_plot_come_from_the_point_summaries_alone(tmp_path):
    summaries = {
        "rotation": [(30.0, _summary(60, 100, slipped=40)), (0.0, _summary(98, 100, missed=2))],  # given unsorted
        "shift": [(0.0, _summary(97, 100, missed=3)), (2.0, _summary(98, 100, missed=2))],  # within the CI
        "opening": [
            (-3.0, _summary(20, 100, collision=80)),
            (0.0, _summary(95, 100, missed=5)),
            (4.0, _summary(70, 100, missed=30)),
        ],
    }
    config = AttemptConfig(scene=SceneConfig(objects="primitives"))
    report = sensitivity_report(summaries, config, 100, 7)
    assert set(report["axes"]) == {"rotation", "shift", "opening"}
    assert report["objects"] == "primitives" and report["attempts_per_point"] == 100 and report["seed"] == 7
    rotation = report["axes"]["rotation"]
    assert [p["value"] for p in rotation["points"]] == [0.0, 30.0]
    first = rotation["points"][0]
    assert first["rate"] == 0.98 and first["outcomes"] == {"success": 98, "missed": 2}  # zero counts left out
    assert first["ci95"] == pytest.approx(list(wilson_interval(98, 100)))
    assert rotation["unit"] == "deg" and rotation["argument"] == "rotation_deg"
    assert rotation["falls_within_ci95"] and report["axes"]["opening"]["falls_within_ci95"]
    assert report["axes"]["shift"]["falls_within_ci95"]  # 98 % after 97 %: inside 97 %'s interval
    rising = sensitivity_report({"shift": [(0.0, _summary(50, 100)), (4.0, _summary(90, 100))]}, config, 100, 0)
    assert rising["axes"]["shift"]["falls_within_ci95"] is False
    json.dumps(report)  # all of it is JSON
    png = plot_sensitivity(report, tmp_path / "s.png")
    image = cv2.imread(str(png))
    one = cv2.imread(str(plot_sensitivity(rising, tmp_path / "one.png")))
    assert image is not None and one is not None
    assert image.shape[1] > 2.5 * one.shape[1]  # one panel per axis
    table = format_report(report)
    assert "opening" in table and "-3 cm" in table and "collision 80" in table


def test_points_are_parsed_per_axis_and_refused_in_one_sentence():
    points = parse_points(["rotation=45,0,45", "shift=1.5"])
    assert points["rotation"] == (0.0, 45.0) and points["shift"] == (1.5,)
    assert points["opening"] == default_points()["opening"]  # an axis not named keeps its default
    assert set(default_points()) == set(AXES)
    for text, why in (
        ("spin=1", "unknown axis"),
        ("rotation=x", "numbers"),
        ("shift=-1", "must lie"),
        ("opening", "expected"),
        ("rotation=nan", "must lie"),
    ):
        with pytest.raises(SpecError, match=why):
            parse_points([text])


@pytest.mark.slow  # a sweep over every axis, then its resume
def test_a_small_sweep_writes_every_axis_and_resumes(tmp_path, capsys):
    out = tmp_path / "sens"
    argv = [
        "sensitivity",
        "--objects",
        "primitives",
        "--attempts",
        "2",
        "--quiet",
        "--out",
        str(out),
        "--points",
        "rotation=0,45",
        "--points",
        "shift=0,2",
        "--points",
        "opening=-4,0",
    ]
    assert main(argv) == 0
    report = json.loads((out / "sensitivity.json").read_text())
    assert set(report["axes"]) == {"rotation", "shift", "opening"}
    for name, axis in report["axes"].items():
        assert [p["attempts"] for p in axis["points"]] == [2, 2], name
        assert all(sum(p["outcomes"].values()) == 2 for p in axis["points"]), name
    image = cv2.imread(str(out / "sensitivity.png"))
    assert image is not None and image.shape[0] > 200 and image.shape[1] > 3 * 200
    runs = {d: json.loads((out / d / "run.json").read_text()) for d in ("rotation/45", "shift/2", "opening/-4")}
    assert runs["rotation/45"]["policy"] == {"spec": "oracle-spoiled", "args": {"rotation_deg": 45.0}}
    assert runs["shift/2"]["policy"]["args"] == {"shift_m": 0.02}
    assert runs["opening/-4"]["policy"]["args"] == {"opening_error_m": -0.04}

    def journal(d: str) -> list[dict]:
        return [json.loads(line) for line in (out / d / "attempts.jsonl").read_text().splitlines()]

    # paired: every point runs the same scenes; the spoiled grasps differ
    assert [r["scenario"] for r in journal("rotation/0")] == [r["scenario"] for r in journal("shift/2")]
    assert [r["pose"]["yaw"] for r in journal("rotation/0")] != [r["pose"]["yaw"] for r in journal("rotation/45")]
    assert main(argv) == 0  # a second time resumes: nothing runs again
    assert len(journal("rotation/45")) == 2
    assert json.loads((out / "sensitivity.json").read_text())["axes"] == report["axes"]


@pytest.mark.slow
def test_a_sweep_over_worker_processes_gives_the_serial_curves(tmp_path):
    """One pool serves every point (each worker compiles the scene once); the outcomes are the serial ones."""
    common = [
        "sensitivity",
        "--objects",
        "primitives",
        "--attempts",
        "2",
        "--quiet",
        "--points",
        "rotation=0,60",
        "--points",
        "shift=3",
        "--points",
        "opening=-5",
    ]
    assert main([*common, "--out", str(tmp_path / "serial")]) == 0
    assert main([*common, "--workers", "2", "--out", str(tmp_path / "pool")]) == 0
    serial, pool = (json.loads((tmp_path / d / "sensitivity.json").read_text()) for d in ("serial", "pool"))
    assert pool["axes"] == serial["axes"]
    assert [p["value"] for p in pool["axes"]["rotation"]["points"]] == [0.0, 60.0]
