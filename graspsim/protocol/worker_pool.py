"""A pool of spawned worker processes that outlives its workers' deaths (DESIGN.md, backends).

concurrent.futures' process pool breaks as a whole when one worker dies; WorkerPool keeps the processes it
spawned, reads each one's exit status and what it was doing (StageWatch: a slot of shared memory per worker,
written by attempt.report_stage's hook), and runs every attempt that was in flight again, alone: one that kills
its worker a second time is recorded with the death as its outcome (attempt.lost_record).  graspsim.protocol.
backends builds its ProcessPoolBackend and KeptRigPool on it; graspsim.protocol.worker_process is the other
side, what each worker does first.
"""

from __future__ import annotations

import ctypes
import json
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from graspsim.errors import GraspsimError, PolicyError
from graspsim.protocol.attempt import lost_record
from graspsim.records import Record


class WorkerError(RuntimeError):
    """A worker pool failed outside any attempt (not a worker's death: those cost at most their attempt)."""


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


class StageWatch:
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
    and what its slot of shared memory (StageWatch) said it was doing, and spawns a fresh pool, lazily, for what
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
        self._watch: StageWatch | None = None
        self._spawned: dict[int, Any] = {}  # pid -> multiprocessing.Process, kept to read its exit status

    def _live(self) -> ProcessPoolExecutor:
        if self._executor is None:
            self._watch = StageWatch(self.processes)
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
                raise failure_outside_attempts(error)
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
                    "as they did in the main process" + memory_hint(self.pool.memory_mb)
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


def memory_hint(memory_mb: int | None) -> str:
    if memory_mb is None:
        return ""
    return (
        f"; under worker_memory_mb = {memory_mb} MB: a worker needs about 1.6 GB of address space with the "
        "oracle and 2.1-2.5 GB with a torch network (3000 MB leaves a margin)"
    )


def failure_outside_attempts(error: BaseException, who: str = "a worker process") -> BaseException:
    """A task that failed other than by its worker's death: graspsim's own errors (a worker that could not set
    up) and an interrupt as they are, anything else as one sentence naming `who` ran it."""
    if isinstance(error, (GraspsimError, KeyboardInterrupt)):
        return error
    return WorkerError(f"{who} failed outside any attempt ({type(error).__name__}: {error})")


__all__ = [
    "ATTEMPT_STAGES",
    "STAGES",
    "STAGE_WORDS",
    "UNATTRIBUTED_DEATHS",
    "Death",
    "StageWatch",
    "WorkerError",
    "WorkerPool",
    "death_cause",
    "failure_outside_attempts",
    "memory_hint",
    "spawn_pool",
    "windowed_results",
    "worker_threads",
]
