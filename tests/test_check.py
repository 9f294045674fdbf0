"""`graspsim check` and `graspsim replay` (graspsim.studies.check, graspsim.commands.check).

The shipped GG-CNN with its grasp centres moved 3 cm (tests/degraded_ggcnn.py) must fail the check against the
committed gate baseline (tests/baselines/ci-gate-ggcnn.json), and the unchanged network must pass it, through
the command, in this process and as a user runs it; a baseline is never overwritten by another protocol's.  The
decision's arithmetic is tested on hand-made records (no physics).

The committed baseline was made on one machine; a few outcomes may flip on another CPU or under other library
versions (docs/ci.md), so it is compared as `graspsim check` compares it (the paired test; the bit-identical count
reported, not required), and exactness is demanded of it only where its recorded machine is this one
(conftest's `made_here`).  The exact-repeat promise itself is tested on a baseline this module makes
(`own_baseline`): a rerun repeats every outcome bit for bit, and `graspsim replay` repeats its attempt.

The two physical runs against the committed baseline (the unchanged network on the gate's 40 attempts, the
degraded one on its first 20) are made once in the session, by the command, into conftest's `gate.runs`, which
tests/test_pytest_plugin.py and tests/test_physical_gate.py reuse (`checked`): a finished run there is
re-decided, not re-run.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from graspsim.cli import main
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef
from graspsim.studies import check

REPO = Path(__file__).resolve().parents[1]
OWN_ATTEMPTS = 6  # the baseline this module makes: the gate's first 6 attempts of the shipped GG-CNN


def _as_json(name: str, gate, run_command) -> dict[str, Any]:
    """The verdict on the kept run again, as JSON (the run is reused, not repeated)."""
    code, printed = run_command(gate.argv(name, "--json"))
    verdict = json.loads(printed)
    assert code == (0 if verdict["passed"] else 1)
    return verdict


@pytest.mark.slow
def test_the_degraded_policy_fails_with_an_explanation(checked, gate, run_command):
    code, text = checked["degraded"]
    assert code == 1, text
    lines = text.splitlines()
    assert lines[0].startswith("graspsim check: FAIL") and "significantly below the baseline" in lines[0]
    assert "Wilson" in lines[1] and "Wilson" in lines[2] and "the same attempts" in lines[2]
    assert "exact McNemar" in text and "p = " in text
    verdict = _as_json("degraded", gate, run_command)
    assert verdict["paired"] and verdict["p_value"] < 0.01, verdict
    assert verdict["candidate"]["rate"] <= verdict["baseline"]["rate"] - 0.3, verdict
    flips = verdict["flips"]
    assert len(flips) == verdict["discordant"][0] >= 5
    for flip in flips:  # each flip: its line, its failure category, a replay command for it
        assert flip["category"] != "success"
        assert flip["replay"].startswith(f"graspsim replay {gate.baseline} --index {flip['index']} --policy ")
        assert any(flip["replay"] in line and flip["category"] in line for line in lines), flip


@pytest.mark.slow
def test_the_unchanged_policy_passes(checked, gate, run_command):
    """What `graspsim check` decides against the committed baseline: a pass, paired, the bit-identical count
    reported.  Every outcome is demanded bit for bit only where the baseline was made on this machine; elsewhere
    the explanation names what differs."""
    code, text = checked["unchanged"]
    assert code == 0, text
    assert text.startswith("graspsim check: PASS")
    verdict = _as_json("unchanged", gate, run_command)
    attempts = gate.attempts["unchanged"]
    assert verdict["passed"] and verdict["paired"] and verdict["candidate"]["attempts"] == attempts, verdict
    identical = verdict["identical"]
    assert isinstance(identical, int) and 0 <= identical <= attempts, identical
    assert f"{identical} of {attempts} outcomes bit-identical to the baseline's" in text
    assert len(verdict["flips"]) == verdict["discordant"][0]
    machine_notes = [note for note in verdict["notes"] if note.startswith("machine: ")]
    if gate.made_here:
        assert verdict["discordant"] == [0, 0] and verdict["p_value"] == 1.0 and verdict["flips"] == []
        assert identical == attempts and not machine_notes, verdict
    else:
        assert machine_notes and machine_notes[0] in text, verdict["notes"]


@pytest.mark.slow
def test_a_user_gets_exit_1_and_the_same_text(checked, gate):
    """As CI runs it: a fresh interpreter, the kept degraded run re-decided, exit code 1, the same explanation."""
    done = subprocess.run(
        [sys.executable, "-m", "graspsim.cli", *gate.argv("degraded")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert done.returncode == 1, done.stderr
    assert done.stdout == checked["degraded"][1]
    assert "Traceback" not in done.stderr


@pytest.fixture(scope="module")
def own_baseline(gate, tmp_path_factory) -> Path:
    """A baseline made here, now: the gate's first OWN_ATTEMPTS attempts of the shipped GG-CNN, its run kept in
    first/ beside it.  The one kind of baseline whose outcomes a test may demand bit for bit."""
    folder = tmp_path_factory.mktemp("own-baseline")
    path = folder / "baseline.json"
    check.update_baseline(gate.protocol, PolicyRef("ggcnn"), path, OWN_ATTEMPTS, out=folder / "first")
    return path


@pytest.mark.slow
def test_a_rerun_repeats_every_outcome_bit_for_bit(gate, own_baseline, tmp_path):
    """A baseline made from one run, then checked by a second run: every record equal but its timings, so
    on one machine a pass cannot turn into a fail by chance."""
    second = tmp_path / "second"
    result = check.run_check(gate.protocol, PolicyRef("ggcnn"), own_baseline, attempts=OWN_ATTEMPTS, out=second)
    assert result.passed and result.paired and result.identical == OWN_ATTEMPTS, result.explanation()
    assert result.discordant == (0, 0) and result.p_value == 1.0 and not result.notes, result.explanation()

    def records(run: Path) -> list[dict[str, Any]]:
        rows = [json.loads(line) for line in (run / "attempts.jsonl").read_text().splitlines()]
        return [{k: v for k, v in row.items() if k != "timings"} for row in sorted(rows, key=lambda r: r["index"])]

    assert records(own_baseline.parent / "first") == records(second)
    assert len(records(second)) == OWN_ATTEMPTS


@pytest.mark.slow
def test_replay_repeats_a_baseline_attempt_and_says_so(own_baseline, run_command, tmp_path):
    """`graspsim replay` of an attempt of a baseline made here: the same outcome, every measurement."""
    argv = ["replay", str(own_baseline), "--index", "2", "--out", str(tmp_path / "strip.png")]
    code, printed = run_command(argv)
    assert code == 0 and (tmp_path / "strip.png").stat().st_size > 0
    row = check.load_baseline(own_baseline).rows[2]
    assert f"attempt 2 of seed 0, ggcnn: {row['category']}; as in the baseline" in printed, printed


@pytest.mark.slow
def test_replay_rebuilds_an_attempt_of_the_committed_baseline(gate, run_command, tmp_path):
    """The committed baseline's recorded run still rebuilds its attempts (docs/ci.md's replay command), and the
    replay says how its outcome compares: the baseline's bit for bit where the baseline was made here."""
    argv = ["replay", str(gate.baseline), "--index", "2", "--out", str(tmp_path / "strip.png")]
    code, printed = run_command(argv)
    assert code == 0 and (tmp_path / "strip.png").stat().st_size > 0
    row = check.load_baseline(gate.baseline).rows[2]
    assert "attempt 2 of seed 0, ggcnn: " in printed, printed
    if gate.made_here:
        assert f"ggcnn: {row['category']}; as in the baseline" in printed, printed
    else:
        notes = ("as in the baseline", f"the baseline's category ({row['category']})", "the baseline says")
        assert any(note in printed for note in notes), printed


