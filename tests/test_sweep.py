"""`graspsim sweep`: every cell on the same scenes (read back from the journals), a killed sweep resumed to the
uninterrupted one's summary, a changed sweep refused, a grown one kept, and mistakes refused before any folder."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from graspsim.cli import main
from graspsim.config import AttemptConfig
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef
from graspsim.records import read_journal
from graspsim.report.summary import wilson_interval
from graspsim.studies.sweep import (
    SWEEP_FILE,
    SWEEP_SUMMARY_FILE,
    Cell,
    SweepRequest,
    format_sweep_table,
    parse_perturbation_set,
    set_label,
)

ATTEMPTS = 2
# 2 policies x 2 levels x (none, gaussian noise) = 8 cells of 2 attempts
SWEEP_ARGS = ("--policy", "oracle,random", "--lights", "normal,D", "--perturb-set", "gaussian_noise=0.02")
CELLS = sorted(
    f"{policy}/light-{light}{extra}"
    for policy in ("oracle", "random")
    for light in ("normal", "D")
    for extra in ("", "+gaussian_noise=0.02")
)


def _argv(out: Path, *more: str) -> list[str]:
    return ["sweep", *SWEEP_ARGS, "--attempts", str(ATTEMPTS), "--workers", "1", "--quiet", "--out", str(out), *more]


def _journals(out: Path) -> dict[str, dict[int, dict]]:
    return {cell: read_journal(out / cell / "attempts.jsonl") for cell in CELLS}


def _without_timings(rec: dict) -> dict:
    return {key: value for key, value in rec.items() if key != "timings"}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sweep run once, uninterrupted, in this process."""
    out = tmp_path_factory.mktemp("sweep") / "out"
    assert main(_argv(out)) == 0
    return out


@pytest.mark.slow  # reference: a whole sweep
def test_every_cell_runs_the_same_scenes(reference):
    """Attempt i is the same scene in every cell: seed, index, objects, target and placement read back from
    the cells' journals; only the light and the interferences differ, as the cell says."""
    journals = _journals(reference)
    assert sorted(p.relative_to(reference).parent.as_posix() for p in reference.glob("*/*/run.json")) == CELLS
    for index in range(ATTEMPTS):
        scenes = set()
        for cell, records in journals.items():
            rec = records[index]
            scenario = rec["scenario"]
            assert (rec["seed"], rec["index"]) == (0, index)
            assert scenario["light"] == cell.split("light-")[1].split("+")[0]
            assert scenario["perturbations"] == ([["gaussian_noise", 0.02]] if "+" in cell else [])
            scenes.add(json.dumps([scenario["objects"], scenario["target"], scenario["placement"]]))
        assert len(scenes) == 1, (index, scenes)
    placements = {json.dumps(journals[CELLS[0]][i]["scenario"]["placement"]) for i in range(ATTEMPTS)}
    assert len(placements) == ATTEMPTS  # the attempts themselves differ: the pairing is not a constant scene


@pytest.mark.slow  # reference
def test_the_summary_is_the_cells_runs(reference):
    """sweep_summary.json: one row per cell, from the cell's own summary.json, with its Wilson interval."""
    summary = json.loads((reference / SWEEP_SUMMARY_FILE).read_text())
    assert sorted(row["folder"] for row in summary["cells"]) == CELLS
    for row in summary["cells"]:
        run = json.loads((reference / row["folder"] / "summary.json").read_text())
        assert (
            (row["attempts"], row["successes"]) == (run["attempts"], run["successes"]) == (ATTEMPTS, row["successes"])
        )
        assert row["ci95"] == [round(x, 4) for x in wilson_interval(row["successes"], row["attempts"])]
        assert sum(row["outcomes"].values()) == ATTEMPTS
        assert row["policy"] in ("oracle", "random") and row["light"] in ("normal", "D")
    rates = {row["folder"]: row["rate"] for row in summary["cells"]}
    assert rates["oracle/light-normal"] > rates["random/light-normal"]  # the ground truth beats a random grasp
    table = format_sweep_table(summary)
    assert "interference: none" in table and "interference: gaussian_noise=0.02" in table
    assert table.count("\noracle ") == 2 and table.count("\nrandom ") == 2


