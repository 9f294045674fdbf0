"""Inputs that would once exhaust a run or the machine are refused before anything is written (issue 27).

Each case runs the command in this process (conftest's `cli`) and must exit 2 with one line naming the flag or the
file's field and the value, having done no work (conftest's `work`: no scene compiled, no attempt laid out) and
left no run directory: an absurd --attempts (in a flag or a protocol file), --workers beyond the machine, a predict
that hangs at load under --policy-timeout, a value past any physical sense (light_scale 1e300), a protocol
description run.json would record whole, a hostile checkpoint (garbage, or a pickle that would run code: it does
not), an empty --out, control characters in what a message echoes.
"""

from __future__ import annotations

import builtins
import dataclasses
import time
import warnings
from pathlib import Path
from typing import Any

import pytest

from graspsim import cli as cli_module
from graspsim.commands.common import max_workers, used_workers
from graspsim.commands.run import run_request
from graspsim.config import MAX_ATTEMPTS, AttemptConfig, ExecutionConfig, SceneConfig, ScoringConfig, SensorConfig
from graspsim.errors import SpecError, escape_controls, shown_path, shown_value
from graspsim.policy import PolicyRef
from graspsim.protocol.request import MAX_DESCRIPTION_CHARS, RunRequest, check_protocol_text

PROTOCOL = """
name = "tiny"
seed = 0
attempts = {attempts}
description = "{description}"
[scene]
objects = "primitives"
light_scale = {light_scale}
"""
SLEEPER = """
import time

from graspsim_policies.baselines import OraclePolicy


class Sleeper(OraclePolicy):
    def predict(self, obs):
        time.sleep(100)  # far past any limit a test sets: the load check must give up on it


def make():
    return Sleeper()
"""


def _protocol(tmp_path: Path, attempts: int = 2, description: str = "", light_scale: float = 1.0) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(PROTOCOL.format(attempts=attempts, description=description, light_scale=light_scale))
    return path


def _refused(ran: Any, *named: str) -> str:
    """The one stderr line of a refusal (exit 2), which names everything in `named`."""
    assert ran.code == 2, (ran.code, ran.err)
    assert len(ran.lines) == 1, ran.lines
    assert "Traceback" not in ran.err
    for text in named:
        assert text in ran.lines[0], (text, ran.lines[0])
    return ran.lines[0]


# ---- finding 4: absurd attempt counts ------------------------------------------------------------------------------


def test_absurd_attempts_in_a_flag_are_refused_before_any_directory(cli, work, tmp_path):
    out = tmp_path / "run"
    ran = cli("run", "--policy", "oracle", "--attempts", "1000000000", "--out", str(out), "--quiet")
    line = _refused(ran, "--attempts", "1000000000", f"{MAX_ATTEMPTS:,}")
    assert "days" in line  # the reason, not just the number
    assert not out.exists() and work.nothing


def test_absurd_attempts_in_a_protocol_file_are_refused_naming_the_file(cli, work, tmp_path):
    out = tmp_path / "run"
    path = _protocol(tmp_path, attempts=1_000_000_000)
    ran = cli("run", "--protocol", str(path), "--policy", "oracle", "--out", str(out), "--quiet")
    _refused(ran, str(path), "attempts", "1000000000")
    assert not out.exists() and work.nothing


def test_a_request_from_python_is_bounded_too():
    with pytest.raises(SpecError, match="at most 1,000,000"):
        RunRequest(AttemptConfig(), PolicyRef("oracle"), MAX_ATTEMPTS + 1, 0)


@pytest.mark.slow
def test_the_directory_stays_usable_after_an_absurd_count(cli, tmp_path):
    """The refusals above leave nothing behind, so a sane run into the same --out goes ahead (the bug: the
    directory was claimed for 10^9 attempts and refused every smaller run for good)."""
    out = tmp_path / "run"
    path = _protocol(tmp_path, attempts=1_000_000_000)
    assert cli("run", "--policy", "oracle", "--attempts", "1000000000", "--out", str(out)).code == 2
    assert cli("run", "--protocol", str(path), "--policy", "oracle", "--out", str(out)).code == 2
    ran = cli("run", "--policy", "oracle", "--objects", "primitives", "--attempts", "1", "--out", str(out), "--quiet")
    assert ran.code == 0, ran.err
    assert (out / "summary.json").is_file()


