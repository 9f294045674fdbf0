"""Runs a user can live with: a run that grows on resume, a refusal that names what differs, a default --out
that names the run, a table header that tells runs apart, a broken policy that fails the command, and
`graspsim show RUN_DIR --index N`."""

from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path

import pytest

from graspsim.cli import main
from graspsim.commands.run import default_out
from graspsim.config import AttemptConfig, ExecutionConfig, SceneConfig, SensorConfig
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef
from graspsim.protocol.journal import DifferentRunError
from graspsim.protocol.runner import RunRequest, run_protocol
from graspsim.records import read_journal
from graspsim.report.summary import format_table

CONFIG = AttemptConfig()
SEED = 4
UNTIMED = ("wall_s", "timings")


def _request(attempts: int, config: AttemptConfig = CONFIG, policy: str = "random") -> RunRequest:
    # the random policy gives a mix of outcomes, so a kept or rerun attempt that went wrong would show
    return RunRequest(config, PolicyRef(policy), attempts, SEED)


def _records(out: Path) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k != "timings"} for _, r in sorted(read_journal(out / "attempts.jsonl").items())
    ]


def _untimed(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in UNTIMED}


@pytest.fixture(scope="module")
def full_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("full")
    run_protocol(_request(6), out)
    return out


@pytest.mark.slow  # a run, grown on resume
def test_a_run_grown_on_resume_equals_the_run_in_one_go(full_run, tmp_path):
    """3 attempts, then the same run with 6: the first 3 are kept, 3 more run; all equals a 6-attempt run."""
    out = tmp_path / "grown"
    run_protocol(_request(3), out)
    first = (out / "attempts.jsonl").read_text().splitlines()
    summary = run_protocol(_request(6), out)
    assert (out / "attempts.jsonl").read_text().splitlines()[:3] == first  # kept, not rerun
    assert _records(out) == _records(full_run)
    assert len({r["outcome"]["category"] for r in _records(out)}) > 1  # a mix: equality says something
    assert _untimed(summary) == _untimed(json.loads((full_run / "summary.json").read_text()))
    assert json.loads((out / "run.json").read_text())["attempts"] == 6  # the latest request


def test_a_run_does_not_shrink(full_run):
    with pytest.raises(SpecError, match="may grow, not shrink") as info:
        run_protocol(_request(2), full_run)
    assert "6" in str(info.value) and info.value.field == "attempts"
    assert len(_records(full_run)) == 6  # nothing dropped


def test_a_refused_resume_names_the_fields_that_differ(full_run):
    dark = AttemptConfig(scene=SceneConfig(light="D"), execution=ExecutionConfig(grip_force_n=30.0))
    with pytest.raises(DifferentRunError) as info:
        run_protocol(_request(6, dark), full_run)
    assert info.value.differences == [
        ("execution.grip_force_n", 40.0, 30.0),
        ("scene.light", "normal", "D"),
    ]
    message = str(info.value)
    assert "scene.light 'normal' there, 'D' here" in message and "another --out" in message
    assert len(message) < 300 and "\n" not in message  # the two fields, never the whole config
    with pytest.raises(DifferentRunError, match="policy.spec 'random' there, 'oracle' here"):
        run_protocol(_request(6, policy="oracle"), full_run)


def test_the_default_out_names_the_run():
    assert default_out(RunRequest(CONFIG, PolicyRef("oracle"), 20, 0)) == Path(
        "runs/oracle-ec66-primitives-single-normal"
    )
    config = AttemptConfig(
        scene=SceneConfig(robot="kinova", objects="household30", layout="clutter", light="D", light_scale=0.5),
        sensor=SensorConfig(camera="d435i", perturbations=(("gaussian_noise", 0.05), ("gridmask", 3.0))),
    )
    ref = PolicyRef("/home/me/nets/my_policy.py:make_policy", (("size", 160),))
    assert default_out(RunRequest(config, ref, 20, 7)) == Path(
        "runs/my_policy+size=160-kinova-household30-clutter-Dx0.5-gaussian_noise0.05+gridmask3-d435i-s7"
    )