def _seed_one(gate, tmp_path: Path) -> Path:
    """The gate protocol on other scenes (seed 1): another protocol."""
    other = tmp_path / "other.toml"
    other.write_text(gate.protocol.read_text().replace("seed = 0", "seed = 1", 1))
    return other


def test_update_baseline_refuses_another_protocols_baseline(gate, tmp_path, capsys, work):
    copy = tmp_path / "gate.json"
    shutil.copy(gate.baseline, copy)
    argv = ["check", "--protocol", str(_seed_one(gate, tmp_path)), "--policy", "oracle", "--baseline", str(copy)]
    code = main([*argv, "--update-baseline", "--out", str(tmp_path / "OUT")])
    err = capsys.readouterr().err
    made = json.loads(gate.baseline.read_text())["protocol"]["sha256"]
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "--baseline" in err and made in err and "refusing to overwrite" in err and "seed" in err
    assert copy.read_bytes() == gate.baseline.read_bytes() and not (tmp_path / "OUT").exists()
    with pytest.raises(SpecError, match=made):
        check.update_baseline(_seed_one(gate, tmp_path), PolicyRef("oracle"), copy)
    assert work.nothing, work  # refused before the run: no scene compiled, no attempt laid out


def test_protocol_differences_ignore_names_and_new_fields_at_their_default(gate):
    baseline = gate.baseline
    made = json.loads(baseline.read_text())["run"]["protocol"]
    renamed = {**made, "name": "renamed", "description": "", "sha256": "x", "file": None}
    assert check.protocol_differences(made, renamed) == []
    older = json.loads(json.dumps(made))
    del older["scene"]["settle_s"]  # a baseline made before graspsim had the field: it ran at the default
    assert check.protocol_differences(older, made) == []
    other_seed = {**made, "seed": 1}
    assert check.protocol_differences(made, other_seed) == [("seed", 0, 1)]
    more_time = json.loads(json.dumps(made))  # `check --policy-timeout 300`: a limit, not another attempt
    more_time["execution"].update(policy_timeout_s=300.0, worker_memory_mb=4096)
    assert check.protocol_differences(made, more_time) == []
    check.refuse_other_protocol(baseline, renamed)  # the same scenes under another name: may be overwritten
    with pytest.raises(SpecError, match="refusing to overwrite"):
        check.refuse_other_protocol(baseline, {**other_seed, "sha256": "x"})


