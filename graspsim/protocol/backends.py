"""Where attempts run: a Backend maps a run's pending attempt indices to finished records.

Records may come back in any order (each carries its index); an attempt depends only on (seed, index), so
every backend gives the same records.  SerialBackend runs them in this process; ProcessPoolBackend in this
process and spawned worker processes, each building its Rig and policy once.  Another scheduler (a Ray cluster, say)
is one more class with the same `map`.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from graspsim.config import AttemptConfig
from graspsim.errors import PolicyError
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.request import RunRequest
from graspsim.protocol.rig import Rig

Record = dict[str, Any]


class Backend(Protocol):
    def map(self, request: RunRequest, indices: Sequence[int]) -> Iterator[Record]:
        """Run attempts `indices` of `request`, yielding each record as it finishes."""
        ...


class SerialBackend:
    """Every attempt in this process, in index order (the rig and policy are built only if there is work)."""

    def map(self, request: RunRequest, indices: Sequence[int]) -> Iterator[Record]:
        if not indices:
            return
        rig = Rig(request.config)
        policy = load_policy(request.policy)
        for i in indices:
            yield run_attempt(rig, policy, request.seed, i)


class ProcessPoolBackend:
    """`workers` processes running attempts: this one and `workers - 1` spawned ones.  This process runs
    attempts too, between collecting its workers' records: it has imported everything already, so it starts
    a run a second before a spawned worker can (each spends about 1.2 s of a core importing and building its
    Rig), and two workers on two cores spawn one process, not two.  A bounded window of submissions (window
    per spawned worker in flight) keeps an interrupted run's lost work small; spawned workers exit when their
    parent dies, kill -9 included.  run_here=False keeps every attempt in spawned workers (`workers` of them),
    for a caller that wants this process out of the attempts' way."""

    def __init__(self, workers: int, window: int = 2, run_here: bool = True) -> None:
        self.workers = max(1, workers)
        self.window = max(1, window)
        self.run_here = run_here
        self._started: tuple[RunRequest, ProcessPoolExecutor] | None = None

    @property
    def spawned(self) -> int:
        """How many worker processes a run spawns: every worker but this process, or all with run_here off."""
        return self.workers - 1 if self.run_here else self.workers

    def start(self, request: RunRequest) -> None:
        """Spawn the workers now, each loading the scene and the policy, so their second or so of start-up runs
        while the caller still checks the request (run_protocol's validate_request); stop_unused() after."""
        if self._started is None and self.spawned > 0:
            pool = self._spawn(request)
            for _ in range(self.spawned):  # a pool spawns its processes at the first submissions
                pool.submit(_worker_ready)
            self._started = (request, pool)

    def _spawn(self, request: RunRequest) -> ProcessPoolExecutor:
        return spawn_pool(self.spawned, _init_worker, request.config, request.policy, share_of=self.workers)

    def stop_unused(self) -> None:
        """Shut down workers start() spawned that map() did not take (a refused request, or nothing to run)."""
        if self._started is not None:
            self._started[1].shutdown(cancel_futures=True)
            self._started = None

    def map(self, request: RunRequest, indices: Sequence[int]) -> Iterator[Record]:
        if not indices:
            return
        started, self._started = self._started, None
        if started is not None and started[0] != request:  # spawned for another request: not these workers
            started[1].shutdown(cancel_futures=True)
            started = None
        if self.spawned == 0:
            yield from SerialBackend().map(request, indices)
            return
        pool = started[1] if started is not None else self._spawn(request)
        try:
            if self.run_here:
                yield from self._share(pool, request, indices)
            else:
                yield from windowed_results(
                    lambda i: pool.submit(_run_in_worker, request.seed, i), indices, self.window * self.spawned
                )
        finally:  # nothing is pending after a whole run: the workers exit on their own, unwaited for
            pool.shutdown(wait=False, cancel_futures=True)

    def _share(self, pool: ProcessPoolExecutor, request: RunRequest, indices: Sequence[int]) -> Iterator[Record]:
        """The attempts, each taken by whichever is free first: a spawned worker (kept `window` deep in
        submissions) or this process, which runs the next pending attempt itself whenever its workers have
        enough, and hands on their finished records between its own."""
        queue = iter(indices)
        limit = self.window * self.spawned
        running: set[Future[Record]] = set()
        here = KeptRigBackend()  # this process's Rig and policy, built at its first attempt
        while True:
            finished = {f for f in running if f.done()}
            running -= finished
            for future in finished:
                yield future.result()
            while len(running) < limit:
                following = next(queue, None)
                if following is None:
                    break
                running.add(pool.submit(_run_in_worker, request.seed, following))
            own = next(queue, None)
            if own is None:
                break
            yield from here.map(request, [own])
        here.close()
        while running:
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                yield future.result()


