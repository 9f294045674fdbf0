"""`graspsim report` and `graspsim compare` on run directories: hand-written ones (run.json from a real
RunRequest, journals of chosen outcomes) for the tables, the page and the pairing rules, and one tiny real
run for the gallery, whose failures are re-run and must end as the journal says."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import pytest

from graspsim.cli import main
from graspsim.commands.report import choose_failures
from graspsim.config import AttemptConfig
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef
from graspsim.protocol.request import RunRequest
from graspsim.report.collect import cells, find_run_dirs, load_runs
from graspsim.report.pairing import mcnemar_exact

OBJECTS = ("box_cube_45", "sphere_ball_60")


def _identity(policy: str, light: str, seed: int = 0, args: dict[str, Any] | None = None, **protocol: Any) -> dict:
    base = AttemptConfig()
    config = dataclasses.replace(base, scene=dataclasses.replace(base.scene, objects="primitives", light=light))
    # one attempt: the identity then takes as many as the records given
    request = RunRequest(config, PolicyRef(policy, tuple((args or {}).items())), 1, seed)
    identity = request.identity_json()
    if protocol:
        identity["protocol"] = {"name": "test", **protocol}
    return identity


def _record(index: int, category: str, light: str, seed: int = 0) -> dict[str, Any]:
    target = OBJECTS[index % len(OBJECTS)]
    scenario = {"robot": "ec66", "camera": "femto_w", "mount": "fixed", "light": light, "light_scale": 1.0}
    scenario |= {"perturbations": [], "layout": "single", "objects": [target], "target": target}
    outcome = {"success": category == "success", "category": category, "measurements": {"grip_width_m": 0.01}}
    pred = {"u": 100.0, "v": 90.0, "angle": 0.3, "width": 40.0, "quality": 1.0, "height": None}
    return {"index": index, "seed": seed, "scenario": scenario, "prediction": pred, "outcome": outcome, "error": None}


def write_run(path: Path, identity: dict[str, Any], categories: list[str]) -> Path:
    """A run directory as `graspsim run` leaves it (no summary.json: the report recomputes it)."""
    path.mkdir(parents=True)
    light = identity["config"]["scene"]["light"]
    identity = {**identity, "attempts": len(categories)}
    (path / "run.json").write_text(json.dumps(identity, indent=1))
    records = [_record(i, c, light, identity["seed"]) for i, c in enumerate(categories)]
    (path / "attempts.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    return path


@pytest.fixture()
def sweep(tmp_path: Path) -> Path:
    """A sweep's folder: sweep.json and a run per (policy, level); levels written out of order."""
    root = tmp_path / "sweep"
    cells = {
        ("oracle", "D"): ["success", "missed", "success", "success"],
        ("oracle", "normal"): ["success", "success", "success", "slipped"],
        ("oracle", "A"): ["success", "success", "collision", "success"],
        ("random", "normal"): ["missed", "missed", "unreachable", "success"],
    }
    paper = {  # as graspsim.protocol.protocol_file resolves a protocol's paper_result: per policy, with the rate
        "oracle": {"successes": 189, "attempts": 200, "light": "normal", "note": "Table 1", "rate": 0.945},
        "tf-grasp": {"successes": 180, "attempts": 200, "light": None, "note": "not run here", "rate": 0.9},
    }
    for (policy, light), categories in cells.items():
        write_run(root / policy / light, _identity(policy, light, paper_result=paper), categories)
    (root / "sweep.json").write_text("{}")
    return root