# ---- finding 7: workers ---------------------------------------------------------------------------------------------


def test_workers_beyond_the_machine_are_refused_saying_why(cli, work, tmp_path):
    out = tmp_path / "run"
    ran = cli("run", "--policy", "oracle", "--attempts", "4", "--workers", "500", "--out", str(out))
    _refused(ran, "--workers", "500", f"at most {max_workers()}", "per CPU core")
    assert not out.exists() and work.nothing


@pytest.mark.parametrize("command", [("sweep", "--policy", "oracle"), ("dataset", "generate", "--scenes", "1")])
def test_every_command_bounds_its_workers(cli, work, tmp_path, command):
    ran = cli(*command, "--workers", "100000", "--out", str(tmp_path / "out"))
    _refused(ran, "--workers", "100000")
    assert work.nothing


def test_no_more_workers_than_attempts(cli, tmp_path, monkeypatch):
    """--workers 3 for 2 attempts runs 2 processes: a spare worker would load a scene and a policy for nothing."""
    from graspsim.protocol import runner

    given: list[int] = []

    def capture(request: Any, out: Any, workers: int = 1, **_: Any) -> Any:
        given.append(workers)
        raise KeyboardInterrupt  # stop here: the count is what this test is about

    monkeypatch.setattr(runner, "run_protocol", capture)
    cli("run", "--policy", "oracle", "--attempts", "2", "--workers", "3", "--out", str(tmp_path / "run"), "--quiet")
    assert given == [2]
    assert used_workers(8, 100) == 8 and used_workers(8, 1) == 1


# ---- finding 6: the load check under the per-attempt limit ---------------------------------------------------------


def test_a_predict_that_hangs_at_load_is_refused_within_the_limit(cli, work, tmp_path):
    policy = tmp_path / "sleeper.py"
    policy.write_text(SLEEPER)
    out = tmp_path / "run"
    started = time.monotonic()
    ran = cli(
        "run", "--policy", f"{policy}:make", "--policy-timeout", "1", "--attempts", "2", "--out", str(out), "--quiet"
    )
    took = time.monotonic() - started
    _refused(ran, "1 s limit", "--policy-timeout", "at load", "no attempt ran")
    assert took <= 20.0, took  # not 100 s: the sleeper was given up on (a generous bound on a loaded machine)
    assert work.resets == 0 and not out.exists()  # no attempt ran, no directory was claimed


@pytest.mark.slow
@pytest.mark.parametrize("command", ["protocol", "sweep", "check"])
def test_the_load_limit_holds_for_a_protocol_a_sweep_and_a_check(cli, work, tmp_path, command):
    policy = tmp_path / "sleeper.py"
    policy.write_text(SLEEPER)
    spec, out = f"{policy}:make", str(tmp_path / "out")
    protocol = _protocol(tmp_path)
    protocol.write_text(protocol.read_text() + "[execution]\npolicy_timeout_s = 1\n")
    argv = {
        "protocol": ("run", "--protocol", str(protocol), "--policy", spec, "--out", out),
        "sweep": ("sweep", "--policy", spec, "--lights", "normal", "--attempts", "1", "--policy-timeout", "1"),
        "check": ("check", "--protocol", "ci-gate", "--policy", spec, "--baseline", str(tmp_path / "b.json"))
        + ("--update-baseline", "--attempts", "1", "--policy-timeout", "1", "--out", out),
    }[command]
    if command == "sweep":
        argv += ("--out", out)
    started = time.monotonic()
    ran = cli(*argv, "--quiet")
    assert time.monotonic() - started <= 20.0
    _refused(ran, "1 s limit", "--policy-timeout")
    assert work.resets == 0 and not Path(out).exists()