@pytest.mark.slow  # two interpreters' start-up and a sweep: about 12 s alone, 20 s on a busy machine
def test_kill_9_then_restart_completes_the_sweep(reference, tmp_path):
    """A sweep killed with SIGKILL mid-way and started again: every cell holds each attempt exactly once and the
    summary equals the uninterrupted sweep's; every record but its timings too."""
    out = tmp_path / "out"
    command = [sys.executable, "-m", "graspsim.cli", *_argv(out)]
    proc = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while sum(_lines(out / cell) for cell in CELLS) < ATTEMPTS + 1:  # one cell done, the next one begun
            assert proc.poll() is None, "the sweep ended before it was killed"
            assert time.monotonic() < deadline, "no records appeared"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert not (out / SWEEP_SUMMARY_FILE).exists()
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for cell in CELLS:
        indices = [json.loads(line)["index"] for line in (out / cell / "attempts.jsonl").read_text().splitlines()]
        assert sorted(indices) == list(range(ATTEMPTS)), (cell, indices)
    assert json.loads((out / SWEEP_SUMMARY_FILE).read_text()) == json.loads(
        (reference / SWEEP_SUMMARY_FILE).read_text()
    )
    again, before = _journals(out), _journals(reference)
    for cell in CELLS:
        assert {i: _without_timings(r) for i, r in again[cell].items()} == {
            i: _without_timings(r) for i, r in before[cell].items()
        }


