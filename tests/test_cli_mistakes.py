"""Every mistake gets a sentence: a table of bad values for every flag of every command, built from the parser.

Each case runs `main([...])` in this process (a few run as a user would, in a subprocess) and must exit
non-zero with exactly one line on stderr that names the flag and the value, no traceback, and no run directory.
The table is derived from the parser's own actions, walked down nested commands ("dataset generate"), so a flag
or a command added without a bad-value case fails `test_every_flag_has_a_case`.  The dataset, training and
evaluation commands get a tiny dataset, so a case reaches their checks of the data; every case must be refused
before any scene is generated or any step trained.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from graspsim.cli import build_parser, main
from graspsim.commands import dataset as dataset_command
from graspsim.commands import evaluate as evaluate_command
from graspsim.commands import objects as objects_command
from graspsim.commands import run as run_command
from graspsim.commands import train as train_command
from graspsim.commands.backend_flags import memory_mb_arg
from graspsim.commands.compare import difference_arg
from graspsim.commands.dataset import AGREEMENT_INTERRUPTED as AGREEMENT_HINT
from graspsim.commands.evaluate import INTERRUPTED_HINT as EVALUATE_HINT
from graspsim.commands.flags import (
    attempt_count_arg,
    attempt_index_arg,
    count_arg,
    fraction_arg,
    light_levels_arg,
    non_negative_float_arg,
    non_negative_int_arg,
    positive_float_arg,
    probability_arg,
    worker_count_arg,
)
from graspsim.commands.train import INTERRUPTED_HINT as TRAIN_HINT
from graspsim.commands.train import focus_fraction_arg, zoom_range_arg
from graspsim.paths import PROTOCOLS_DIR


def _choosers(parser: argparse.ArgumentParser) -> list[argparse._SubParsersAction]:
    return [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]


def _command_paths(parser: argparse.ArgumentParser, above: tuple[str, ...] = ()) -> list[str]:
    """Every command a user runs, a nested one as its words ("dataset generate"): the parsers without actions."""
    paths = []
    for chooser in _choosers(parser):
        for name, child in chooser.choices.items():
            paths += _command_paths(child, (*above, name)) if _choosers(child) else [" ".join((*above, name))]
    return paths


GATE = str(PROTOCOLS_DIR / "ci-gate.toml")  # graspsim check's
GATE_BASELINE = str(Path(__file__).resolve().parent / "baselines" / "ci-gate-ggcnn.json")
PARSER = build_parser()
COMMANDS = tuple(_command_paths(PARSER))
SKIPPED = {"-h", "--help", "--debug"}  # the help flag takes no value; --debug changes no behaviour but tracebacks

# flags whose values are free text: the bad values a user might type, and what the message must name
TEXT_CASES: dict[str, tuple[str, ...]] = {
    "--policy": ("no_such_policy", "no_such_module:make", "/nowhere/policy.py:make", "/nowhere/model.pt"),
    "--policy-arg": ("novalue",),
    "--objects": ("no_such_set", "/nowhere/set.toml"),
    "--target": ("bogus", "class:", "class:box"),  # class:box under the default single layout
    "--clutter-count": ("x", "0-3", "7-5", "5-x"),
    "--perturb": ("fog", "gaussian_noise=abc", "gaussian_noise=9"),
    "--look": ("rael", "materials+", "real,shiny"),  # real,shiny: render takes several looks, each checked
    "--desk": ("marble", "white"),  # white: a desk's surface needs a look with materials; the default is plain
    "--depth-artefacts": ("flying_pixel", "edge_fattening", "multipath,multipath"),  # the default look is plain
    "--set": ("no_such_set",),
    "--points": ("spin=1", "rotation=abc", "rotation=200", "shift"),
    "--skip": ("physics", "render,bogus"),
    "--data": ("/nowhere/dataset", "a_file", "a_dir"),  # a_dir: a folder without a manifest.json
    "--device": ("bogus", "cuda:99"),
    "--protocol": ("/nowhere/protocol.toml",),
    "--perturb-set": ("fog", "gaussian_noise=abc", "gaussian_noise=9", ","),
    "--baseline": ("/nowhere/baseline.json", "a_file"),  # a_file: not JSON
    "--ray-address": ("127.0.0.1:1",),  # under the default --backend local: refused, not ignored
}
# out-of-range numbers for float config flags (a float that parses but that the config refuses)
FLOAT_CASES: dict[str, tuple[str, ...]] = {
    "--light-scale": ("-1", "nan", "1000"),  # 1000: past any light (a hundredfold lifts level D to a lit room's)
    "--grip-force": ("-5", "0", "nan", "inf", "500"),  # 500 N: past the 2F-85's 235 N
    "--close-speed": ("0", "0.01", "0.5", "nan"),  # outside the 2F-85's 20-150 mm/s
    "--lift-height": ("-1", "0", "0.5"),  # 0.5 m: above the arm's own lift
    "--hold": ("-1", "0", "nan", "1000"),  # 1000 s: a minute is already 30,000 physics steps
    "--protective-stop": ("-1", "0", "nan", "100000"),  # 100 kN: past any cobot's strength
    "--policy-timeout": ("-1", "0", "nan", "100000"),  # 100,000 s: a limit catches a hang, an hour at most
    "--worker-memory-mb": ("0", "100", "-5", "2.5", "x", "2000000"),  # 256 MB to 1 TB of address space
    "--test-fraction": ("-0.1", "1", "nan"),
}
# bad values by the flag's argparse type
TYPE_CASES: dict[object, tuple[str, ...]] = {
    count_arg: ("abc", "0", "-2", "1.5"),
    memory_mb_arg: ("abc", "0", "-5", "2.5"),
    attempt_count_arg: ("abc", "0", "-2", "1.5", "1000000000"),  # 10^9: more than a million attempts
    attempt_index_arg: ("abc", "-1", "2.5", "1000000"),  # no run holds attempt 10^6
    worker_count_arg: ("abc", "0", "-2", "1.5", "100000"),  # past 4 per core on any machine
    non_negative_int_arg: ("abc", "-1", "2.5"),
    float: ("abc",),
    light_levels_arg: ("normal,Z", "", "bright"),
    positive_float_arg: ("abc", "0", "-1", "nan", "inf"),
    non_negative_float_arg: ("abc", "-1", "nan", "inf"),
    probability_arg: ("abc", "-0.1", "1.5", "nan"),
    focus_fraction_arg: ("abc", "0.05", "1.5", "nan"),
    zoom_range_arg: ("abc", "0-1", "1.2-0.9", "0.9-x", "1-inf"),
    fraction_arg: ("abc", "0", "1", "-0.5", "nan"),
    difference_arg: ("abc", "0", "1", "-1", "nan"),
}
# values bad for one command's flag: places that cannot be written, values that exist but not for it
# (a_file: a file; a_dir: a folder; TINY: the tiny dataset, whose lights are normal and D)
COMMAND_CASES: dict[tuple[str, str], tuple[str, ...]] = {
    ("run", "--out"): ("a_file",),
    ("render", "--out"): ("a_file",),
    ("show", "--out"): ("a_file/attempt.png",),
    ("objects", "--sheet"): ("a_file/sheet.png",),
    ("sensitivity", "--out"): ("a_file",),
    ("bench", "--out"): ("a_file/bench.json",),
    ("dataset generate", "--out"): ("a_file", "TINY"),  # TINY: a dataset of other settings
    ("dataset agreement", "--out"): ("a_file/agreement.json", "a_dir"),
    ("train", "--policy"): ("oracle",),  # registered, but no network to train
    ("train", "--lights"): ("A",),
    ("train", "--rotation-deg"): ("200",),
    ("train", "--out"): ("a_file",),
    ("train", "--checkpoint"): ("a_file/ggcnn.pt", "a_dir"),
    ("train", "--tensorboard"): ("a_file", "a_file/events"),
    ("evaluate", "--lights"): ("A",),
    ("evaluate", "--out"): ("a_file/evaluate.json", "a_dir"),
    ("sweep", "--out"): ("a_file",),
    ("sweep", "--policy"): (",",),
    ("show", "--video"): ("out.gif", "a_file/out.mp4"),
    ("report", "--out"): ("a_file",),
    ("power", "--discordant"): ("0.05",),
    ("check", "--out"): ("a_file",),
    ("replay", "--out"): ("a_file/strip.png",),
    ("replay", "--video"): ("out.gif", "a_file/out.mp4"),
    ("replay", "--index"): ("999",),  # the gate baseline holds attempts 0-39
    ("export", "--out"): ("model.pt2", "a_file/model.onnx"),  # model.pt2: not the --format onnx suffix
}


@dataclass(frozen=True)
class Case:
    command: str
    flag: str
    args: tuple[str, ...]
    value: str  # what the message must show

    def __str__(self) -> str:
        return f"{self.command} {' '.join(self.args)}"


def command_parser(command: str) -> argparse.ArgumentParser:
    """The parser of a command path: its errors and help name the command."""
    parser = PARSER
    for word in command.split():
        parser = _choosers(parser)[0].choices[word]
    return parser


def _flags(command: str) -> dict[str, argparse.Action]:
    parser = command_parser(command)
    return {flag: a for a in parser._actions for flag in a.option_strings[:1] if flag not in SKIPPED}


def _typed_values(action: argparse.Action) -> tuple[str, ...]:
    """Bad values for a flag from its type and choices alone."""
    if action.nargs == 0:
        return ("=x",)  # a switch given a value
    if action.choices:
        return ("bogus",)
    return TYPE_CASES.get(action.type, ())


def _cases_of(command: str, flag: str, action: argparse.Action) -> list[Case]:
    values = _typed_values(action) + FLOAT_CASES.get(flag, ()) + TEXT_CASES.get(flag, ()) * (action.type is None)
    cases = []
    for value in values + COMMAND_CASES.get((command, flag), ()):
        if value.startswith("="):
            cases.append(Case(command, flag, (f"{flag}{value}",), value[1:]))
        else:
            cases.append(Case(command, flag, (flag, value), value))
    return cases


def _foreign_cases(command: str) -> list[Case]:
    """Every flag some other command takes and this one does not: refused, naming it."""
    own = set(_flags(command))
    others = sorted({flag for other in COMMANDS for flag in _flags(other)} - own)
    return [Case(command, flag, (flag, "7"), flag) for flag in others]  # "7" may be read as RUN_DIR


# each required flag left out of the command's BASE (the others given): refused, naming it
MISSING = [
    Case("run", "--policy", (), "--policy"),  # no policy
    Case("render", "--out", (), "--out"),
    Case("show", "--out", (), "--out"),  # neither --out nor RUN_DIR
    Case("sensitivity", "--out", (), "--out"),
    Case("dataset", "ACTION", (), "ACTION"),  # `graspsim dataset` without generate or agreement
    Case("dataset generate", "--scenes", (), "--scenes"),
    Case("dataset generate", "--out", (), "--out"),
    Case("dataset agreement", "--data", (), "--data"),
    Case("train", "--policy", (), "--policy"),
    Case("train", "--data", (), "--data"),
    Case("train", "--epochs", (), "--epochs"),
    Case("evaluate", "--policy", (), "--policy"),
    Case("evaluate", "--data", (), "--data"),
    Case("sweep", "--policy", (), "--policy"),
    Case("sweep", "--out", (), "--out"),
    Case("power", "--rate", (), "--rate"),
    Case("power", "--delta", (), "--delta"),
    Case("check", "--protocol", (), "--protocol"),
    Case("check", "--policy", (), "--policy"),
    Case("check", "--baseline", (), "--baseline"),
    Case("replay", "--index", (), "--index"),
    Case("export", "--policy", (), "--policy"),
    Case("export", "--format", (), "--format"),
    Case("export", "--out", (), "--out"),
]
# what no single flag's value says is wrong: a combination, refused before any work
COMBINATIONS = [
    Case("train", "--resume", ("--resume",), "last.pt"),  # nothing in OUT to resume
    Case("dataset", "ACTION", ("bogus",), "bogus"),  # neither generate nor agreement
]


def all_cases() -> list[Case]:
    cases = []
    for command in COMMANDS:
        for flag, action in _flags(command).items():
            cases += _cases_of(command, flag, action)
        cases += _foreign_cases(command)
    return cases + COMBINATIONS


CASES = all_cases()


def _first_of_each_flag_quick(cases: list[Case]) -> list:
    """The quick loop takes each (command, flag)'s first bad value and one refused flag of another command per
    command; `make test` takes them all (some 1,900 cases, 40 s of the quick loop otherwise)."""
    seen: set[tuple[str, str]] = set()
    params = []
    own = {command: set(_flags(command)) for command in COMMANDS}
    for case in cases:
        # another command's flag, refused: one such case per command is enough for the quick loop
        key = (case.command, case.flag if case.flag in own.get(case.command, ()) else "<another command's flag>")
        params.append(case if key not in seen else pytest.param(case, marks=pytest.mark.slow))
        seen.add(key)
    return params


# what each command needs to get past its required flags, so only the case's own flag is wrong; what could
# do work if a case were wrongly accepted is kept small (one scene, one worker, one step)
BASE = {
    "run": ("--policy", "oracle", "--out", "OUT"),
    "render": ("--out", "OUT"),
    "show": ("--out", "OUT/a.png"),
    "sensitivity": ("--out", "OUT"),
    "dataset generate": ("--scenes", "1", "--workers", "1", "--out", "OUT"),
    "dataset agreement": ("--data", "TINY", "--grasps", "1", "--workers", "1"),
    "train": ("--policy", "ggcnn", "--data", "TINY", "--epochs", "1", "--max-steps", "1", "--out", "OUT"),
    "evaluate": ("--policy", "random", "--data", "TINY"),  # the oracle cannot lay out hand-built scenes
    "sweep": ("--policy", "oracle", "--lights", "normal", "--attempts", "1", "--out", "OUT"),
    "report": ("a_dir",),
    "compare": ("a_dir", "a_dir"),
    "power": ("--rate", "0.8", "--delta", "-0.1", "--paired"),
    "check": ("--protocol", GATE, "--policy", "oracle", "--baseline", GATE_BASELINE, "--attempts", "1", "--out", "OUT"),
    "replay": (GATE_BASELINE, "--index", "0", "--out", "OUT/strip.png"),
    "export": ("--policy", "ggcnn", "--format", "onnx", "--out", "OUT/ggcnn.onnx"),
}


@pytest.fixture(scope="module")
def tiny(tiny_dataset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Nine scenes under normal and D light (conftest's, tests/test_evaluate.py's), for the commands that read a
    dataset."""
    return tiny_dataset.write(tmp_path_factory.mktemp("tiny") / "dataset")