def _baseline(successes: list[bool]) -> check.Baseline:
    rows = [
        {"index": i, "seed": 0, "success": ok, "category": "success" if ok else "missed", "object": f"o{i}"}
        for i, ok in enumerate(successes)
    ]
    protocol = {"name": "p", "sha256": "abc", "seed": 0}
    data = {
        "format": check.BASELINE_FORMAT,
        "protocol": protocol,
        "run": {"protocol": protocol, "policy": {"spec": "base", "args": {}}},
        "attempts": rows,
        "successes": sum(successes),
        "success_rate": sum(successes) / len(successes),
        "machine": check.machine(),
    }
    return check.Baseline(Path("b.json"), data)


def _candidate(successes: list[bool], seed: int = 0) -> tuple[Any, list[dict[str, Any]]]:
    """A candidate's request and records; seed 1 makes it another protocol's (other scenes)."""
    protocol = {"name": "p", "sha256": "abc" if seed == 0 else "other", "seed": seed}
    request = SimpleNamespace(protocol=protocol, policy=PolicyRef("new"))
    records = [
        {"index": i, "seed": 0, "outcome": {"success": ok, "category": "success" if ok else "slipped"}}
        for i, ok in enumerate(successes)
    ]
    return request, records


def test_the_paired_test_counts_the_discordant_attempts_one_sided():
    base = [True] * 16 + [False] * 4
    worse = [False] * 6 + [True] * 10 + [True, False, False, False]  # 6 lost, 1 gained
    result = check.decide(_baseline(base), *_candidate(worse), min_rate=0.0)
    assert result.paired and result.discordant == (6, 1)
    assert result.p_value == pytest.approx(8 / 128)  # P(X >= 6), X ~ Binomial(7, 1/2)
    assert result.passed  # 0.0625 >= 0.05: not significant, the flips still listed
    assert [flip.index for flip in result.flips] == [0, 1, 2, 3, 4, 5]
    assert "--index 0 --policy new" in result.flips[0].replay
    better = check.decide(_baseline(base), *_candidate([True] * 20))
    assert better.passed and better.discordant == (0, 4) and better.p_value == 1.0


def test_another_protocol_falls_back_to_the_binomial_test():
    result = check.decide(_baseline([True] * 18 + [False] * 2), *_candidate([True] * 12 + [False] * 8, seed=1))
    assert not result.paired and not result.passed and result.flips == ()
    from scipy import stats

    assert result.p_value == pytest.approx(stats.binom.cdf(12, 20, 0.9))
    assert "not paired" in result.explanation() and "binomial" in result.explanation()


def test_the_min_rate_fails_on_its_own():
    same = [True] * 15 + [False] * 5
    result = check.decide(_baseline(same), *_candidate(same), min_rate=0.8)
    assert not result.passed and result.p_value == 1.0 and result.exit_code == 1
    assert result.reasons == ("the success rate 75.0 % is below --min-rate 80.0 %",)


def test_a_missing_baseline_says_how_to_make_one(gate, tmp_path, capsys, work):
    argv = ["check", "--protocol", str(gate.protocol), "--policy", "oracle", "--baseline", str(tmp_path / "none.json")]
    assert main([*argv, "--out", str(tmp_path / "OUT")]) == 2
    err = capsys.readouterr().err
    assert "--baseline" in err and "--update-baseline" in err and not (tmp_path / "OUT").exists()
    assert work.nothing, work


def _documented_commands() -> list[list[str]]:
    """The `graspsim check` and `graspsim replay` lines of docs/ci.md's shell blocks, continuations joined."""
    import re
    import shlex

    text = (REPO / "docs" / "ci.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.DOTALL)
    lines = "\n".join(blocks).replace("\\\n", " ").splitlines()
    return [
        shlex.split(line.split("#")[0])[1:] for line in lines if line.startswith(("graspsim check", "graspsim replay"))
    ]


def test_the_documented_commands_parse():
    """docs/ci.md's commands are accepted by the parser as written (no flag renamed under them)."""
    from graspsim.cli import build_parser, parse_args

    commands = _documented_commands()
    assert len(commands) >= 3
    for argv in commands:
        assert parse_args(build_parser(), argv).func.__name__ in ("cmd_check", "cmd_replay"), argv