def test_policy_timeout_is_a_config_flag(tmp_path):
    """--policy-timeout lands in ExecutionConfig.policy_timeout_s (so a protocol file sets it too, and run.json
    records it), for run, sweep and check alike."""
    from graspsim.commands import sweep as sweep_command

    parser = cli_module.build_parser()
    args = cli_module.parse_args(parser, ["run", "--policy", "oracle", "--policy-timeout", "5"])
    assert run_request(args).config.execution.policy_timeout_s == 5.0
    args = parser.parse_args(["sweep", "--policy", "oracle", "--out", "x", "--policy-timeout", "5"])
    assert sweep_command.sweep_request(args).config.execution.policy_timeout_s == 5.0
    args = parser.parse_args(["check", "--protocol", "ci-gate", "--policy", "oracle", "--baseline", "b.json"])
    assert args.policy_timeout is None  # the protocol's own limit unless typed
    args = parser.parse_args(["sensitivity", "--out", "x"])
    assert not hasattr(args, "policy_timeout")  # the oracle-spoiled policy of sensitivity never hangs


def test_an_absurd_policy_timeout_is_refused(cli, work, tmp_path):
    ran = cli("run", "--policy", "oracle", "--policy-timeout", "1e9", "--out", str(tmp_path / "run"))
    _refused(ran, "--policy-timeout", "1000000000.0", "at most 3,600 s")
    assert work.nothing


# ---- finding 9: upper bounds on every number, and on the text a record holds ---------------------------------------


def _numeric_fields() -> list[tuple[type, str, Any]]:
    """(config class, field, an absurd value of its type) for every number a config holds."""
    rows = []
    for cls in (SceneConfig, SensorConfig, ExecutionConfig, ScoringConfig):
        for f in dataclasses.fields(cls):
            kind = str(f.type)
            if kind.startswith("int"):
                rows.append((cls, f.name, 10**12))
            elif kind.startswith("float"):
                rows.append((cls, f.name, 1e300))
    return rows


@pytest.mark.parametrize("cls, name, value", _numeric_fields(), ids=lambda x: getattr(x, "__name__", str(x)))
def test_every_numeric_field_has_an_upper_bound(cls, name, value):
    """No number a config holds is unbounded above: 1e300 (or 10^12) is refused with a reason, not run (a
    light_scale of 1e300 overflowed float32 images into white and the run went on)."""
    with pytest.raises(SpecError) as caught:
        cls(**{name: value})
    assert caught.value.field == name and caught.value.reason.startswith("must be")


def test_light_scale_1e300_is_refused_by_flag_and_by_file(cli, work, tmp_path):
    out = tmp_path / "run"
    ran = cli("run", "--policy", "oracle", "--light-scale", "1e300", "--out", str(out), "--quiet")
    _refused(ran, "--light-scale", "1e+300", "at most 100")
    path = _protocol(tmp_path, light_scale=1e300)
    ran = cli("run", "--protocol", str(path), "--policy", "oracle", "--out", str(out), "--quiet")
    _refused(ran, str(path), "scene.light_scale", "at most 100")
    assert not out.exists() and work.nothing


def test_too_many_interferences_are_refused():
    with pytest.raises(SpecError, match="at most 16 interferences"):
        SensorConfig(perturbations=(("gaussian_noise", 0.01),) * 17)


def test_a_huge_protocol_description_is_refused_in_one_short_line(cli, work, tmp_path):
    """run.json and summary.json record the description whole: five times the bound is refused,
    and the refusal is one short line, not the description echoed back."""
    out = tmp_path / "run"
    path = _protocol(tmp_path, description="x" * 5 * MAX_DESCRIPTION_CHARS)
    ran = cli("run", "--protocol", str(path), "--policy", "oracle", "--out", str(out), "--quiet")
    line = _refused(ran, "description")
    assert len(line) < 1000, len(line)
    assert not out.exists() and work.nothing
    with pytest.raises(SpecError, match=f"at most {MAX_DESCRIPTION_CHARS:,} characters"):
        check_protocol_text({"name": "x", "file": "x.toml", "description": "y" * (MAX_DESCRIPTION_CHARS + 1)})