def _lines(cell_dir: Path) -> int:
    journal = cell_dir / "attempts.jsonl"
    return journal.read_text().count("\n") if journal.exists() else 0


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own refusals
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.slow  # reference
def test_a_changed_sweep_is_refused_naming_what_differs(reference, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    before = sorted(str(p) for p in out.rglob("*"))
    other = ["sweep", "--policy", "oracle,random", "--lights", "normal,A", "--attempts", "3", "--quiet", "--out"]
    line = _refused([*other, str(out)], capsys)
    assert "holds a different sweep" in line and "lights" in line and "'D'" in line and "'A'" in line
    line = _refused([*_argv(out), "--grip-force", "30"], capsys)
    assert "grip_force_n" in line
    line = _refused(["sweep", *SWEEP_ARGS, "--attempts", "1", "--quiet", "--out", str(out)], capsys)
    assert "--attempts" in line and "grow, not shrink" in line
    assert sorted(str(p) for p in out.rglob("*")) == before
    assert json.loads((out / SWEEP_FILE).read_text())["attempts"] == ATTEMPTS
    busy = tmp_path / "busy"  # a folder holding something that is no sweep: refused, not mixed with
    busy.mkdir()
    (busy / "attempts.jsonl").write_text("")
    line = _refused([*_argv(busy)], capsys)
    assert "--out" in line and "no sweep.json" in line and sorted(p.name for p in busy.iterdir()) == ["attempts.jsonl"]


@pytest.mark.slow  # reference, then more cells
def test_a_grown_sweep_keeps_every_cell_and_runs_the_rest(reference, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    old = _journals(reference)
    assert main(["sweep", *SWEEP_ARGS, "--attempts", "3", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    grown = _journals(out)
    for cell in CELLS:
        assert sorted(grown[cell]) == [0, 1, 2]
        assert all(grown[cell][i] == old[cell][i] for i in range(ATTEMPTS)), cell  # kept, timings and all
    summary = json.loads((out / SWEEP_SUMMARY_FILE).read_text())
    assert summary["sweep"]["attempts"] == 3 and {row["attempts"] for row in summary["cells"]} == {3}


@pytest.mark.parametrize(
    "args, flag, value",
    [
        (("--policy", "oracle,no_such_policy"), "--policy", "no_such_policy"),
        (("--policy", "oracle", "--lights", "normal,Z"), "--lights", "Z"),
        (("--policy", "oracle", "--perturb-set", "gaussian_noise=abc"), "--perturb-set", "gaussian_noise=abc"),
        (("--policy", "oracle", "--perturb-set", "fog,brightness"), "--perturb-set", "fog"),
        (("--policy", "oracle", "--perturb", "gaussian_noise=9"), "--perturb", "gaussian_noise=9"),
        (("--policy", "oracle", "--light", "D"), "--light", "D"),
        (("--policy", " , "), "--policy", " , "),
    ],
)
def test_a_mistake_is_one_line_before_any_folder(args, flag, value, tmp_path, capsys):
    out = tmp_path / "out"
    line = _refused(["sweep", *args, "--attempts", "1", "--out", str(out)], capsys)
    assert flag in line and value in line, line
    assert not out.exists()


def test_a_cell_where_the_policy_fails_exits_3_unless_allowed(tmp_path, capsys):
    """The rule of `graspsim run`, cell by cell: more than half the attempts in policy_error fails the sweep
    (after every cell ran and was summarised); --allow-errors accepts it."""
    policy = tmp_path / "flaky.py"
    policy.write_text(
        textwrap.dedent(
            """
            from graspsim import GraspPrediction

            class Flaky:
                inputs = "depth"
                calls = 0

                def predict(self, obs):
                    self.calls += 1
                    if self.calls > 1:  # the load-time probe passes, the attempts fail
                        raise RuntimeError("flaky policy")
                    return GraspPrediction(obs.width / 2, obs.height / 2, 0.0, 40.0)

            def make_policy():
                return Flaky()
            """
        )
    )
    argv = ["sweep", "--policy", f"{policy}:make_policy", "--lights", "normal", "--attempts", "3", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 3
    err = capsys.readouterr().err
    assert "1 of 1 cells failed in the policy" in err and "flaky/light-normal" in err and "flaky policy" in err
    assert (tmp_path / "out" / SWEEP_SUMMARY_FILE).exists()
    assert main([*argv, "--allow-errors", "--out", str(tmp_path / "out")]) == 0


def test_policy_args_reach_every_policy_of_the_sweep(tmp_path, capsys):
    """`--policy-arg` as `graspsim run` takes it: every policy's factory gets it, every cell's run.json and
    folder name record it; a bad one is refused in one line before any folder."""
    source = """
        from graspsim import GraspPrediction

        class Centre:
            inputs = "depth"

            def __init__(self, width):
                self.width = width

            def predict(self, obs):
                return GraspPrediction(obs.width / 2, obs.height / 2, 0.0, self.width)

        def make_policy(width=30.0):
            return Centre(width)
        """
    for name in ("sized", "other"):
        (tmp_path / f"{name}.py").write_text(textwrap.dedent(source))
    policies = f"{tmp_path / 'sized.py'}:make_policy,{tmp_path / 'other.py'}:make_policy"
    argv = ["sweep", "--policy", policies, "--lights", "normal", "--attempts", "1", "--quiet"]
    out = tmp_path / "out"
    assert main([*argv, "--policy-arg", "width=44", "--out", str(out)]) == 0
    capsys.readouterr()
    for name in ("sized", "other"):
        cell = out / f"{name}+width=44" / "light-normal"
        assert json.loads((cell / "run.json").read_text())["policy"]["args"] == {"width": 44}
        (record,) = read_journal(cell / "attempts.jsonl").values()
        assert record["prediction"]["width"] == 44.0
    for bad, says in (("width", "expected key=value"), ("size=3", "'size' is not a parameter of its factory")):
        line = _refused([*argv, "--policy-arg", bad, "--out", str(tmp_path / "bad")], capsys)
        assert "--policy-arg" in line and says in line, line
        assert not (tmp_path / "bad").exists()


def test_perturbation_sets_and_cell_folders():
    assert parse_perturbation_set("none") == ()
    assert parse_perturbation_set("gaussian_noise=0.05, salt_pepper") == (
        ("gaussian_noise", 0.05),
        ("salt_pepper", 0.04),
    )
    with pytest.raises(SpecError, match="--perturb-set"):
        parse_perturbation_set(",")
    extra = (("gaussian_blur", 10.0), ("brightness", 0.2))
    assert set_label(()) == "none" and set_label(extra) == "gaussian_blur=10+brightness=0.2"
    assert Cell(PolicyRef("ggcnn"), "A", ()).folder == "ggcnn/light-A"
    assert Cell(PolicyRef("path/to/net.pt2"), "D", extra).folder == "net/light-D+gaussian_blur=10+brightness=0.2"
    base = AttemptConfig.from_dict({"sensor": {"perturbations": [["gridmask", 3]]}})
    request = SweepRequest(base, (PolicyRef("oracle"), PolicyRef("random")), ("normal", "C"), ((), extra), 5, 7)
    cells = request.cells()
    assert len(cells) == 8 and cells[0].light == cells[3].light == "normal"  # light by light: one scene build
    config = request.cell_config(Cell(PolicyRef("oracle"), "C", extra))
    assert config.scene.light == "C" and config.sensor.perturbations == (("gridmask", 3.0), *extra)
    assert {request.cell_request(c).seed for c in cells} == {7}


PROTOCOL = """
name = "tiny-sweep"
seed = 4
attempts = 1
lights = ["normal", "C"]
perturbation_sets = [["brightness"]]

[execution]
grip_force_n = 35
"""


@pytest.mark.slow  # a sweep of every cell of a protocol's grid
def test_a_protocol_file_gives_the_grid_and_typed_flags_override_it(tmp_path, capsys):
    """The file's lights, interference sets, seed, attempts and config make the cells; a flag typed over it
    replaces its field (and a bad one is refused naming the flag)."""
    protocol = tmp_path / "tiny.toml"
    protocol.write_text(PROTOCOL)
    out = tmp_path / "out"
    assert main(["sweep", "--protocol", str(protocol), "--policy", "random", "--quiet", "--out", str(out)]) == 0
    capsys.readouterr()
    folders = sorted(p.parent.relative_to(out).as_posix() for p in out.glob("*/*/run.json"))
    assert folders == [f"random/light-{lv}{s}" for lv in ("C", "normal") for s in ("", "+brightness=0.2")]
    run = json.loads((out / "random" / "light-C+brightness=0.2" / "run.json").read_text())
    assert run["protocol"]["name"] == "tiny-sweep" and (run["seed"], run["attempts"]) == (4, 1)
    assert run["config"]["execution"]["grip_force_n"] == 35.0 and run["config"]["scene"]["light"] == "C"
    assert run["config"]["sensor"]["perturbations"] == [["brightness", 0.2]]
    line = _refused(
        ["sweep", "--protocol", str(protocol), "--policy", "random", "--grip-force", "-5", "--out", "x"], capsys
    )
    assert "--grip-force" in line and "-5" in line
    line = _refused(
        ["sweep", "--protocol", str(protocol), "--policy", "random", "--lights", "D", "--out", str(out)], capsys
    )
    assert "holds a different sweep" in line and "lights" in line
    other = tmp_path / "other"
    argv = ["sweep", "--protocol", str(protocol), "--policy", "random", "--lights", "D", "--seed", "9", "--quiet"]
    assert main([*argv, "--out", str(other)]) == 0
    assert sorted(p.parent.name for p in other.glob("*/*/run.json")) == ["light-D", "light-D+brightness=0.2"]
    run = json.loads((other / "random" / "light-D" / "run.json").read_text())
    assert run["seed"] == 9 and run["protocol"]["overrides"] == {"seed": 9, "lights": ["D"]}
