"""Where attempts run: a Backend maps a run's pending attempt indices to finished records.

Records may come back in any order (each carries its index); an attempt depends only on (seed, index), so
every backend gives the same records.  SerialBackend runs them in this process; ProcessPoolBackend in this
process and spawned worker processes, each building its Rig and policy once (the pool: graspsim.protocol.
worker_pool; inside a worker: worker_process); KeptRigBackend and KeptRigPool keep them for many runs in a row.
Another scheduler (a Ray cluster, say) is one more class with the same `map`.

A spawned worker's death costs at most its attempt (DESIGN.md, backends): the pool notices it (concurrent.futures
then fails every attempt in flight), starts fresh workers and runs each attempt that was in flight again, alone;
one that kills its worker a second time is recorded with the death as its outcome, one that ends normally keeps
its normal record.  A death in this process (SerialBackend, this process's own share of a pool) ends the run.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol

from graspsim.config import AttemptConfig
from graspsim.errors import PolicyError
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import report_stage, run_attempt
from graspsim.protocol.request import RunRequest
from graspsim.protocol.rig import Rig
from graspsim.protocol.worker_pool import (
    Death,
    StageWatch,
    WorkerError,
    WorkerPool,
    death_cause,
    memory_hint,
    spawn_pool,
    windowed_results,
    worker_threads,
)
from graspsim.protocol.worker_process import limit_memory, prepare_worker_process
from graspsim.records import Record


class Backend(Protocol):
    def map(self, request: RunRequest, indices: Iterable[int]) -> Iterator[Record]:
        """Run attempts `indices` (any iterable, read lazily) of `request`, yielding each record as it finishes."""
        ...


def memory_limit_mb(config: AttemptConfig) -> int | None:
    """The per-worker address-space limit the config asks for (ExecutionConfig.worker_memory_mb), or None."""
    return getattr(config.execution, "worker_memory_mb", None)


def _peek(indices: Iterable[int]) -> Iterator[int] | None:
    """The indices as an iterator, or None when there are none: a lazy iterable is read, never listed."""
    queue = iter(indices)
    first = next(queue, None)
    return None if first is None else itertools.chain((first,), queue)


class SerialBackend:
    """Every attempt in this process, in index order (the rig and policy are built only if there is work).
    Under a memory limit (worker_memory_mb) every attempt runs in one spawned worker instead: the limit is a
    worker's, and this process, which writes the journal, must neither run under it nor die of an attempt."""

    def map(self, request: RunRequest, indices: Iterable[int]) -> Iterator[Record]:
        queue = _peek(indices)
        if queue is None:
            return
        if memory_limit_mb(request.config) is not None:
            yield from ProcessPoolBackend(1, run_here=False).map(request, queue)
            return
        rig = Rig(request.config)
        policy = load_policy(request.policy)
        for i in queue:
            yield run_attempt(rig, policy, request.seed, i)