@pytest.mark.parametrize(
    "args, named",
    [
        (("--policy-arg", "k=" + "v" * 5000), "at most 4,096"),
        (("--policy-arg", "k=\x1b[2J"), "control character"),
        (("--policy", "x" * 5000), "at most 4,096"),
        (tuple(a for i in range(65) for a in ("--policy-arg", f"k{i}=1")), "at most 64"),
    ],
    ids=["long-value", "control-value", "long-policy", "too-many"],
)
def test_policy_text_a_record_would_hold_is_bounded(cli, work, tmp_path, args, named):
    argv = ["run", "--policy", "oracle", *args, "--out", str(tmp_path / "run"), "--quiet"]
    if argv.count("--policy") > 1:
        argv[1:3] = []  # the case's own --policy replaces the oracle
    line = _refused(cli(*argv), named)
    assert len(line) < 600 and "\x1b" not in line
    assert work.nothing


def test_a_long_value_is_shown_cut_in_a_message():
    text = shown_value("z" * 10**6)
    assert len(text) < 250 and "1,000,000 characters" in text
    assert shown_value(0.5) == "0.5"


# ---- finding 10: checkpoints, an empty --out, control characters ---------------------------------------------------


class _Runs:
    """A pickle that would run code when loaded: exec writes the marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return builtins.exec, (f"open({str(self.marker)!r}, 'w').write('ran')",)


def _hostile_files(tmp_path: Path) -> dict[str, Path]:
    import pickle

    import torch

    marker = tmp_path / "the_pickle_ran"
    files = {"garbage": tmp_path / "garbage.pt", "pickle": tmp_path / "code.pt", "torch": tmp_path / "code_zip.pt"}
    files["garbage"].write_bytes(bytes(range(256)) * 8)
    files["pickle"].write_bytes(pickle.dumps({"state_dict": _Runs(marker)}, protocol=2))
    torch.save({"state_dict": _Runs(marker)}, files["torch"])
    return files


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["garbage", "pickle", "torch"])
def test_a_hostile_checkpoint_is_one_sentence_and_runs_nothing(cli, work, tmp_path, kind):
    """torch's weights_only loader refuses it; graspsim says so in its own sentence, naming the file, without
    torch's warnings or its advice to retry with weights_only=False (which would run the file's code)."""
    path = _hostile_files(tmp_path)[kind]
    out = tmp_path / "run"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ran = cli("run", "--policy", "ggcnn", "--policy-arg", f"checkpoint={path}", "--out", str(out), "--quiet")
    line = _refused(ran, str(path), "does not load")
    assert "weights_only" not in line and "torch.load" not in line
    assert not [w for w in caught if "torch" in str(w.filename)], [str(w.message) for w in caught]
    assert not (tmp_path / "the_pickle_ran").exists()  # the pickle's code never ran
    if kind != "garbage":
        assert "object exec" in line and "nothing in it was run" in line  # what it asked for, and that it did not
    assert not out.exists() and work.nothing


def test_an_empty_out_is_refused(cli, work, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where the default runs/... would have gone
    for argv in (("run", "--policy", "oracle"), ("render",), ("sweep", "--policy", "oracle")):
        ran = cli(*argv, "--out", "")
        _refused(ran, "--out ''", "empty path")
    assert not list(tmp_path.iterdir()) and work.nothing


def test_control_characters_in_an_echoed_path_are_escaped(cli, work, tmp_path):
    (tmp_path / "a_file").write_text("not a folder")
    hostile = tmp_path / "a_file" / "\x1b[2J\x1b[31mred\u202e"
    ran = cli("run", "--policy", "oracle", "--out", str(hostile), "--quiet")
    line = _refused(ran, "--out", "\\x1b[2J", "\\u202e")
    assert "\x1b" not in ran.err and "\u202e" not in ran.err
    ran = cli("run", "--policy", "oracle", "\x1b[2Jstray", "--out", str(tmp_path / "run"))  # argparse's own message
    assert ran.code == 2 and "\x1b" not in ran.err and "\\x1b[2Jstray" in ran.err
    assert shown_path("runs/\x1b]0;title\x07") == repr("runs/\x1b]0;title\x07")
    assert shown_path("runs/plain") == "runs/plain"
    assert escape_controls("ok \x9b1m é") == "ok \\x9b1m é"
    assert work.nothing and line