def worker_threads(workers: int) -> int:
    """Each worker process's share of the machine's cores (its torch threads outside predictions)."""
    return max(1, (os.cpu_count() or 1) // workers)


def spawn_pool(
    workers: int, initializer: Callable[..., None], *initargs: Any, share_of: int | None = None
) -> ProcessPoolExecutor:
    """`workers` spawned processes, each started by initializer(*initargs, its thread share): the cores
    divided among `share_of` processes running attempts (default: the spawned ones alone)."""
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=initializer,
        initargs=(*initargs, worker_threads(share_of or workers)),
    )


class KeptRigBackend:
    """In this process, for many runs in a row (a sweep's cells, a sensitivity curve's points): the Rig kept
    while consecutive runs share a config, each policy loaded once."""

    def __init__(self) -> None:
        self._rig: Any = None
        self._policies: dict[PolicyRef, Any] = {}

    def map(self, request: RunRequest, indices: Sequence[int]) -> Iterator[Record]:
        if not indices:
            return
        if self._rig is None or self._rig.config != request.config:
            self._rig = None  # the old scene goes before the new one is built
            self._rig = Rig(request.config)
        if request.policy not in self._policies:
            self._policies[request.policy] = load_policy(request.policy)
        for i in indices:
            yield run_attempt(self._rig, self._policies[request.policy], request.seed, i)

    def close(self) -> None:
        self._rig = None


class KeptRigPool:
    """Worker processes kept for many runs in a row, each a KeptRigBackend: a pool per run would spawn, import
    and compile again for every one (about 10 s each on two cores).  Each task names its config and policy.  A
    bounded window of tasks is in flight, as in ProcessPoolBackend."""

    def __init__(self, workers: int, window: int = 2) -> None:
        self.limit = max(1, window) * workers
        self.pool = spawn_pool(workers, _init_kept_rig_worker)

    def map(self, request: RunRequest, indices: Sequence[int]) -> Iterator[Record]:
        def submit(i: int) -> Future[Record]:
            return self.pool.submit(_run_with_kept_rig, request.config, request.policy, request.seed, i)

        yield from windowed_results(submit, indices, self.limit)

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


def kept_rig_backend(workers: int) -> KeptRigBackend | KeptRigPool:
    return KeptRigBackend() if workers <= 1 else KeptRigPool(workers)


def windowed_results(submit: Callable[[int], Future[Record]], indices: Iterable[int], limit: int) -> Iterator[Record]:
    """Each submitted attempt's result as it finishes, with at most `limit` submitted and unfinished at any
    time: a run interrupted (or a consumer that stops reading) leaves little work in flight."""
    queue = iter(indices)
    running: set[Future[Record]] = set()
    for i in queue:
        running.add(submit(i))
        if len(running) >= limit:
            break
    while running:
        finished, running = wait(running, return_when=FIRST_COMPLETED)
        for future in finished:
            yield future.result()
            following = next(queue, None)
            if following is not None:
                running.add(submit(following))


def default_backend(workers: int) -> Backend:
    return SerialBackend() if workers <= 1 else ProcessPoolBackend(workers)


# ---- inside a worker process ----------------------------------------------------------------------------

_WORKER: tuple[Rig, Any] | PolicyError | None = None


def _exit_with_parent(parent: int) -> None:
    """A worker whose run was killed (kill -9 included) would otherwise live on, orphaned, holding a core."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:
            os._exit(1)


def prepare_worker_process(threads: int) -> None:
    """What every spawned worker does first: exit with its parent, render headless, share the cores."""
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    os.environ.setdefault("MUJOCO_GL", "egl")
    # torch reads its thread count from OMP_NUM_THREADS when it is first imported (a network policy's load):
    # a policy without torch then never pays its import, a second of every worker's start-up
    os.environ["OMP_NUM_THREADS"] = str(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


def _init_worker(config: AttemptConfig, policy_ref: PolicyRef, threads: int) -> None:
    global _WORKER
    prepare_worker_process(threads)
    try:
        _WORKER = (Rig(config), load_policy(policy_ref))
    except Exception as exc:  # reported by the first attempt given to this worker, as one sentence in the parent
        _WORKER = PolicyError(
            f"a worker process could not set up the run ({type(exc).__name__}: {exc}); the policy's factory "
            "is called once in every worker process and must work there as it did in the main process"
        )


_KEPT: dict[str, KeptRigBackend] = {}  # inside a KeptRigPool worker: its backend


def _init_kept_rig_worker(threads: int) -> None:
    prepare_worker_process(threads)
    _KEPT["backend"] = KeptRigBackend()


def _run_with_kept_rig(config: AttemptConfig, ref: PolicyRef, seed: int, index: int) -> Record:
    return next(_KEPT["backend"].map(RunRequest(config, ref, index + 1, seed), [index]))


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
    "KeptRigBackend",
    "KeptRigPool",
    "ProcessPoolBackend",
    "SerialBackend",
    "default_backend",
    "kept_rig_backend",
    "spawn_pool",
    "worker_threads",
]