class ProcessPoolBackend:
    """`workers` processes running attempts: this one and `workers - 1` spawned ones.  This process runs
    attempts too, between collecting its workers' records: it has imported everything already, so it starts
    a run a second before a spawned worker can (each spends about 1.2 s of a core importing and building its
    Rig), and two workers on two cores spawn one process, not two.  A bounded window of submissions (window
    per spawned worker in flight) keeps an interrupted run's lost work small, and bounds how many attempts one
    worker's death touches; spawned workers exit when their parent dies, kill -9 included.  run_here=False keeps
    every attempt in spawned workers (`workers` of them), for a caller that wants this process out of the
    attempts' way; a memory limit (worker_memory_mb) does the same, since it is applied to spawned workers only.

    A run starts with one more attempt handed to the spawned workers than their window before this process takes
    one: a run that died in this process (here, or serially) is rerun with its culprit in a spawned worker, where
    its death is recorded, since at most `window x spawned` attempts before it can have been unfinished."""

    def __init__(self, workers: int, window: int = 2, run_here: bool = True) -> None:
        self.workers = max(1, workers)
        self.window = max(1, window)
        self.run_here = run_here
        self._started: tuple[RunRequest, WorkerPool] | None = None

    @property
    def spawned(self) -> int:
        """How many worker processes a run spawns: every worker but this process, or all with run_here off."""
        return self.workers - 1 if self.run_here else self.workers

    def _here(self, request: RunRequest) -> bool:
        return self.run_here and memory_limit_mb(request.config) is None

    def _spawned_for(self, request: RunRequest) -> int:
        return self.workers - 1 if self._here(request) else self.workers

    def start(self, request: RunRequest) -> None:
        """Spawn the workers now, each loading the scene and the policy, so their second or so of start-up runs
        while the caller still checks the request (run_protocol's validate_request); stop_unused() after."""
        if self._started is None and self._spawned_for(request) > 0:
            pool = self._pool(request)
            pool.spawn_now(_worker_ready)
            self._started = (request, pool)

    def _pool(self, request: RunRequest) -> WorkerPool:
        return WorkerPool(
            self._spawned_for(request),
            _init_worker,
            (request.config, request.policy),
            share_of=self.workers,
            memory_mb=memory_limit_mb(request.config),
        )

    def stop_unused(self) -> None:
        """Shut down workers start() spawned that map() did not take (a refused request, or nothing to run)."""
        if self._started is not None:
            self._started[1].shutdown(wait=True)
            self._started = None

    def map(self, request: RunRequest, indices: Iterable[int]) -> Iterator[Record]:
        queue = _peek(indices)
        if queue is None:
            return
        started, self._started = self._started, None
        if started is not None and started[0] != request:  # spawned for another request: not these workers
            started[1].shutdown(wait=True)
            started = None
        if self._spawned_for(request) == 0:
            yield from SerialBackend().map(request, queue)
            return
        pool = started[1] if started is not None else self._pool(request)
        here = KeptRigBackend() if self._here(request) else None  # this process's Rig and policy, built lazily
        try:
            yield from pool.results(
                lambda i: (_run_in_worker, (request.seed, i)),
                request.seed,
                queue,
                self.window * self._spawned_for(request),
                here=(lambda i: next(here.map(request, (i,)))) if here is not None else None,
            )
        finally:  # nothing is pending after a whole run: the workers exit on their own, unwaited for
            pool.shutdown()
            if here is not None:
                here.close()


class KeptRigBackend:
    """In this process, for many runs in a row (a sweep's cells, a sensitivity curve's points): the Rig kept
    while consecutive runs share a config, each policy loaded once.  A run under a memory limit
    (worker_memory_mb) goes to one spawned worker instead (a KeptRigPool of one), as SerialBackend's does."""

    def __init__(self) -> None:
        self._rig: Any = None
        self._policies: dict[PolicyRef, Any] = {}
        self._limited: KeptRigPool | None = None

    def map(self, request: RunRequest, indices: Iterable[int]) -> Iterator[Record]:
        queue = _peek(indices)
        if queue is None:
            return
        if memory_limit_mb(request.config) is not None:
            self._limited = self._limited or KeptRigPool(1)
            yield from self._limited.map(request, queue)
            return
        first = next(queue)
        if self._rig is None or self._rig.config != request.config or request.policy not in self._policies:
            report_stage("setup", first)  # in a KeptRigPool worker: a death here is no attempt's
        if self._rig is None or self._rig.config != request.config:
            self._rig = None  # the old scene goes before the new one is built
            self._rig = Rig(request.config)
        if request.policy not in self._policies:
            self._policies[request.policy] = load_policy(request.policy)
        for i in itertools.chain((first,), queue):
            yield run_attempt(self._rig, self._policies[request.policy], request.seed, i)

    def close(self) -> None:
        self._rig = None
        if self._limited is not None:
            self._limited.close()
            self._limited = None


