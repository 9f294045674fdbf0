"""Where attempts run: a Backend maps a run's pending attempt indices to finished records.

Records may come back in any order (each carries its index); an attempt depends only on (seed, index), so
every backend gives the same records.  SerialBackend runs them in this process; ProcessPoolBackend in this
process and spawned worker processes, each building its Rig and policy once.  Another scheduler (a Ray cluster, say)
is one more class with the same `map`.

A spawned worker's death costs at most its attempt (DESIGN.md, backends): the pool notices it (concurrent.futures
then fails every attempt in flight), starts fresh workers and runs each attempt that was in flight again, alone;
one that kills its worker a second time is recorded with the death as its outcome, one that ends normally keeps
its normal record.  A death in this process (SerialBackend, this process's own share of a pool) ends the run.
"""

from __future__ import annotations

import ctypes
import itertools
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Protocol

from graspsim.config import AttemptConfig
from graspsim.errors import GraspsimError, PolicyError
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol import attempt as attempt_module
from graspsim.protocol.attempt import lost_record, report_stage, run_attempt
from graspsim.protocol.request import RunRequest
from graspsim.protocol.rig import Rig

Record = dict[str, Any]


class Backend(Protocol):
    def map(self, request: RunRequest, indices: Iterable[int]) -> Iterator[Record]:
        """Run attempts `indices` (any iterable, read lazily) of `request`, yielding each record as it finishes."""
        ...


class WorkerError(RuntimeError):
    """A worker pool failed outside any attempt (not a worker's death: those cost at most their attempt)."""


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


def windowed_results(submit: Callable[[int], Future[Record]], indices: Iterable[int], limit: int) -> Iterator[Record]:
    """Each submitted task's result as it finishes, with at most `limit` submitted and unfinished at any time: a
    run interrupted (or a consumer that stops reading) leaves little work in flight.  For tasks that are not
    attempts (dataset scenes, agreement trials): a dead worker ends the command with one sentence (WorkerError),
    and the command resumes from what it has written."""
    queue = iter(indices)
    running: set[Future[Record]] = set()
    try:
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
    except BrokenProcessPool:
        raise WorkerError(
            "a worker process died (killed, or crashed in native code) and its pool stopped; what finished is "
            "kept: run the same command again to go on"
        ) from None


def default_backend(workers: int) -> Backend:
    return SerialBackend() if workers <= 1 else ProcessPoolBackend(workers)


# ---- a pool that outlives its workers ------------------------------------------------------------------------

# what a worker is doing, as attempt.report_stage names it; a death in an attempt stage is that attempt's
STAGES = ("idle", "setup", "reset", "render", "policy", "execute")
ATTEMPT_STAGES = frozenset({"reset", "render", "policy", "execute"})
STAGE_WORDS = {
    "reset": "laying out the scene",
    "render": "rendering",
    "policy": "policy.predict",
    "execute": "executing the grasp",
}
_PID, _INDEX, _STAGE, _SIZE_KB, _SCENARIO_LEN = range(5)  # a slot's integers
_SLOT_INTS = 5
_SCENARIO_BYTES = 8192  # a slot's scenario, as JSON (a pile's object ids fit many times over)
UNATTRIBUTED_DEATHS = 2  # deaths in a row with no attempt running (setting up, idle) before the pool gives up


