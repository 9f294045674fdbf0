"""graspsim's pytest plugin (entry point `pytest11: graspsim`): a physical regression check inside a user's tests.

    from graspsim.pytest_plugin import graspsim_check       # or take the `graspsim_check` fixture

    def test_still_grasps(graspsim_check):
        graspsim_check(policy="my_pkg:make_policy", protocol="ci/gate.toml", baseline="ci/gate.json", min_rate=0.8)

The check is `graspsim check`'s (graspsim.studies.check): a failure fails the test with the same explanation.
A test that takes the fixture is marked `graspsim` by itself (a test that imports the function can say
`@pytest.mark.graspsim`), so `pytest -m graspsim` runs only them and `-m "not graspsim"` skips them.
`pytest --graspsim-update-baseline` writes the baselines instead of checking them.  This module imports
neither torch nor MuJoCo: every pytest session of a project that installs graspsim loads it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest

MARKER = "graspsim"
MARKER_HELP = f"{MARKER}: a physical regression check of a policy (graspsim check); select with -m {MARKER}"
UPDATE_OPTION = "--graspsim-update-baseline"


def graspsim_check(
    policy: str,
    protocol: str | Path,
    baseline: str | Path,
    min_rate: float = 0.0,
    attempts: int | None = None,
    out: str | Path | None = None,
    alpha: float = 0.05,
    workers: int = 1,
    policy_args: Mapping[str, Any] | None = None,
    update_baseline: bool = False,
) -> Any:
    """Run the protocol (or reuse a finished `out`) and fail the calling test, with `graspsim check`'s
    explanation, when the policy's success rate is below `min_rate` or significantly below the baseline's.
    Returns the CheckResult (graspsim.studies.check); with update_baseline, writes the baseline and returns
    its JSON instead."""
    from graspsim.errors import GraspsimError
    from graspsim.policy import PolicyRef
    from graspsim.studies import check

    ref = PolicyRef(policy, tuple((policy_args or {}).items()))
    try:
        if update_baseline:
            return check.update_baseline(protocol, ref, baseline, attempts, out, workers)
        result = check.run_check(protocol, ref, baseline, min_rate, alpha, attempts, out, workers)
    except GraspsimError as exc:  # a mistake in the arguments, the files or the policy: one sentence, no traceback
        pytest.fail(f"graspsim check: error: {exc}", pytrace=False)
    if not result.passed:
        pytest.fail(result.explanation(), pytrace=False)
    return result


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.getgroup("graspsim").addoption(
        UPDATE_OPTION,
        action="store_true",
        default=False,
        help="graspsim_check fixture: write each baseline from this run instead of checking against it",
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", MARKER_HELP)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A test that takes the fixture is a graspsim check, whether or not its author marked it."""
    for item in items:
        if "graspsim_check" in getattr(item, "fixturenames", ()) and item.get_closest_marker(MARKER) is None:
            item.add_marker(MARKER)


@pytest.fixture(name="graspsim_check")
def graspsim_check_fixture(request: pytest.FixtureRequest) -> Callable[..., Any]:
    """graspsim_check, with `--graspsim-update-baseline` from the command line applied."""
    update = bool(request.config.getoption(UPDATE_OPTION))

    def checked(*args: Any, **kwargs: Any) -> Any:
        kwargs.setdefault("update_baseline", update)
        return graspsim_check(*args, **kwargs)

    return checked


__all__ = ["MARKER", "graspsim_check"]