class KeptRigPool:
    """Worker processes kept for many runs in a row, each a KeptRigBackend: a pool per run would spawn, import
    and compile again for every one (about 10 s each on two cores).  Each task names its config and policy.  A
    bounded window of tasks is in flight, as in ProcessPoolBackend, and a worker's death costs at most its
    attempt, as there (the pool is started afresh and goes on with the next run)."""

    def __init__(self, workers: int, window: int = 2) -> None:
        self.limit = max(1, window) * workers
        self.pool = WorkerPool(workers, _init_kept_rig_worker, ())

    def map(self, request: RunRequest, indices: Iterable[int]) -> Iterator[Record]:
        self.pool.memory_mb = memory_limit_mb(request.config)  # how a death under it is described

        def task(i: int) -> tuple[Callable[..., Record], tuple[Any, ...]]:
            return _run_with_kept_rig, (request.config, request.policy, request.seed, i)

        yield from self.pool.results(task, request.seed, iter(indices), self.limit)

    def close(self) -> None:
        self.pool.shutdown(wait=True)


def kept_rig_backend(workers: int) -> KeptRigBackend | KeptRigPool:
    return KeptRigBackend() if workers <= 1 else KeptRigPool(workers)


def default_backend(workers: int) -> Backend:
    return SerialBackend() if workers <= 1 else ProcessPoolBackend(workers)


# ---- inside a worker process ----------------------------------------------------------------------------

_WORKER: tuple[Rig, Any] | PolicyError | None = None


def _init_worker(
    config: AttemptConfig, policy_ref: PolicyRef, watch: StageWatch, memory_mb: int | None, threads: int
) -> None:
    global _WORKER
    prepare_worker_process(threads, watch, memory_mb)
    try:
        _WORKER = (Rig(config), load_policy(policy_ref))
    except Exception as exc:  # reported by the first attempt given to this worker, as one sentence in the parent
        _WORKER = PolicyError(
            f"a worker process could not set up the run ({type(exc).__name__}: {exc}); the policy's factory "
            "is called once in every worker process and must work there as it did in the main process"
            + memory_hint(memory_mb)
        )
    report_stage("idle")


_KEPT: dict[str, KeptRigBackend] = {}  # inside a KeptRigPool worker: its backend


def _init_kept_rig_worker(watch: StageWatch, memory_mb: int | None, threads: int) -> None:
    prepare_worker_process(threads, watch, None)  # each task's config sets its own limit
    report_stage("idle")
    _KEPT["backend"] = KeptRigBackend()


def _run_with_kept_rig(config: AttemptConfig, ref: PolicyRef, seed: int, index: int) -> Record:
    limit = memory_limit_mb(config)
    limit_memory(limit)  # each run's own limit (or none) for this attempt
    if limit is not None:
        config = _unlimited(config)  # in this worker the kept backend runs it here, under the limit just set
    return next(_KEPT["backend"].map(RunRequest(config, ref, index + 1, seed), [index]))


def _unlimited(config: AttemptConfig) -> AttemptConfig:
    """config with no memory limit: what a worker that has applied it runs its attempt under."""
    return dataclasses.replace(config, execution=dataclasses.replace(config.execution, worker_memory_mb=None))


def _worker_ready() -> bool:
    """Nothing: submitted once per worker by ProcessPoolBackend.start, so the pool spawns its processes."""
    return True


def _run_in_worker(seed: int, index: int) -> Record:
    assert _WORKER is not None, "worker not initialised"
    if isinstance(_WORKER, PolicyError):
        raise _WORKER
    rig, policy = _WORKER
    return run_attempt(rig, policy, seed, index)


__all__ = [
    "Backend",
    "Death",
    "KeptRigBackend",
    "KeptRigPool",
    "ProcessPoolBackend",
    "SerialBackend",
    "WorkerError",
    "WorkerPool",
    "death_cause",
    "default_backend",
    "kept_rig_backend",
    "limit_memory",
    "memory_limit_mb",
    "prepare_worker_process",
    "spawn_pool",
    "windowed_results",
    "worker_threads",
]