class _Watch:
    """Shared memory in which each worker of one pool writes what it is doing (its pid, the attempt, the stage,
    the scenario once laid out, its address space under a memory limit), so the parent can say which
    attempt a dead worker was running, where it died and on which scene, after the process is gone."""

    def __init__(self, slots: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.slots = slots  # no lock: the parent hands out the slots, and each worker writes only its own
        self.ints = ctx.RawArray(ctypes.c_int64, slots * _SLOT_INTS)
        self.text = ctx.RawArray(ctypes.c_char, slots * _SCENARIO_BYTES)

    def assign(self, pid: int) -> None:
        """A free slot to the worker just spawned as `pid` (in the parent, at its submission)."""
        for slot in range(self.slots):
            base = slot * _SLOT_INTS
            if self.ints[base + _PID] == 0:
                self.ints[base + _INDEX] = -1
                self.ints[base + _STAGE] = STAGES.index("setup")
                self.ints[base + _PID] = pid
                return

    def claim(self, wait_s: float = 10.0) -> int:
        """This worker's slot, once its parent has assigned it (in the worker, at start-up; -1 if it never is)."""
        deadline = time.monotonic() + wait_s
        while True:
            for slot in range(self.slots):
                if self.ints[slot * _SLOT_INTS + _PID] == os.getpid():
                    return slot
            if time.monotonic() > deadline:
                return -1
            time.sleep(0.01)

    def stage_hook(self, slot: int) -> Callable[[str, Any], None]:
        """attempt.watch_stages' hook writing into `slot`."""
        base = slot * _SLOT_INTS

        def hook(stage: str, detail: Any) -> None:
            if stage == "scenario":
                text = json.dumps(detail).encode()
                if len(text) <= _SCENARIO_BYTES:
                    start = slot * _SCENARIO_BYTES
                    self.text[start : start + len(text)] = text
                    self.ints[base + _SCENARIO_LEN] = len(text)
                return
            if detail is not None:  # "reset" and "setup" name the attempt
                self.ints[base + _INDEX] = int(detail)
                self.ints[base + _SCENARIO_LEN] = 0
            self.ints[base + _STAGE] = STAGES.index(stage)

        return hook

    def note_size(self, slot: int, size_kb: int) -> None:
        self.ints[slot * _SLOT_INTS + _SIZE_KB] = size_kb

    def read(self) -> dict[int, dict[str, Any]]:
        """{pid: what its slot says} (in the parent, after a death)."""
        found: dict[int, dict[str, Any]] = {}
        for slot in range(self.slots):
            base = slot * _SLOT_INTS
            pid = int(self.ints[base + _PID])
            if pid == 0:
                continue
            length = int(self.ints[base + _SCENARIO_LEN])
            start = slot * _SCENARIO_BYTES
            scenario = json.loads(bytes(self.text[start : start + length])) if length else None
            stage = int(self.ints[base + _STAGE])
            found[pid] = {
                "index": int(self.ints[base + _INDEX]),
                "stage": STAGES[stage] if 0 <= stage < len(STAGES) else "idle",
                "size_kb": int(self.ints[base + _SIZE_KB]),
                "scenario": scenario,
            }
        return found


@dataclass(frozen=True)
class Death:
    """A worker process that died: its exit status, and what its slot said it was doing."""

    pid: int
    exitcode: int | None
    index: int
    stage: str
    scenario: Any
    size_kb: int

    @property
    def in_attempt(self) -> bool:
        return self.stage in ATTEMPT_STAGES and self.index >= 0


def death_cause(exitcode: int | None, memory_mb: int | None = None, size_kb: int = 0) -> str:
    """How a process ended, in words: "exit code 3", "killed by signal 9 (SIGKILL)", "segmentation fault
    (signal 11)"; "out of memory (limit N MB): ..." where its address space, as last sampled (every 0.2 s), had
    reached 90 % of its limit."""
    if exitcode is None:
        how = "no exit status"
    elif exitcode >= 0:
        how = f"exit code {exitcode}"
    elif -exitcode == signal.SIGSEGV:
        how = f"segmentation fault (signal {signal.SIGSEGV.value})"
    else:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "unknown signal"
        how = f"killed by signal {-exitcode} ({name})"
    if memory_mb is not None and size_kb >= 0.9 * memory_mb * 1024:
        return f"out of memory (limit {memory_mb} MB): {how}"
    return how


def _note(text: str) -> None:
    print(f"graspsim: note: {text}", file=sys.stderr, flush=True)


class WorkerPool:
    """Spawned processes running tasks, started again whenever one of them dies.

    concurrent.futures' process pool breaks as a whole when a worker dies (every task in flight fails with
    BrokenProcessPool, and it takes no more): this keeps the processes it spawned, reads each one's exit status
    and what its slot of shared memory (_Watch) said it was doing, and spawns a fresh pool, lazily, for what
    comes next.  `results` applies the rule: every attempt in flight at a death runs again alone."""

    def __init__(
        self,
        processes: int,
        initializer: Callable[..., None],
        initargs: tuple[Any, ...],
        share_of: int | None = None,
        memory_mb: int | None = None,
    ) -> None:
        self.processes = processes
        self.initializer = initializer
        self.initargs = initargs
        self.share_of = share_of
        self.memory_mb = memory_mb
        self._executor: ProcessPoolExecutor | None = None
        self._watch: _Watch | None = None
        self._spawned: dict[int, Any] = {}  # pid -> multiprocessing.Process, kept to read its exit status

    def _live(self) -> ProcessPoolExecutor:
        if self._executor is None:
            self._watch = _Watch(self.processes)
            self._spawned = {}
            self._executor = spawn_pool(
                self.processes,
                self.initializer,
                *self.initargs,
                self._watch,
                self.memory_mb,
                share_of=self.share_of,
            )
        return self._executor

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        """The task's future; one already failed with BrokenProcessPool where the pool broke before it."""
        executor = self._live()
        try:
            future = executor.submit(fn, *args)
        except BrokenProcessPool as exc:
            future = Future()
            future.set_exception(exc)
        for pid, process in dict(getattr(executor, "_processes", None) or {}).items():  # spawned at submissions
            if pid not in self._spawned and self._watch is not None:
                self._spawned[pid] = process
                self._watch.assign(pid)
        return future

    def spawn_now(self, ready: Callable[[], Any]) -> None:
        """Start every process now (a pool spawns at submissions): one no-op task each."""
        for _ in range(self.processes):
            self.submit(ready)

    def collapse(self) -> list[Death]:
        """After a death: wait for the broken pool to end (it fails every task in flight and stops its other
        workers), then each of its processes' exit status and last report, dead ones first; the next submission
        starts a fresh pool."""
        executor, watch, spawned = self._executor, self._watch, self._spawned
        self._executor, self._watch, self._spawned = None, None, {}
        if executor is None or watch is None:
            return []
        executor.shutdown(wait=True)
        slots = watch.read()
        deaths = []
        for pid, process in spawned.items():
            process.join(5.0)
            slot = slots.get(pid, {"index": -1, "stage": "setup", "size_kb": 0, "scenario": None})
            deaths.append(Death(pid, process.exitcode, slot["index"], slot["stage"], slot["scenario"], slot["size_kb"]))
        # the executor stops the survivors with SIGTERM: the ones that died on their own come first
        return sorted(deaths, key=lambda d: d.exitcode == -signal.SIGTERM)

    def shutdown(self, wait: bool = False) -> None:
        """Stop taking tasks, the pending ones cancelled; the workers exit once idle (or with this process), or
        with `wait`, before this returns."""
        if self._executor is not None:
            self._executor.shutdown(wait=wait, cancel_futures=True)
            self._executor = None

    def results(
        self,
        task: Callable[[int], tuple[Callable[..., Record], tuple[Any, ...]]],
        seed: int,
        queue: Iterator[int],
        limit: int,
        here: Callable[[int], Record] | None = None,
    ) -> Iterator[Record]:
        """Attempt records for `queue`'s indices, each attempt submitted as task(i) with at most `limit` in
        flight, and, with `here`, attempts run in this process whenever the workers have enough."""
        yield from _Supervisor(self, task, seed, queue, limit, here).run()


class _Supervisor:
    """One pass over a queue of attempts through a WorkerPool, applying the rule for a worker's death: every
    attempt in flight is suspect and runs again alone in a fresh worker (bystanders and an outside kill's
    victim then end normally); one that kills its worker again is recorded with the death."""

    def __init__(
        self,
        pool: WorkerPool,
        task: Callable[[int], tuple[Callable[..., Record], tuple[Any, ...]]],
        seed: int,
        queue: Iterator[int],
        limit: int,
        here: Callable[[int], Record] | None,
    ) -> None:
        self.pool, self.task, self.seed, self.queue, self.limit, self.here = pool, task, seed, queue, limit, here
        self.running: dict[Future[Record], int] = {}
        self.suspects: list[int] = []  # to run again, one at a time
        self.alone: tuple[int, float] | None = None  # the suspect in flight alone, and since when
        self.exhausted = False
        self.took_own = False
        self.unattributed = 0  # deaths in a row with no attempt running

    def run(self) -> Iterator[Record]:
        while True:
            yield from self._collect(block=False)
            self._fill()
            if self.here is not None:
                own = self._next()
                if own is not None:
                    self.took_own = True
                    yield self.here(own)
                    continue
            if not self.running:
                return
            yield from self._collect(block=True)

    def _next(self) -> int | None:
        if self.exhausted:
            return None
        following = next(self.queue, None)
        self.exhausted = following is None
        return following

    def _submit(self, i: int) -> None:
        fn, args = self.task(i)
        self.running[self.pool.submit(fn, *args)] = i

    def _fill(self) -> None:
        if self.suspects or self.alone is not None:  # after a death: one suspect at a time in the pool
            if not self.running and self.suspects:
                index = self.suspects.pop(0)
                self.alone = (index, time.perf_counter())
                self._submit(index)
            return
        # before this process takes its first attempt, one more than the window goes to the spawned workers
        cap = self.limit + (1 if self.here is not None and not self.took_own else 0)
        while len(self.running) < cap:
            following = self._next()
            if following is None:
                return
            self._submit(following)

    def _collect(self, block: bool) -> Iterator[Record]:
        if not self.running:
            return
        if block:
            wait(self.running, return_when=FIRST_COMPLETED)
        broken = False
        for future in [f for f in self.running if f.done()]:
            index = self.running.pop(future)
            error = _failure(future)
            if error is None:
                yield self._finished(index, future.result())
            elif isinstance(error, BrokenProcessPool):
                broken = True
                self.suspects.append(index)
            else:
                raise _pool_failure(error)
        if broken:
            yield from self._after_death()

    def _finished(self, index: int, record: Record) -> Record:
        if self.alone is not None and self.alone[0] == index:
            self.alone = None
        self.unattributed = 0
        return record

    def _after_death(self) -> Iterator[Record]:
        deaths = self.pool.collapse()
        for future, index in list(self.running.items()):  # every task has ended now, one way or the other
            del self.running[future]
            if future.done() and _failure(future) is None:
                yield self._finished(index, future.result())
            else:
                self.suspects.append(index)
        alone, self.alone = self.alone, None
        culprit = next((d for d in deaths if alone is not None and d.in_attempt and d.index == alone[0]), None)
        if alone is not None and culprit is not None:  # it killed its worker again, alone: the death is its own
            self.suspects.remove(alone[0])
            self.unattributed = 0
            yield self._death_record(alone[0], culprit, time.perf_counter() - alone[1])
        elif not any(d.in_attempt for d in deaths):
            self.unattributed += 1
            if self.unattributed >= UNATTRIBUTED_DEATHS:
                cause = death_cause(deaths[0].exitcode, self.pool.memory_mb, deaths[0].size_kb) if deaths else "?"
                raise PolicyError(
                    f"worker processes died {self.unattributed} times in a row before running any attempt ({cause}): "
                    "each spawned worker builds the Rig and calls the policy's factory, which must work there "
                    "as they did in the main process" + _memory_hint(self.pool.memory_mb)
                )
        # bystanders first, in the fresh worker that then serves the rest; the dead worker's own attempt last,
        # so that where it dies again a fresh pool is started only for what comes after it
        died = {d.index for d in deaths if d.in_attempt and d.exitcode != -signal.SIGTERM}
        self.suspects = sorted(set(self.suspects), key=lambda i: (i in died, i))
        if alone is None and self.suspects:
            dead = deaths[0] if deaths else None
            cause = death_cause(dead.exitcode, self.pool.memory_mb, dead.size_kb) if dead else "no exit status"
            in_flight = ", ".join(map(str, sorted(self.suspects)))
            _note(
                f"a worker process died ({cause}) with attempt(s) {in_flight} in flight: each runs again alone in "
                "a fresh worker"
            )

    def _death_record(self, index: int, death: Death, seconds: float) -> Record:
        """The record of an attempt that killed its worker twice, the second time alone: policy_error where it
        died in policy.predict (the policy's code was running), else error (graspsim's, MuJoCo's or the
        renderer's), as run_attempt classes an exception."""
        cause = death_cause(death.exitcode, self.pool.memory_mb, death.size_kb)
        error = (
            f"worker died: {cause}, in {STAGE_WORDS.get(death.stage, death.stage)}; it died again when run alone "
            "in a fresh worker"
        )
        category = "policy_error" if death.stage == "policy" else "error"
        measurements = {"worker_exitcode": death.exitcode, "died_in": death.stage}
        return lost_record(self.seed, index, category, error, death.scenario, seconds, measurements)


def _failure(future: Future[Any]) -> BaseException | None:
    """A finished task's exception (a cancelled one counts as lost with its pool), or None."""
    return BrokenProcessPool("cancelled") if future.cancelled() else future.exception()


def _memory_hint(memory_mb: int | None) -> str:
    if memory_mb is None:
        return ""
    return (
        f"; under worker_memory_mb = {memory_mb} MB: a worker needs about 1.6 GB of address space with the "
        "oracle and 2.1-2.5 GB with a torch network (3000 MB leaves a margin)"
    )


def _pool_failure(error: BaseException) -> BaseException:
    """A task that failed other than by its worker's death: graspsim's own errors (a worker that could not set
    up) and an interrupt as they are, anything else as one sentence."""
    if isinstance(error, (GraspsimError, KeyboardInterrupt)):
        return error
    return WorkerError(f"a worker process failed outside any attempt ({type(error).__name__}: {error})")


# ---- inside a worker process ----------------------------------------------------------------------------

_WORKER: tuple[Rig, Any] | PolicyError | None = None
_MEMORY_POLL_S = 0.2  # how often a worker under a memory limit notes its address space


def _watch_over(parent: int, watch: _Watch | None, slot: int, memory_mb: int | None) -> None:
    """A worker whose run was killed (kill -9 included) would otherwise live on, orphaned, holding a core; one
    under a memory limit also notes its address space (VmSize), so its parent can tell an out-of-memory death."""
    polls = 0
    while True:
        time.sleep(_MEMORY_POLL_S if memory_mb is not None else 1.0)
        polls += 1
        if memory_mb is not None and watch is not None and slot >= 0:
            watch.note_size(slot, _size_kb())
        if (memory_mb is None or polls % 5 == 0) and os.getppid() != parent:
            os._exit(1)


def _size_kb() -> int:
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmSize:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


_SOFT_AS: list[int] = []  # this worker's address-space soft limit before limit_memory first moved it


def limit_memory(memory_mb: int | None) -> None:
    """This process's address space limited to memory_mb (RLIMIT_AS, the soft limit, so a kept worker can move
    it for the next run; None puts back the limit it started with), so a policy that allocates without bound
    gets MemoryError (its attempt's policy_error) or dies alone."""
    if memory_mb is None and not _SOFT_AS:
        return
    import resource  # POSIX only, and only where a limit is asked for

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if not _SOFT_AS:
        _SOFT_AS.append(soft)
    wanted = _SOFT_AS[0] if memory_mb is None else memory_mb << 20
    if hard != resource.RLIM_INFINITY and (wanted == resource.RLIM_INFINITY or wanted > hard):
        wanted = hard
    resource.setrlimit(resource.RLIMIT_AS, (wanted, hard))


def prepare_worker_process(threads: int, watch: _Watch | None = None, memory_mb: int | None = None) -> None:
    """What every spawned worker does first: exit with its parent, render headless, share the cores; in a
    WorkerPool also claim its slot of the pool's watch and live under its memory limit."""
    slot = watch.claim() if watch is not None else -1
    if watch is not None and slot >= 0:
        attempt_module.watch_stages(watch.stage_hook(slot))
    limit_memory(memory_mb)
    threading.Thread(target=_watch_over, args=(os.getppid(), watch, slot, memory_mb), daemon=True).start()
    os.environ.setdefault("MUJOCO_GL", "egl")
    # torch reads its thread count from OMP_NUM_THREADS when it is first imported (a network policy's load):
    # a policy without torch then never pays its import, a second of every worker's start-up
    os.environ["OMP_NUM_THREADS"] = str(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


def _init_worker(
    config: AttemptConfig, policy_ref: PolicyRef, watch: _Watch, memory_mb: int | None, threads: int
) -> None:
    global _WORKER
    prepare_worker_process(threads, watch, memory_mb)
    try:
        _WORKER = (Rig(config), load_policy(policy_ref))
    except Exception as exc:  # reported by the first attempt given to this worker, as one sentence in the parent
        _WORKER = PolicyError(
            f"a worker process could not set up the run ({type(exc).__name__}: {exc}); the policy's factory "
            "is called once in every worker process and must work there as it did in the main process"
            + _memory_hint(memory_mb)
        )
    report_stage("idle")


_KEPT: dict[str, KeptRigBackend] = {}  # inside a KeptRigPool worker: its backend


def _init_kept_rig_worker(watch: _Watch, memory_mb: int | None, threads: int) -> None:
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
    import dataclasses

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
    "worker_threads",
]