def _exit_code(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own refusals
        return int(exc.code or 0)


def _place(token: str, tmp_path: Path, tiny: Path) -> str:
    """A token of the table as the command gets it: OUT, a_file and a_dir under tmp_path, TINY the dataset."""
    if token == "TINY":
        return str(tiny)
    if token.startswith(("a_file", "a_dir")):
        return str(tmp_path / token)
    return token.replace("OUT", str(tmp_path / "OUT"))


def _check(case: Case, tmp_path: Path, tiny: Path, code: int, err: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert code != 0, f"{case}: accepted"
    assert len(lines) == 1, f"{case}: {lines}"
    assert "Traceback" not in err
    value = _place(case.value, tmp_path, tiny)
    assert case.flag in lines[0] and value in lines[0], f"{case}: {lines[0]}"
    assert not (tmp_path / "OUT").exists(), f"{case}: a run directory was made"


def _argv(case: Case, tmp_path: Path, tiny: Path, given: tuple[str, ...]) -> list[str]:
    (tmp_path / "a_file").write_text("not a directory")
    (tmp_path / "a_dir").mkdir(exist_ok=True)
    return [*case.command.split(), *(_place(a, tmp_path, tiny) for a in (*given, *case.args))]


def _without(flag: str, argv: tuple[str, ...]) -> tuple[str, ...]:
    """argv without the flag and its value."""
    at = argv.index(flag) if flag in argv else len(argv)
    return argv[:at] + argv[at + 2 :]


def test_every_flag_has_a_case():
    """Each flag of each command gets at least one bad value, and each required one a MISSING case, so no flag
    is left untested; the nested commands are among those walked."""
    assert {"dataset generate", "dataset agreement", "train", "evaluate"} <= set(COMMANDS), COMMANDS
    missing = {(case.command, case.flag) for case in MISSING}
    for command in COMMANDS:
        for flag, action in _flags(command).items():
            assert _cases_of(command, flag, action), f"{command} {flag}: no bad value in the table"
            assert not action.required or (command, flag) in missing, f"{command} {flag}: no MISSING case"
        assert not any(a.required for a in _flags(command).values()) or command in BASE, f"{command}: no BASE"
    assert len(CASES) + len(MISSING) >= 150, len(CASES)


@pytest.mark.parametrize("case", _first_of_each_flag_quick(CASES), ids=str)
def test_a_bad_flag_is_one_sentence(case, tmp_path, tiny, capsys, monkeypatch, work):
    monkeypatch.chdir(tmp_path)  # a default --out would land here
    code = _exit_code(_argv(case, tmp_path, tiny, BASE.get(case.command, ())))
    captured = capsys.readouterr()
    _check(case, tmp_path, tiny, code, captured.err)
    assert not (tmp_path / "runs").exists(), case
    assert work.nothing, f"{case}: {work}"  # refused before any work: no scene compiled, none laid out


@pytest.mark.parametrize("case", MISSING, ids=str)
def test_a_missing_flag_is_one_sentence(case, tmp_path, tiny, capsys, monkeypatch, work):
    monkeypatch.chdir(tmp_path)
    code = _exit_code(_argv(case, tmp_path, tiny, _without(case.flag, BASE.get(case.command, ()))))
    err = capsys.readouterr().err
    _check(case, tmp_path, tiny, code, err)
    assert "required" in err
    assert work.nothing, f"{case}: {work}"


def test_render_refuses_light_and_says_why(capsys, tmp_path):
    code = _exit_code(["render", "--light", "D", "--out", str(tmp_path / "OUT")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--light D" in err and "--lights" in err
    assert not (tmp_path / "OUT").exists()


def test_abbreviations_are_not_taken():
    """`--light` must not quietly mean `--light-scale` or `--lights`, nor `--att` mean `--attempts`."""
    for argv in (["render", "--light", "D", "--out", "x"], ["run", "--policy", "oracle", "--att", "3"]):
        assert _exit_code(argv) == 2


@pytest.mark.parametrize(
    "argv, flag, value",
    [
        (["render", "--grip-force", "30", "--out", "OUT"], "--grip-force", "30"),
        # a fresh interpreter each (2 s): the quick loop keeps the first
        *(
            pytest.param(argv, flag, value, marks=pytest.mark.slow)
            for argv, flag, value in (
                (["run", "--policy", "oracle", "--seed", "x", "--out", "OUT"], "--seed", "x"),
                (["run", "--policy", "oracle", "--grip-force", "-5", "--out", "OUT"], "--grip-force", "-5"),
                (["show", "--policy", "no_such_policy", "--out", "OUT/a.png"], "--policy", "no_such_policy"),
            )
        ),
    ],
)
def test_as_a_user_types_it(tmp_path, argv, flag, value):
    """The same sentences from a fresh interpreter: nothing but one line on stderr, exit code 2."""
    argv = [a.replace("OUT", str(tmp_path / "OUT")) for a in argv]
    done = subprocess.run(
        [sys.executable, "-m", "graspsim.cli", *argv], capture_output=True, text=True, timeout=60, cwd=tmp_path
    )
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert flag in lines[0] and value in lines[0] and "Traceback" not in done.stderr
    assert not (tmp_path / "OUT").exists()


def test_a_nested_command_is_named_whole(capsys, tmp_path):
    """A flag another command takes is refused in the nested command's words, by its own parser."""
    assert _exit_code(["dataset", "generate", "--scenes", "1", "--out", str(tmp_path / "OUT"), "--policy", "x"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("graspsim dataset generate: error: dataset generate takes no --policy (given: --policy x)")
    assert not (tmp_path / "OUT").exists()


def test_train_refuses_a_folder_holding_a_run_unless_resumed(tiny, tmp_path, capsys):
    """A second `train` into a run folder would overwrite its save: refused before anything is written."""
    run = tmp_path / "run"
    (run / "stage1").mkdir(parents=True)
    (run / "stage1" / "last.pt").write_bytes(b"")  # a recipe's stage counts: its save is the run's too
    argv = ["train", "--policy", "ggcnn", "--data", str(tiny), "--epochs", "1", "--out", str(run)]
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--out" in err and str(run) in err and "--resume" in err
    assert sorted(p.name for p in run.rglob("*")) == ["last.pt", "stage1"]


@pytest.mark.parametrize(
    "module, name, argv, hint",
    [
        (train_command, "cmd_train", ["train", "--policy", "ggcnn", "--data", "TINY", "--epochs", "1"], TRAIN_HINT),
        (evaluate_command, "cmd_evaluate", ["evaluate", "--policy", "random", "--data", "TINY"], EVALUATE_HINT),
        (dataset_command, "cmd_agreement", ["dataset", "agreement", "--data", "TINY"], AGREEMENT_HINT),
        (run_command, "cmd_run", ["run", "--policy", "oracle"], "run the same command again to resume"),
    ],
    ids=["train", "evaluate", "dataset agreement", "run"],
)
def test_an_interrupted_command_says_how_to_go_on(module, name, argv, hint, tiny, tmp_path, capsys, monkeypatch):
    """Ctrl-C: one line in the command's own words (train goes on only with --resume), with what it saved."""

    def interrupted(args):
        raise KeyboardInterrupt("saved RUN_DIR/last.pt at step 3")

    monkeypatch.setattr(module, name, interrupted)  # main builds its parser anew, whose func is this one
    assert main([_place(a, tmp_path, tiny) for a in argv]) == 130
    err = capsys.readouterr().err
    assert err.splitlines() == [f"graspsim: interrupted (saved RUN_DIR/last.pt at step 3); {hint}"]
    assert ("--resume" in err) == (name == "cmd_train")


def test_an_unexpected_error_is_one_line_unless_debug(monkeypatch, capsys):
    def broken(args):
        raise ZeroDivisionError("a bug in a command")

    monkeypatch.setattr(objects_command, "cmd_objects", broken)
    assert main(["objects"]) == 1
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "graspsim: error: ZeroDivisionError: a bug in a command (run with --debug for the traceback)"
    ]
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "objects"])
    with pytest.raises(ZeroDivisionError):
        main(["objects", "--debug"])


@pytest.mark.parametrize(
    ("argv", "suggestion"),
    [
        (["run", "--policy", "oracle", "--atempts", "5"], "did you mean --attempts?"),
        (["bench", "--worker-attempts", "5"], "did you mean --workers-attempts?"),
        (["run", "--policy", "oracle", "--seeed", "3"], "did you mean --seed?"),
    ],
)
def test_a_mistyped_flag_names_the_flag_it_is_close_to(argv, suggestion, capsys):
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err.strip()
    assert f"takes no {argv[-2]}" in err and err.endswith(f"{suggestion} (see graspsim {argv[0]} --help)"), err


def test_a_flag_close_to_none_gets_no_suggestion(capsys):
    assert _exit_code(["run", "--policy", "oracle", "--zzz", "5"]) == 2
    assert "did you mean" not in capsys.readouterr().err