def test_the_run_directory_is_printed_even_when_quiet(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--policy", "oracle", "--attempts", "1", "--light", "B", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.strip().splitlines() == ["run directory runs/oracle-ec66-primitives-single-B"]
    assert (tmp_path / "runs/oracle-ec66-primitives-single-B/summary.json").exists()


def _summary_of(config: AttemptConfig) -> dict:
    from graspsim.report.summary import summarise

    return summarise([], RunRequest(config, PolicyRef("oracle"), 1, 0).identity_json())


def test_the_table_header_tells_runs_apart():
    headers = {}
    for name, config in {
        "default": CONFIG,
        "B": AttemptConfig(scene=SceneConfig(light="B")),
        "D": AttemptConfig(scene=SceneConfig(light="D")),
        "noise": AttemptConfig(sensor=SensorConfig(perturbations=(("gaussian_noise", 0.05),))),
        "grip": AttemptConfig(execution=ExecutionConfig(grip_force_n=25.0), sensor=SensorConfig(camera="d435i")),
    }.items():
        headers[name] = format_table(_summary_of(config)).split("\nsuccess ")[0]
    assert len(set(headers.values())) == len(headers), headers
    assert "light normal" in headers["default"] and "not default" not in headers["default"]
    assert "light D" in headers["D"] and "perturb gaussian_noise=0.05" in headers["noise"]
    assert "grip_force_n 25.0" in headers["grip"] and "camera d435i" in headers["grip"]


NAN_AFTER_FIRST = textwrap.dedent(
    """
    import math
    from graspsim import GraspPrediction

    class NanAfterFirst:
        '''A sound grasp on the first call (a load-time check passes), NaN on every call after it.'''

        calls = 0

        def predict(self, obs):
            self.calls += 1
            u = obs.width / 2 if self.calls == 1 else math.nan
            return GraspPrediction(u, obs.height / 2, 0.0, 40.0)

    def make():
        return NanAfterFirst()
    """
)


def test_a_run_that_fails_in_the_policy_fails_the_command(tmp_path, capsys):
    policy = tmp_path / "nan_policy.py"
    policy.write_text(NAN_AFTER_FIRST)
    args = ["run", "--policy", f"{policy}:make", "--attempts", "4", "--out", str(tmp_path / "nan")]
    assert main(args) == 3
    captured = capsys.readouterr()
    last = captured.err.strip().splitlines()[-1]
    assert re.match(r"graspsim: error: [34] of 4 attempts ended in policy_error or invalid_prediction", last), last
    assert "--allow-errors" in last
    table = captured.out.split("most frequent errors:")[1]
    assert re.search(r"[34] x .*nan", table, re.IGNORECASE), table  # the message, with its count
    assert main([*args, "--allow-errors", "--quiet"]) == 0  # the same run, accepted
    summary = json.loads((tmp_path / "nan" / "summary.json").read_text())
    assert summary["errors"][0]["count"] >= 3


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("finished")
    run_protocol(RunRequest(AttemptConfig(scene=SceneConfig(light="B")), PolicyRef("random"), 3, SEED), out)
    return out


@pytest.mark.slow  # finished_run: a run, then show re-runs an attempt
def test_show_run_dir_reproduces_the_journal(finished_run, capsys):
    index = 2
    logged = read_journal(finished_run / "attempts.jsonl")[index]["outcome"]["category"]
    assert main(["show", str(finished_run), "--index", str(index)]) == 0
    line = capsys.readouterr().out.strip()
    image = finished_run / f"attempt-{SEED}-{index}.png"
    assert line == f"{image}: attempt {index} of seed {SEED}: {logged} (as in the journal)"
    assert image.stat().st_size > 10_000


@pytest.mark.slow  # finished_run
def test_show_run_dir_refuses_flags_the_run_decides(finished_run, capsys):
    assert main(["show", str(finished_run), "--light", "D"]) == 2
    assert "--light 'D'" in capsys.readouterr().err
    assert main(["show", str(finished_run), "--index", "3"]) == 2
    assert "holds attempts 0-2" in capsys.readouterr().err
    assert main(["show", str(finished_run.parent), "--index", "0"]) == 2
    assert "not a graspsim run directory" in capsys.readouterr().err  # its parent holds no run.json


@pytest.mark.slow  # a run and show
def test_show_out_may_be_a_folder(tmp_path):
    folder = tmp_path / "frames"
    assert main(["show", "--seed", "1", "--index", "0", "--out", str(folder)]) == 0
    assert (folder / "attempt-1-0.png").stat().st_size > 10_000
