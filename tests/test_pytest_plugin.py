"""The pytest plugin (graspsim.pytest_plugin, found through the `pytest11` entry point) as a user's tests use it.

Each case writes a user's test file and runs pytest on it (pytester).  The physical runs are conftest's gate
runs (`checked`, also tests/test_check.py's): made once in the session, reused here through `out=`, so these
cases decide without re-running.  The committed baseline is compared as the check compares it: the bit-identical
count is reported, and required to be every attempt only where the baseline was made on this machine.
"""

from __future__ import annotations

import json

import pytest

pytest_plugins = ["pytester"]


def _user_test(gate, name: str, **extra: object) -> str:
    """A user's test module calling the fixture on the kept run `gate.runs/name`."""
    arguments = {
        "policy": gate.policies[name],
        "protocol": str(gate.protocol),
        "baseline": str(gate.baseline),
        "min_rate": gate.min_rate,
        "attempts": gate.attempts[name],
        "out": str(gate.runs / name),
        **extra,
    }
    call = ", ".join(f"{key}={value!r}" for key, value in arguments.items())
    return f"def test_still_grasps(graspsim_check):\n    graspsim_check({call})\n"


@pytest.mark.slow
def test_the_plugin_fails_a_degraded_policy_with_the_commands_text(pytester, checked, gate):
    pytester.makepyfile(test_user=_user_test(gate, "degraded"))
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    output = result.stdout.str()
    for line in checked["degraded"][1].splitlines():  # every line `graspsim check` printed
        assert line in output, line
    assert "Traceback" not in output and "def test_still_grasps" not in output  # the explanation, no code dump


@pytest.mark.slow
def test_the_plugin_passes_the_unchanged_policy_and_returns_the_verdict(pytester, checked, gate):
    """The verdict `graspsim check` reaches, returned: passed, paired, the bit-identical count an int (every
    attempt where the committed baseline was made on this machine, gate.made_here)."""
    attempts = gate.attempts["unchanged"]
    exact = f" == {attempts}" if gate.made_here else f" in range({attempts + 1})"
    pytester.makepyfile(
        test_user=_user_test(gate, "unchanged").replace("    graspsim_check(", "    result = graspsim_check(")
        + "    assert result.passed and result.paired, result.explanation()\n"
        + f"    assert isinstance(result.identical, int) and result.identical{exact}, result.explanation()\n"
    )
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(passed=1)


@pytest.mark.slow
def test_update_baseline_from_the_command_line(pytester, checked, gate, run_command):
    """`pytest --graspsim-update-baseline` writes the baseline the test names (from the kept run here), and the
    same run checked against it repeats every outcome: a baseline made here."""
    written = pytester.path / "new-baseline.json"
    pytester.makepyfile(test_user=_user_test(gate, "unchanged").replace(repr(str(gate.baseline)), repr(str(written))))
    pytester.runpytest("-p", "no:cacheprovider", "--graspsim-update-baseline").assert_outcomes(passed=1)
    made = json.loads(written.read_text())
    attempts = gate.attempts["unchanged"]
    assert [row["index"] for row in made["attempts"]] == list(range(attempts))
    assert made["protocol"]["sha256"] == json.loads(gate.baseline.read_text())["protocol"]["sha256"]
    code, printed = run_command(gate.argv("unchanged")[:-1] + ["--baseline", str(written), "--quiet", "--json"])
    verdict = json.loads(printed)
    assert code == 0 and verdict["identical"] == attempts and verdict["discordant"] == [0, 0], verdict


def test_the_marker_selects_and_skips_checks(pytester):
    """A test taking the fixture is marked `graspsim` by itself; one importing the function marks itself; the
    marker is registered (--strict-markers accepts it)."""
    pytester.makepyfile(
        test_user="""
import pytest
from graspsim.pytest_plugin import graspsim_check

def test_takes_the_fixture(graspsim_check):
    assert callable(graspsim_check)

@pytest.mark.graspsim
def test_imports_the_function():
    assert callable(graspsim_check)

def test_plain():
    pass
"""
    )
    pytester.runpytest("-p", "no:cacheprovider", "--strict-markers", "-m", "graspsim").assert_outcomes(passed=2)
    skipped = pytester.runpytest("-p", "no:cacheprovider", "--strict-markers", "-m", "not graspsim")
    skipped.assert_outcomes(passed=1, deselected=2)
    assert "graspsim: a physical regression check" in pytester.runpytest("--markers").stdout.str()


def test_the_importable_function_fails_a_mistake_in_one_sentence(pytester, gate, tmp_path):
    """A missing baseline (nothing runs): the test fails with graspsim's one sentence, not a traceback."""
    missing = tmp_path / "none.json"
    pytester.makepyfile(
        test_user=f"""
from graspsim.pytest_plugin import graspsim_check

def test_still_grasps():
    graspsim_check(policy="oracle", protocol={str(gate.protocol)!r}, baseline={str(missing)!r}, min_rate=0.8)
"""
    )
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*graspsim check: error: *none.json*no such baseline file*--update-baseline*"])
    assert "Traceback" not in result.stdout.str()
