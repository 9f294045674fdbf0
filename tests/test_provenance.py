"""The versions a number was made with: run.json and summary.json record the machine that started a run (outside
its identity, so a run still resumes elsewhere); a resume under other versions says so in one line, and so do
`graspsim compare` of runs made on different machines and `graspsim check` against a baseline made on another."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import mujoco
import pytest

from graspsim import provenance
from graspsim.cli import main
from graspsim.protocol.journal import RunDirectory
from graspsim.protocol.request import RunRequest
from graspsim.records import read_journal
from graspsim.report.paired import MACHINE_CAVEAT as COMPARE_CAVEAT
from graspsim.studies import check

RUN = ["run", "--policy", "oracle", "--objects", "primitives", "--attempts", "2", "--quiet"]
NOTE = "graspsim: note:"


def _records(out: Path) -> list[dict]:
    journal = read_journal(out / "attempts.jsonl")
    return [{k: v for k, v in journal[i].items() if k != "timings"} for i in sorted(journal)]


def _interrupted_copy(run: Path, out: Path, edit=None) -> Path:
    """`run` as a kill after its first attempt would have left it, run.json edited by `edit`."""
    out.mkdir()
    held = json.loads((run / "run.json").read_text())
    if edit is not None:
        edit(held)
    (out / "run.json").write_text(json.dumps(held))
    (out / "attempts.jsonl").write_text((run / "attempts.jsonl").read_text().splitlines()[0] + "\n")
    return out


def _old_mujoco(held: dict) -> None:
    held["machine"]["versions"]["mujoco"] = "3.3.0"


def _notes(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith(NOTE)]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("provenance") / "full"
    assert main([*RUN, "--out", str(out)]) == 0
    return out


def test_the_machine_names_every_library_that_can_change_an_outcome():
    here = provenance.machine()
    assert set(here["versions"]) == set(provenance.OUTCOME_PACKAGES)
    assert {"mink", "dm-control", "opencv-python-headless", "trimesh", "coacd", "scipy"} <= set(here["versions"])
    assert here["versions"]["mujoco"] == mujoco.__version__ and here["python"] and "flags" in here["cpu"]
    assert check.machine is provenance.machine and check.machine_differences is provenance.machine_differences


def test_machine_differences_name_versions_and_flags_and_tolerate_older_records():
    here = provenance.machine()
    older = {"versions": {"mujoco": here["versions"]["mujoco"], "torch": here["versions"]["torch"]}}
    assert provenance.machine_differences(older, here) == []  # packages, Python and flags it lacks: no difference
    assert provenance.machine_differences(here, older) == []
    other = json.loads(json.dumps(here))
    other["versions"]["mujoco"], other["versions"]["coacd"] = "3.3.0", None
    other["cpu"]["flags"] = ["avx512_made_up", "hypervisor_made_up", *(here["cpu"]["flags"] or [])]
    other["platform"] += "-another-kernel"  # not a difference: the flags are what change arithmetic
    notes = provenance.machine_differences(other, here, "in A", "in B")
    assert notes[0] == f"mujoco 3.3.0 in A, {here['versions']['mujoco']} in B"
    assert notes[1] == f"coacd absent in A, {here['versions']['coacd']} in B"
    if here["cpu"]["flags"] is not None:  # a flag that picks no kernel is no difference
        assert notes[2] == "CPU flags avx512_made_up in A only" and len(notes) == 3


def test_the_cpu_model_differs_only_where_the_arithmetic_flags_agree():
    here = provenance.machine()
    if here["cpu"]["model"] is None or here["cpu"]["flags"] is None:
        pytest.skip("this platform names no CPU model or flags")
    other = json.loads(json.dumps(here))
    other["cpu"]["model"] = "Another Vendor's CPU"
    assert provenance.machine_differences(other, here) == [
        f"CPU Another Vendor's CPU in the baseline, {here['cpu']['model']} here"
    ]
    other["cpu"]["flags"] = [*(here["cpu"]["flags"] or []), "avx_made_up"]
    assert provenance.machine_differences(other, here) == ["CPU flags avx_made_up in the baseline only"]


def test_run_and_summary_json_record_the_machine_beside_the_identity(full_run):
    held = json.loads((full_run / "run.json").read_text())
    summary = json.loads((full_run / "summary.json").read_text())
    assert held["machine"]["versions"] == provenance.machine()["versions"]
    assert summary["machine"] == held["machine"] and "resumed_on" not in held
    identity = RunDirectory(full_run).read_identity()
    assert "machine" not in identity and RunRequest.from_identity(identity).identity_json() == identity


def test_a_resume_under_other_versions_says_so_once_and_ends_as_uninterrupted(full_run, tmp_path, capsys):
    out = _interrupted_copy(full_run, tmp_path / "resumed", _old_mujoco)
    capsys.readouterr()
    assert main([*RUN, "--out", str(out)]) == 0  # another machine is no other run: accepted
    notes = _notes(capsys.readouterr().err)
    assert notes == [
        f"{NOTE} {out} was started with other versions or CPU flags (mujoco 3.3.0 there, {mujoco.__version__} "
        "here): the attempts run now may end differently from an uninterrupted run's"
    ]
    assert _records(out) == _records(full_run)
    held = json.loads((out / "run.json").read_text())
    assert held["machine"]["versions"]["mujoco"] == "3.3.0"  # the machine that started it stays
    assert [m["versions"]["mujoco"] for m in held["resumed_on"]] == [mujoco.__version__]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["machine"] == held["machine"] and summary["resumed_on"] == held["resumed_on"]
    assert main([*RUN, "--out", str(out)]) == 0  # finished: nothing runs now, so nothing to say
    assert _notes(capsys.readouterr().err) == []
    assert len(json.loads((out / "run.json").read_text())["resumed_on"]) == 1


def test_a_resume_on_the_same_machine_says_nothing(full_run, tmp_path, capsys):
    out = _interrupted_copy(full_run, tmp_path / "resumed")
    capsys.readouterr()
    assert main([*RUN, "--out", str(out)]) == 0
    assert _notes(capsys.readouterr().err) == []
    held = json.loads((out / "run.json").read_text())
    assert held == json.loads((full_run / "run.json").read_text()) and _records(out) == _records(full_run)


def test_an_older_run_json_without_a_machine_resumes_silently(full_run, tmp_path, capsys):
    out = _interrupted_copy(full_run, tmp_path / "older", lambda held: held.pop("machine"))
    capsys.readouterr()
    assert main([*RUN, "--out", str(out)]) == 0
    assert _notes(capsys.readouterr().err) == [] and _records(out) == _records(full_run)
    assert "machine" not in json.loads((out / "run.json").read_text())  # who made its first attempt is unknown
    assert json.loads((out / "summary.json").read_text())["machine"] is None


def test_a_run_whose_journal_is_empty_takes_this_machine(full_run, tmp_path, capsys):
    out = _interrupted_copy(full_run, tmp_path / "empty", _old_mujoco)
    (out / "attempts.jsonl").write_text("")  # killed before its first attempt finished: none made there
    assert main([*RUN, "--out", str(out)]) == 0
    assert _notes(capsys.readouterr().err) == []
    assert json.loads((out / "run.json").read_text())["machine"]["versions"]["mujoco"] == mujoco.__version__


def _doctored_copy(run: Path, out: Path) -> Path:
    shutil.copytree(run, out)
    held = json.loads((out / "run.json").read_text())
    held["machine"]["versions"]["torch"] = "2.2.0"
    (out / "run.json").write_text(json.dumps(held))
    return out


def test_compare_names_the_machines_that_differ_in_one_line(full_run, tmp_path, capsys):
    same, other = tmp_path / "same", _doctored_copy(full_run, tmp_path / "other")
    shutil.copytree(full_run, same)
    capsys.readouterr()
    assert main(["compare", str(full_run), str(same)]) == 0
    assert "machine:" not in capsys.readouterr().out
    assert main(["compare", str(full_run), str(other)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("machine:")]
    torch_version = provenance.machine()["versions"]["torch"]
    assert lines == [f"machine: torch {torch_version} in A, 2.2.0 in B {COMPARE_CAVEAT}"]
    assert main(["compare", str(full_run), str(other), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["machine_differences"] == [f"torch {torch_version} in A, 2.2.0 in B"]


def test_check_names_every_machine_difference_in_one_note(full_run):
    held = json.loads((full_run / "run.json").read_text())
    protocol = {"name": "tiny", "sha256": "0" * 64}  # a check runs a protocol file's run, never an adhoc one
    request = dataclasses.replace(RunRequest.from_identity(held), protocol=protocol)
    summary = json.loads((full_run / "summary.json").read_text())
    records = [read_journal(full_run / "attempts.jsonl")[i] for i in range(2)]
    data = check.baseline_json(request, summary, records, "graspsim check ...")
    assert data["machine"] == held["machine"]  # who made the attempts, not who wrote the file
    data["machine"]["versions"] |= {"mujoco": "3.3.0", "numpy": "1.26.4"}
    result = check.decide(check.Baseline(full_run / "baseline.json", data), request, records, here=held["machine"])
    machine_notes = [note for note in result.notes if note.startswith("machine:")]
    versions = held["machine"]["versions"]
    assert machine_notes == [
        f"machine: mujoco 3.3.0 in the baseline, {versions['mujoco']} in the candidate; numpy 1.26.4 in the "
        f"baseline, {versions['numpy']} in the candidate {check.MACHINE_CAVEAT}"
    ]
    assert result.passed and sum(line.strip().startswith("machine:") for line in result.explanation().splitlines()) == 1
    data = check.baseline_json(request, summary, records, "graspsim check ...")
    same = check.decide(check.Baseline(full_run / "baseline.json", data), request, records, here=held["machine"])
    assert not [note for note in same.notes if note.startswith("machine:")]