def test_report_writes_the_tables_the_plots_and_a_page_that_needs_no_network(sweep, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["report", str(sweep), "--out", str(out), "--gallery", "0", "--quiet"]) == 0
    for name in ("report.md", "report.html", "success_by_light.png", "outcomes.png", "per_object.png"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "outcomes.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "report.md").read_text()
    assert "| policy | normal | A | D | paper's figure |" in md  # levels in order, whatever the folders' order
    assert "| oracle | 75.0 % [30.1, 95.4] (3/4) | 75.0 % [30.1, 95.4] (3/4) | 75.0 % [30.1, 95.4] (3/4) |" in md
    assert "(3/4) | 94.5 % (189/200) @ normal |" in md  # the paper's figure beside the policy it is for
    assert "| random | 25.0 % [4.6, 69.9] (1/4) | — | — | — |" in md
    assert "| tf-grasp (paper only) | — | — | — | 90.0 % (180/200) |" in md  # a network graspsim did not run
    assert "- oracle: 94.5 % (189/200) @ normal: Table 1" in md
    # outcome columns: attempts, success, missed, slipped, collision, unreachable
    assert "| random @ normal | 4 | 1 | 2 | 0 | 0 | 1 |" in md
    assert "| box_cube_45 | 2/2 (100 %) |" in md
    page = (out / "report.html").read_text()
    references = re.findall(r"""(?:src|href)\s*=\s*["']?([^"' >]+)""", page, flags=re.IGNORECASE)
    assert len(references) == 3 and all(ref.startswith("data:image/png;base64,") for ref in references)
    for external in ("<script", "<link", "@import", "url(", "<iframe"):
        assert external not in page.lower(), external
    assert "turned off (--gallery 0)" in page and "<figure" not in page
    assert not (out / "gallery").exists()


def test_runs_are_found_below_folders_once_and_a_folder_without_runs_is_refused(sweep, tmp_path):
    found = find_run_dirs([sweep, sweep / "oracle" / "A"])
    assert len(found) == 4 and len(set(found)) == 4
    with pytest.raises(SpecError, match="no such file"):
        find_run_dirs([tmp_path / "nowhere"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SpecError, match="holds no run directory"):
        find_run_dirs([tmp_path / "empty"])


def test_the_gallery_spreads_its_picks_over_categories_and_runs(sweep):
    runs = load_runs([sweep])
    picked = [(run.path.name, rec["outcome"]["category"]) for run, rec in choose_failures(runs, 4)]
    categories = [category for _, category in picked]
    assert sorted(categories) == ["collision", "missed", "slipped", "unreachable"]  # one of each first
    assert len({run.path for run, _ in choose_failures(runs, 4)}) == 4  # each from another run
    # a fifth pick: the next round's first category (missed) from the run with a miss left: random's attempt 0
    fifth = choose_failures(runs, 5)[-1]
    assert (fifth[0].path.parent.name, fifth[1]["index"]) == ("random", 0)
    assert choose_failures(runs, 0) == []
    assert len(choose_failures(runs, 50)) == sum(not r["outcome"]["success"] for run in runs for r in run.records)


@pytest.fixture()
def pair(tmp_path: Path) -> tuple[Path, Path]:
    """A and B on the same scenes: B fails 1 and 4 where A succeeded, succeeds at 3 where A missed."""
    run_a = write_run(tmp_path / "a", _identity("oracle", "normal"), ["success"] * 3 + ["missed", "success", "missed"])
    b = ["success", "collision", "success", "success", "slipped", "collision"]
    run_b = write_run(tmp_path / "b", _identity("oracle-spoiled", "D", args={"shift_m": 0.03}), b)
    return run_a, run_b


def test_compare_counts_the_flips_and_tests_them(pair, capsys):
    run_a, run_b = pair
    assert main(["compare", str(run_a), str(run_b), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["table"] == {"both": 2, "only_a": 2, "only_b": 1, "neither": 1}
    assert [(f["index"], f["a"], f["b"]) for f in result["flips"]] == [
        (1, "success", "collision"),
        (3, "missed", "success"),
        (4, "success", "slipped"),
    ]
    assert result["mcnemar"]["p_value"] == pytest.approx(mcnemar_exact(2, 1)) == 1.0
    assert result["difference"]["b_minus_a"] == pytest.approx(-1 / 6)
    assert result["failures_changed_category"] == 1  # attempt 5: missed in A, collision in B
    assert {row["field"] for row in result["varied"]} >= {"policy.spec", "scene.light"}
    assert result["flips"][0]["show_b"] == f"graspsim show {run_b} --index 1"
    assert main(["compare", str(run_a), str(run_b)]) == 0
    text = capsys.readouterr().out
    assert "exact McNemar p = 1" in text and "Newcombe" in text and "flipped attempts: 3" in text
    assert f"graspsim show {run_a} --index 3" in text  # shown in the run it failed in


@pytest.mark.parametrize("change", ["seed", "objects", "camera", "scenario"])
def test_compare_refuses_runs_that_are_not_paired_naming_the_difference(pair, capsys, change):
    run_a, run_b = pair
    identity = json.loads((run_b / "run.json").read_text())
    expected = {"seed": "seed", "objects": "scene.objects", "camera": "sensor.camera", "scenario": "attempt 2"}
    if change == "seed":
        identity["seed"] = 1
    elif change == "objects":
        identity["config"]["scene"]["objects"] = "household30"
    elif change == "camera":
        identity["config"]["sensor"]["camera"] = "d435i"
    (run_b / "run.json").write_text(json.dumps(identity))
    if change == "scenario":
        lines = (run_b / "attempts.jsonl").read_text().splitlines()
        record = json.loads(lines[2])
        record["scenario"]["target"] = "sphere_ball_60"
        lines[2] = json.dumps(record)
        (run_b / "attempts.jsonl").write_text("\n".join(lines) + "\n")
    assert main(["compare", str(run_a), str(run_b)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not" in err and expected[change] in err, err


def test_compare_pairs_runs_that_differ_in_how_they_execute_or_judge(pair, capsys):
    """Execution and scoring act after the scene is drawn: open against closed loop, or one grip force against
    another, on the same scenes is a paired comparison, and the fields are named as what B differs in."""
    run_a, run_b = pair
    identity = json.loads((run_b / "run.json").read_text())
    identity["config"]["execution"]["grip_force_n"] = 20.0
    identity["config"]["scoring"]["hold_s"] = 1.0
    (run_b / "run.json").write_text(json.dumps(identity))
    assert main(["compare", str(run_a), str(run_b)]) == 0
    out = capsys.readouterr().out
    assert "execution.grip_force_n" in out and "scoring.hold_s" in out


@pytest.mark.slow  # a run, then its failures re-run
def test_the_gallery_re_runs_real_failures_as_the_journal_says(tmp_path, capsys):
    run = tmp_path / "random"
    argv = ["run", "--policy", "random", "--objects", "primitives", "--attempts", "2", "--workers", "1"]
    assert main([*argv, "--out", str(run), "--quiet", "--allow-errors"]) == 0
    failures = [json.loads(line) for line in (run / "attempts.jsonl").read_text().splitlines()]
    assert not all(r["outcome"]["success"] for r in failures)  # the random policy misses these scenes
    assert main(["report", str(run), "--gallery", "1", "--quiet"]) == 0
    page = (run / "report" / "report.html").read_text()
    assert page.count("<figure") == 1 and "1 of 1 re-runs ended exactly as the journal says" in page
    assert "re-run ended as in the journal" in page and "graspsim show" in page
    assert len(list((run / "report" / "gallery").glob("*.png"))) == 1


def test_a_copy_of_a_cell_is_never_pooled_with_it_but_other_seeds_are(sweep, tmp_path):
    """The same sweep given twice (two folders) stays two series, so no attempt counts twice; another seed of
    a cell in the same folder is pooled into it."""
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(sweep, copy)
    runs = load_runs([sweep, copy])
    assert {run.series for run in runs} == {"oracle [sweep]", "random [sweep]", "oracle [copy]", "random [copy]"}
    assert all(len(cell.runs) == 1 for cell in cells(runs).values())
    write_run(sweep / "oracle" / "normal-s1", _identity("oracle", "normal", seed=1), ["missed", "missed"])
    pooled = cells(load_runs([sweep]))[("oracle", "normal")]
    assert (pooled.successes, pooled.attempts) == (3, 6)


def test_a_run_whose_policy_no_longer_loads_is_left_out_of_the_gallery_and_said_so(tmp_path):
    run = write_run(tmp_path / "gone", _identity("no_such_policy", "normal"), ["missed", "success"])
    assert main(["report", str(run), "--gallery", "3", "--quiet"]) == 0
    page = (run / "report" / "report.html").read_text()
    assert "<figure" not in page and "could not be re-run here" in page and "no_such_policy" in page


def test_runs_without_a_finished_attempt_are_refused_in_one_line(tmp_path, capsys):
    run = write_run(tmp_path / "fresh", _identity("oracle", "normal"), [])
    assert main(["report", str(run), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "DIR" in err and "without a finished attempt" in err
    assert not (tmp_path / "out").exists()
