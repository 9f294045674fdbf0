"""Every mistake gets a sentence: a table of bad values for every flag of every command, built from the parser.

Each case runs `main([...])` in this process (a few run as a user would, in a subprocess) and must exit
non-zero with exactly one line on stderr that names the flag and the value, no traceback, and no run directory.
The table is derived from the parser's own actions, so a flag added without a bad-value case fails
`test_every_flag_has_a_case`.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from graspsim.cli import _light_levels, _non_negative_int, _positive_int, build_parser, command_parser, main

PARSER = build_parser()
COMMANDS = tuple(PARSER._subparsers._group_actions[0].choices)  # type: ignore[union-attr]
SKIPPED = {"-h", "--help", "--debug"}  # the help flag takes no value; --debug changes no behaviour but tracebacks

# flags whose values are free text: the bad values a user might type, and what the message must name
TEXT_CASES: dict[str, tuple[str, ...]] = {
    "--policy": ("no_such_policy", "no_such_module:make", "/nowhere/policy.py:make", "/nowhere/model.pt"),
    "--policy-arg": ("novalue",),
    "--objects": ("no_such_set", "/nowhere/set.toml"),
    "--target": ("bogus", "class:", "class:box"),  # class:box under the default single layout
    "--clutter-count": ("x", "0-3", "7-5", "5-x"),
    "--perturb": ("fog", "gaussian_noise=abc", "gaussian_noise=9"),
    "--set": ("no_such_set",),
    "--points": ("spin=1", "rotation=abc", "rotation=200", "shift"),
    "--skip": ("physics", "render,bogus"),
}
# out-of-range numbers for float config flags (a float that parses but that the config refuses)
FLOAT_CASES: dict[str, tuple[str, ...]] = {
    "--light-scale": ("-1", "nan"),
    "--grip-force": ("-5", "0", "nan", "inf"),
    "--close-speed": ("0", "0.01", "0.5", "nan"),  # outside the 2F-85's 20-150 mm/s
    "--lift-height": ("-1", "0", "0.5"),  # 0.5 m: above the arm's own lift
    "--hold": ("-1", "0", "nan"),
    "--protective-stop": ("-1", "0", "nan"),
}
# flags that name a place: a value that cannot be that place
PATH_CASES: dict[tuple[str, str], str] = {
    ("run", "--out"): "a_file",
    ("render", "--out"): "a_file",
    ("show", "--out"): "a_file/attempt.png",
    ("objects", "--sheet"): "a_file/sheet.png",
    ("sensitivity", "--out"): "a_file",
    ("bench", "--out"): "a_file/bench.json",
}


@dataclass(frozen=True)
class Case:
    command: str
    flag: str
    args: tuple[str, ...]
    value: str  # what the message must show

    def __str__(self) -> str:
        return f"{self.command} {' '.join(self.args)}"


def _flags(command: str) -> dict[str, argparse.Action]:
    parser = command_parser(PARSER, command)
    return {flag: a for a in parser._actions for flag in a.option_strings[:1] if flag not in SKIPPED}


def _typed_values(action: argparse.Action) -> tuple[str, ...]:
    """Bad values for a flag from its type and choices alone."""
    if action.nargs == 0:
        return ("=x",)  # a switch given a value
    if action.choices:
        return ("bogus",)
    if action.type is _positive_int:
        return ("abc", "0", "-2", "1.5")
    if action.type is _non_negative_int:
        return ("abc", "-1", "2.5")
    if action.type is float:
        return ("abc",)
    if action.type is _light_levels:
        return ("normal,Z", "", "bright")
    return ()


def _cases_of(command: str, flag: str, action: argparse.Action) -> list[Case]:
    values = _typed_values(action) + FLOAT_CASES.get(flag, ()) + TEXT_CASES.get(flag, ()) * (action.type is None)
    cases = []
    for value in values:
        if value.startswith("="):
            cases.append(Case(command, flag, (f"{flag}{value}",), value[1:]))
        else:
            cases.append(Case(command, flag, (flag, value), value))
    if (command, flag) in PATH_CASES:
        cases.append(Case(command, flag, (flag, PATH_CASES[command, flag]), PATH_CASES[command, flag]))
    return cases


def _foreign_cases(command: str) -> list[Case]:
    """Every flag some other command takes and this one does not: refused, naming it."""
    own = set(_flags(command))
    others = sorted({flag for other in COMMANDS for flag in _flags(other)} - own)
    return [Case(command, flag, (flag, "7"), flag) for flag in others]  # "7" may be read as RUN_DIR


MISSING = [
    Case("run", "--policy", (), "--policy"),  # no policy
    Case("render", "--out", (), "--out"),
    Case("show", "--out", (), "--out"),  # neither --out nor RUN_DIR
    Case("sensitivity", "--out", (), "--out"),
]


def all_cases() -> list[Case]:
    cases = []
    for command in COMMANDS:
        for flag, action in _flags(command).items():
            cases += _cases_of(command, flag, action)
        cases += _foreign_cases(command)
    return cases


CASES = all_cases()
# what each command needs to get past its required flags, so only the case's own flag is wrong
BASE = {
    "run": ("--policy", "oracle", "--out", "OUT"),
    "render": ("--out", "OUT"),
    "show": ("--out", "OUT/a.png"),
    "sensitivity": ("--out", "OUT"),
}


def _exit_code(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own refusals
        return int(exc.code or 0)


def _check(case: Case, argv: list[str], tmp_path: Path, code: int, err: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert code != 0, f"{case}: accepted"
    assert len(lines) == 1, f"{case}: {lines}"
    assert "Traceback" not in err
    assert case.flag in lines[0] and case.value in lines[0], f"{case}: {lines[0]}"
    assert not (tmp_path / "OUT").is_dir(), f"{case}: a run directory was made"


def _argv(case: Case, tmp_path: Path, base: bool = True) -> list[str]:
    (tmp_path / "a_file").write_text("not a directory")
    given = BASE.get(case.command, ()) if base else ()
    return [a.replace("OUT", str(tmp_path / "OUT")) for a in (case.command, *given)] + [
        str(tmp_path / a) if a.startswith("a_file") else a for a in case.args
    ]


def test_every_flag_has_a_case():
    """Each flag of each command gets at least one bad value, so no flag is left untested."""
    for command in COMMANDS:
        for flag, action in _flags(command).items():
            assert _cases_of(command, flag, action), f"{command} {flag}: no bad value in the table"
    assert len(CASES) + len(MISSING) >= 150, len(CASES)


@pytest.mark.parametrize("case", CASES, ids=str)
def test_a_bad_flag_is_one_sentence(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a default --out would land here
    argv = _argv(case, tmp_path)
    code = _exit_code(argv)
    captured = capsys.readouterr()
    _check(case, argv, tmp_path, code, captured.err)
    assert not (tmp_path / "runs").exists(), case


@pytest.mark.parametrize("case", MISSING, ids=str)
def test_a_missing_flag_is_one_sentence(case, tmp_path, capsys):
    code = _exit_code([case.command])
    err = capsys.readouterr().err
    _check(case, [case.command], tmp_path, code, err)
    assert "required" in err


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
        (["run", "--policy", "oracle", "--seed", "x", "--out", "OUT"], "--seed", "x"),
        (["run", "--policy", "oracle", "--grip-force", "-5", "--out", "OUT"], "--grip-force", "-5"),
        (["show", "--policy", "no_such_policy", "--out", "OUT/a.png"], "--policy", "no_such_policy"),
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


def test_an_unexpected_error_is_one_line_unless_debug(monkeypatch, capsys):
    import graspsim.cli as cli

    def broken(args):
        raise ZeroDivisionError("a bug in a command")

    monkeypatch.setattr(cli, "cmd_objects", broken)
    assert main(["objects"]) == 1
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "graspsim: error: ZeroDivisionError: a bug in a command (run with --debug for the traceback)"
    ]
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "objects"])
    with pytest.raises(ZeroDivisionError):
        main(["objects", "--debug"])
