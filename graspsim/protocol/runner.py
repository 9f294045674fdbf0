"""Running a protocol: validate the request, claim the run directory, run what is pending, summarise.

An attempt is a pure function of (config, policy, seed, index) (graspsim.protocol.attempt); where the
attempts run is a Backend's business (graspsim.protocol.backends); the run directory and its journal are
graspsim.protocol.journal's.  Each finished record is appended to attempts.jsonl (flushed) as it arrives, so
a killed run resumes from the journal and loses nothing, and outcomes do not depend on the backend, the
number of workers or their order.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

from graspsim import config as config_module
from graspsim import provenance
from graspsim.policy import load_policy
from graspsim.protocol.backends import Backend, default_backend
from graspsim.protocol.journal import RunDirectory
from graspsim.protocol.request import RunRequest
from graspsim.protocol.seeds import attempt_rng, sensor_rng
from graspsim.records import ATTEMPTS_FILE, RUN_FILE, SUMMARY_FILE, read_journal
from graspsim.report.summary import summarise

ProgressFn = Callable[[dict[str, Any]], None]


_SAID: set[str] = set()  # the load notes this process has printed


def validate_request(request: RunRequest, loaded: Callable[[], None] | None = None) -> dict[str, Any]:
    """Fail before any file exists: a policy that cannot load, or that does not keep its contract on a probe
    observation of the protocol's camera (graspsim.policy_check), and a scene its object set cannot hold.  The
    policy built here is only checked and dropped: the attempts load their own.  `loaded` is called once the
    policy has loaded, before the probe's second of rendering (run_protocol starts a pool's workers there, so a
    mistyped policy fails before any worker exists).  Returns what the summary and the run's header carry of the
    check: `policy_check`, its notes (each also printed on stderr as it is found, before any attempt), and for a
    map network `feed`, every convention it is fed with and where each came from (graspsim.feeding)."""
    from graspsim.policy_check import check_policy

    policy = load_policy(request.policy)
    if loaded is not None:
        loaded()
    notes = check_policy(policy, request.config, request.policy.spec)
    for note in notes:
        said = f"graspsim: note: {request.policy.spec}: {note}"
        if said not in _SAID:  # a sweep's cells run the same policy: one line per note, not one per cell
            _SAID.add(said)
            print(said, file=sys.stderr, flush=True)
    validate_scene = getattr(config_module, "validate_scene", None)  # graspsim.config's check, where present
    if validate_scene is not None:
        validate_scene(request.config)
    found: dict[str, Any] = {"policy_check": notes} if notes else {}
    feed = getattr(policy, "feed", None)
    if feed is not None and hasattr(feed, "declared"):
        sources = dict(getattr(policy, "feed_sources", {}))
        profiles = sorted({s.split(" ")[1] for s in sources.values() if s.startswith("profile ")})
        line = f"profile {profiles[0]}: {feed.summary()}" if profiles else feed.summary()
        found["feed"] = {"summary": line, "values": feed.declared(), "from": sources}
    return found


def run_protocol(
    request: RunRequest,
    out_dir: str | Path,
    workers: int = 1,
    on_record: ProgressFn | None = None,
    on_start: Callable[[], None] | None = None,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """Run (or resume, or grow) the attempts of a request into out_dir; returns the summary (also written).

    A directory holding the same run with fewer attempts keeps them and runs the rest (run.json then records
    this request's count); one holding more, or another run, is refused before anything is written
    (SpecError, DifferentRunError naming the fields that differ); one another live process holds is refused
    (graspsim.atomic.FolderHeldError naming it).  Journal lines that are no record of this run are set aside
    to attempts.refused.jsonl, one stderr warning per kind, and their attempts run again.
    on_start is called once the request and the run directory have been accepted, before any record.
    backend: where the attempts run (default: in-process for one worker, a process pool for more).
    run.json and summary.json record the machine that started the run (graspsim.provenance); a resume under
    another machine's versions or CPU flags prints one note on stderr (resume_note)."""
    backend = backend or default_backend(min(workers, request.attempts))  # never a worker with no attempt
    start, stop_unused = getattr(backend, "start", None), getattr(backend, "stop_unused", None)
    try:  # a pool's workers start up while this process probes the policy
        checked = validate_request(request, (lambda: start(request)) if start is not None else None)
        run_dir = RunDirectory(out_dir)
        with run_dir.held():  # before run.json is read, until the summary is written: one process per directory
            summary = _run_held(request, run_dir, backend, on_record, on_start, checked)
    finally:
        if stop_unused is not None:  # workers start() spawned that map() never took (a refused request, no work)
            stop_unused()
    return summary


def _run_held(
    request: RunRequest,
    run_dir: RunDirectory,
    backend: Backend,
    on_record: ProgressFn | None,
    on_start: Callable[[], None] | None,
    checked: dict[str, Any] | None = None,
) -> dict[str, Any]:
    identity = request.identity_json()
    run_dir.claim(identity)
    scan = run_dir.finished(identity, _object_ids(request))
    for warning in run_dir.refusal_warnings(scan):  # always, as the machine note: what was not counted
        print(warning, file=sys.stderr, flush=True)
    done = scan.records
    pending = PendingAttempts(request.attempts, done)
    _note_machine(run_dir, bool(done), bool(pending))
    if on_start:
        on_start()
    for rec in done.values():
        if on_record:
            on_record(rec)
    started = time.perf_counter()
    with run_dir.appender() as append:
        for rec in backend.map(request, pending):  # any iterable of indices, read lazily
            append(rec)
            done[int(rec["index"])] = rec
            if on_record:
                on_record(rec)
    records = [done[i] for i in sorted(done)]
    summary = summarise(records, run_dir.read_run_file(), wall_s=time.perf_counter() - started)
    summary.update(checked or {})  # how a map network was fed, and what the load check noted: the header says both
    run_dir.write_summary(summary)
    return summary


class PendingAttempts:
    """Indices 0..attempts-1 not yet done, made one at a time as a backend takes them (a list of 10^9 would
    not fit in memory); len() and truth say how many, as a list's would.  `done` is copied: records the run
    adds while the indices are taken do not shift them."""

    def __init__(self, attempts: int, done: Collection[int]) -> None:
        self.attempts, self.done = attempts, frozenset(done)

    def __len__(self) -> int:
        return self.attempts - len(self.done)

    def __iter__(self) -> Iterator[int]:
        return (i for i in range(self.attempts) if i not in self.done)

    def __reversed__(self) -> Iterator[int]:
        return (i for i in reversed(range(self.attempts)) if i not in self.done)

    def __contains__(self, index: object) -> bool:
        return isinstance(index, int) and 0 <= index < self.attempts and index not in self.done


def _object_ids(request: RunRequest) -> frozenset[str]:
    """The object set's ids (a journal record placing another object is another run's), or none where the set
    cannot be read here (then that check is left out: validate_request has read it already)."""
    from graspsim.scene.objects import load_object_set

    try:
        return frozenset(o.id for o in load_object_set(request.config.scene.objects))
    except Exception:
        return frozenset()


def _note_machine(run_dir: RunDirectory, kept: bool, pending: bool) -> None:
    """Record this machine in run.json; where a run started under other versions or CPU flags resumes here, say
    so in one line on stderr (always, as the run directory is: --quiet silences progress, not what qualifies the
    numbers), since the attempts run now may end otherwise than an uninterrupted run's."""
    here = provenance.machine()
    started = run_dir.record_machine(here, kept, pending)
    if started is not None:
        differences = provenance.machine_differences(started, here, there="there", now="here")
        print(provenance.resume_note(run_dir.path, differences), file=sys.stderr, flush=True)


__all__ = [
    "ATTEMPTS_FILE",
    "RUN_FILE",
    "PendingAttempts",
    "SUMMARY_FILE",
    "RunRequest",
    "attempt_rng",
    "read_journal",
    "run_protocol",
    "sensor_rng",
    "validate_request",
]
