"""The physical regression check (`graspsim check`, the pytest plugin): run a protocol, or reuse a finished run
of it, and decide whether the policy still grasps as well as a committed baseline says it did.

This module is the check's entry (what the command, the plugin and the tests call): the candidate's run, made or
reused, and the whole check.  The baseline file is graspsim.studies.check_baseline's, the decision and its
explanation graspsim.studies.check_verdict's (the paired test there is graspsim.report.pairing's, shared with
`graspsim compare`); their public names are named here too.
"""

from __future__ import annotations

import contextlib
import shlex
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from graspsim.policy import PolicyRef
from graspsim.protocol.protocol_file import Protocol, load_protocol
from graspsim.protocol.request import RunRequest
from graspsim.protocol.runner import run_protocol
from graspsim.provenance import machine, machine_differences
from graspsim.records import read_journal
from graspsim.studies.check_baseline import (
    BASELINE_FORMAT,
    Baseline,
    Record,
    attempt_row,
    baseline_json,
    load_baseline,
    outcome_sha256,
    protocol_differences,
    refuse_other_protocol,
    write_baseline,
)
from graspsim.studies.check_verdict import (
    CROSS_MACHINE_FLIP_RATE,
    DEFAULT_ALPHA,
    MACHINE_CAVEAT,
    PAIRED_TEST,
    UNPAIRED_TEST,
    CheckResult,
    Regression,
    decide,
    format_result,
    replay_command,
)

# ---- running (or reusing) the candidate ----------------------------------------------------------------------------


@contextlib.contextmanager
def _run_dir(out: str | Path | None) -> Iterator[Path]:
    """`out` (kept: a finished run there is reused), or a temporary folder removed afterwards."""
    if out is not None:
        yield Path(out)
        return
    with tempfile.TemporaryDirectory(prefix="graspsim-check-") as folder:
        yield Path(folder) / "run"


def run_candidate(
    request: RunRequest,
    out: str | Path | None,
    workers: int = 1,
    on_record: Callable[[Record], None] | None = None,
    on_start: Callable[[], None] | None = None,
    backend: Any = None,
) -> tuple[dict[str, Any], list[Record]]:
    """The request's summary and records: run, or resumed and reused from `out` where it holds the same run
    (run_protocol's journal refuses another run's directory, naming what differs)."""
    with _run_dir(out) as folder:
        summary = run_protocol(
            request, folder, workers=workers, on_record=on_record, on_start=on_start, backend=backend
        )
        journal = read_journal(folder / "attempts.jsonl")
    records = [journal[i] for i in sorted(journal) if i < request.attempts]
    return summary, records


# ---- the whole check, as the command and the plugin call it -------------------------------------------------------


def check_request(protocol: Any, policy: PolicyRef, attempts: int | None) -> RunRequest:
    """The candidate's run: the protocol (a path or a loaded Protocol) under the policy."""
    loaded = protocol if isinstance(protocol, Protocol) else load_protocol(protocol)
    return loaded.request(policy, attempts)


def run_check(
    protocol: Any,
    policy: PolicyRef,
    baseline: str | Path,
    min_rate: float = 0.0,
    alpha: float = DEFAULT_ALPHA,
    attempts: int | None = None,
    out: str | Path | None = None,
    workers: int = 1,
    on_record: Callable[[Record], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> CheckResult:
    """Run (or reuse `out`) and decide against the baseline file; the baseline is read before anything runs."""
    loaded = load_baseline(baseline)
    request = check_request(protocol, policy, attempts)
    summary, records = run_candidate(request, out, workers, on_record, on_start)
    return decide(loaded, request, records, min_rate, alpha, here=summary.get("machine"))


def update_command(request: Any, path: Path) -> str:
    """The command that makes this baseline again (recorded in it, so a reader knows how it was made)."""
    words = ["graspsim", "check", "--protocol", str(request.protocol.get("file")), "--policy", request.policy.spec]
    words += [f"--policy-arg={k}={v}" for k, v in request.policy.args]
    return shlex.join([*words, "--attempts", str(request.attempts), "--baseline", str(path), "--update-baseline"])


def update_baseline(
    protocol: Any,
    policy: PolicyRef,
    baseline: str | Path,
    attempts: int | None = None,
    out: str | Path | None = None,
    workers: int = 1,
    on_record: Callable[[Record], None] | None = None,
    on_start: Callable[[], None] | None = None,
    flag: str | None = None,
) -> dict[str, Any]:
    """Run (or reuse `out`) and write its baseline; one made from another protocol is refused before the run."""
    path = Path(baseline)
    request = check_request(protocol, policy, attempts)
    refuse_other_protocol(path, dict(request.protocol), flag)
    summary, records = run_candidate(request, out, workers, on_record, on_start)
    data = baseline_json(request, summary, records, update_command(request, path))
    write_baseline(path, data)
    return data


__all__ = [
    "BASELINE_FORMAT",
    "CROSS_MACHINE_FLIP_RATE",
    "DEFAULT_ALPHA",
    "MACHINE_CAVEAT",
    "PAIRED_TEST",
    "UNPAIRED_TEST",
    "Baseline",
    "CheckResult",
    "Regression",
    "attempt_row",
    "baseline_json",
    "check_request",
    "decide",
    "format_result",
    "load_baseline",
    "machine",
    "machine_differences",
    "outcome_sha256",
    "protocol_differences",
    "refuse_other_protocol",
    "replay_command",
    "run_candidate",
    "run_check",
    "update_baseline",
    "update_command",
    "write_baseline",
]
