"""Attempts on Ray actors (--backend ray): the same records as the local pool, from a cluster.

Each actor keeps a Rig and the policies it has loaded (a KeptRigBackend, so a sweep's cells reuse them, as a
KeptRigPool's workers do) and runs the attempts sent to it one at a time, in the order sent.  Records stream
back to this process, the driver, which alone writes the journal (graspsim.protocol.runner), so the run
directory's lock and its resume rules are the local backend's.  At most `window` attempts per actor are in
flight: a 40,000-attempt sweep is read lazily and never queued whole, and a death touches few attempts.

An actor's death (kill -9, a policy's os._exit, a segfault, its node lost) costs at most its attempt, by the
local pool's rule (DESIGN.md, backends).  An actor runs its attempts in the order they were sent, so of those
it had not finished the first was running and the others had not begun: they go to other actors at once, and
the one that was running runs again alone on a fresh actor that reports its stages to a board (a small actor
of no CPU) as it goes.  Where it dies again it is recorded with the death: `policy_error` where it died in
policy.predict, else `error`; where it ends normally it keeps its normal record, and its fresh actor joins the
others.  Deaths outside any attempt twice in a row (an actor that cannot start: graspsim missing on a node, a
policy that fails to load there) end the run with Ray's reason.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import os
import sys
import time
from collections import deque
from collections.abc import Iterable, Iterator
from typing import Any

from graspsim.errors import GraspsimError
from graspsim.policy import PolicyRef
from graspsim.protocol import attempt as attempt_module
from graspsim.protocol.attempt import lost_record
from graspsim.protocol.backends import KeptRigBackend, memory_limit_mb
from graspsim.protocol.ray_cluster import (
    RaySettings,
    actor_count,
    actor_failure,
    actor_options,
    connect,
    death_detail,
    disconnect,
    entry_resources,
    start_actor_process,
    where_am_i,
)
from graspsim.protocol.request import RunRequest
from graspsim.protocol.worker_pool import ATTEMPT_STAGES, STAGE_WORDS, UNATTRIBUTED_DEATHS
from graspsim.records import Record

AGAIN = "it died again when run alone on a fresh Ray actor"


class _StageBoard:
    """What each watched actor is doing ({key: (index, stage, scenario)}), kept where a death cannot reach it."""

    def __init__(self) -> None:
        self.stages: dict[int, dict[str, Any]] = {}

    def note(self, key: int, stage: str, detail: Any) -> None:
        slot = self.stages.setdefault(key, {"index": -1, "stage": "setup", "scenario": None})
        if stage == "scenario":
            slot["scenario"] = detail
            return
        if detail is not None:  # "reset" and "setup" name the attempt
            slot["index"], slot["scenario"] = int(detail), None
        slot["stage"] = stage

    def read(self, key: int) -> dict[str, Any]:
        return self.stages.pop(key, {"index": -1, "stage": "setup", "scenario": None})


class _AttemptActor:
    """One Ray actor: a kept Rig and policies, running the attempts sent to it; a watched one tells its board
    each stage before entering it (a round trip each, so only for an attempt re-run after a death)."""

    def __init__(self, threads: int, cwd: str, board: Any = None, key: int = -1) -> None:
        start_actor_process(threads, cwd)
        self.kept = KeptRigBackend()
        self.watch(board, key)

    def watch(self, board: Any, key: int = -1) -> None:
        if board is None:
            attempt_module.watch_stages(None)
            return
        ray = sys.modules["ray"]
        attempt_module.watch_stages(lambda stage, detail: ray.get(board.note.remote(key, stage, detail)))

    def where(self) -> tuple[str, str, int]:
        return where_am_i()

    def attempt(self, config: Any, policy: PolicyRef, seed: int, index: int) -> Record:
        return next(self.kept.map(RunRequest(config, policy, index + 1, seed), [index]))


@dataclasses.dataclass
class _Slot:
    """An actor and the attempts sent to it, oldest first; `watched`: the index it re-runs alone, and since."""

    actor: Any
    key: int
    sent: deque[tuple[Any, int]] = dataclasses.field(default_factory=deque)
    watched: tuple[int, float] | None = None


class RayBackend:
    """Attempts on Ray actors, kept for many runs in a row (a sweep's cells, a sensitivity curve's points) while
    their resources stay the same; close() ends them (and a Ray this process started)."""

    def __init__(self, settings: RaySettings | None = None) -> None:
        self.settings = settings or RaySettings()
        self._slots: list[_Slot] = []
        self._options: dict[str, Any] | None = None
        self._board: Any = None
        self._keys = itertools.count()
        self._ray: Any = None
        self._classes: tuple[Any, Any] | None = None  # the actor classes, made remote once per connection
        self.target = 0  # how many actors the current resources hold
        self.ran = 0  # attempts recorded through this backend

    def start(self, request: RunRequest) -> None:
        """Join the cluster and start the actors now, so their start-up runs while the caller still checks the
        request (run_protocol's validate_request); each builds its Rig and policy with its first attempt."""
        self._prepare(request)
        while len(self._slots) < self.target:
            self.new_slot()

    def _prepare(self, request: RunRequest) -> None:
        ray = self._ray = self._ray or connect(self.settings)
        options = actor_options(self.settings, entry_resources(request.policy.spec), memory_limit_mb(request.config))
        if options != self._options:  # another policy's resources: other actors
            self._end_actors()
            self._options = options
            self.target = actor_count(ray, self.settings, options, request.attempts)

    def map(self, request: RunRequest, indices: Iterable[int]) -> Iterator[Record]:
        queue = iter(indices)
        first = next(queue, None)
        if first is None:
            return
        self._prepare(request)
        # a worker_memory_mb run reserves that memory on a node instead: an address-space cap would break the
        # actor's own Ray threads, which map the node's object store
        config = request.config
        if memory_limit_mb(config) is not None:
            config = dataclasses.replace(config, execution=dataclasses.replace(config.execution, worker_memory_mb=None))
        supervisor = _Supervisor(self, self._ray, request, config)
        for record in supervisor.run(itertools.chain((first,), queue)):
            self.ran += 1  # every record, a dead actor's finished ones and a death's own included
            yield record

    def new_slot(self, watched: int | None = None) -> _Slot:
        ray, options = self._ray, dict(self._options or {})
        key = next(self._keys)
        if self._classes is None:
            self._classes = (ray.remote(_AttemptActor), ray.remote(_StageBoard))
        attempt_actor, stage_board = self._classes
        board = None
        if watched is not None:
            if self._board is None:
                self._board = stage_board.options(num_cpus=0).remote()
            board = self._board
        threads = max(1, int(options.get("num_cpus", 1)))
        actor = attempt_actor.options(**options).remote(threads, os.getcwd(), board, key)
        slot = _Slot(actor, key, watched=(watched, time.perf_counter()) if watched is not None else None)
        self._slots.append(slot)
        return slot

    def drop(self, slot: _Slot) -> None:
        self._slots.remove(slot)
        with contextlib.suppress(Exception):  # already gone with its node
            self._ray.kill(slot.actor)

    def read_board(self, key: int) -> dict[str, Any]:
        return self._ray.get(self._board.read.remote(key))

    def _end_actors(self) -> None:
        for slot in list(self._slots):
            self.drop(slot)

    def where(self) -> list[tuple[str, str, int]]:
        """(Ray node id, host, pid) of each live actor."""
        return self._ray.get([slot.actor.where.remote() for slot in self._slots]) if self._slots else []

    def close(self, leave: bool = True) -> None:
        """End the actors, noting where the attempts ran, and with `leave` the connection (and a Ray that
        connect() started here)."""
        if self._ray is not None:
            if self._slots and self.ran:
                places = self.where()
                print(
                    f"graspsim: note: Ray: {self.ran} attempts on {len(places)} actors over "
                    f"{len({node for node, _, _ in places})} node(s) ({', '.join(sorted({h for _, h, _ in places}))})",
                    file=sys.stderr,
                    flush=True,
                )
            self._end_actors()
            self._board = None
            self._classes = None
            self._options = None
            self._ray = None
            if leave:
                disconnect()


class _Supervisor:
    """One run's attempts through a RayBackend's actors, applying the rule for an actor's death."""

    def __init__(self, backend: RayBackend, ray: Any, request: RunRequest, config: Any) -> None:
        self.backend, self.ray, self.request, self.config = backend, ray, request, config
        self.again: deque[int] = deque()  # sent to an actor that died before it began: to any actor, first
        self.suspects: deque[int] = deque()  # running when its actor died: to run again alone
        self.unattributed = 0

    def run(self, queue: Iterator[int]) -> Iterator[Record]:
        backend = self.backend
        while True:
            self._fill(queue)
            running = {ref: slot for slot in backend._slots for ref, _ in slot.sent}
            if not running:
                return
            self.ray.wait(list(running), num_returns=1)  # then every one that is ready by now
            ready, _ = self.ray.wait(list(running), num_returns=len(running), timeout=0)
            for ref in ready:
                slot = running[ref]
                if slot not in backend._slots or all(r is not ref for r, _ in slot.sent):
                    continue  # its actor's death has been dealt with
                yield from self._collect(slot, ref)

    def _fill(self, queue: Iterator[int]) -> None:
        backend = self.backend
        while self.suspects and len(backend._slots) < backend.target:
            index = self.suspects.popleft()
            self._send(backend.new_slot(watched=index), index)
        while not self.suspects and len(backend._slots) < backend.target and (self.again or self._peek(queue)):
            backend.new_slot()
        for slot in backend._slots:
            while slot.watched is None and len(slot.sent) < backend.settings.window:
                index = self.again.popleft() if self.again else next(queue, None)
                if index is None:
                    return
                self._send(slot, index)

    def _peek(self, queue: Iterator[int]) -> bool:
        following = next(queue, None)
        if following is None:
            return False
        self.again.append(following)
        return True

    def _send(self, slot: _Slot, index: int) -> None:
        ref = slot.actor.attempt.remote(self.config, self.request.policy, self.request.seed, index)
        slot.sent.append((ref, index))

    def _collect(self, slot: _Slot, ref: Any) -> Iterator[Record]:
        try:
            record = self.ray.get(ref)
        except self.ray.exceptions.RayActorError as exc:
            yield from self._died(slot, exc)
            return
        except Exception as exc:  # the task's own exception: a worker that could not set up, in its words
            raise actor_failure(exc) from None
        slot.sent = deque((r, i) for r, i in slot.sent if r is not ref)
        if slot.watched is not None:  # a watched actor is sent its one attempt alone
            slot.watched = None  # it ended normally: this actor is one of the others now
            slot.actor.watch.remote(None)
        self.unattributed = 0
        yield record

    def _died(self, slot: _Slot, error: BaseException) -> Iterator[Record]:
        """Every attempt the dead actor had finished is kept, the first it had not was running and is suspect,
        the rest never began."""
        backend = self.backend
        sent = list(slot.sent)
        watched = slot.watched
        board = backend.read_board(slot.key) if watched is not None else None
        backend.drop(slot)
        unfinished = []
        for ref, index in sent:
            done, _ = self.ray.wait([ref], timeout=0)
            if done:
                try:
                    yield self.ray.get(ref)
                    continue
                except Exception:
                    pass
            unfinished.append(index)
        if not unfinished:
            return
        running, never_began = unfinished[0], unfinished[1:]
        self.again.extendleft(reversed(never_began))
        detail = death_detail(error)
        if watched is not None and board is not None and board["stage"] in ATTEMPT_STAGES:
            self.unattributed = 0
            yield self._death_record(running, detail, board, time.perf_counter() - watched[1])
            return
        if watched is not None or "start-up failed" in detail:
            self.unattributed += 1
            if self.unattributed >= UNATTRIBUTED_DEATHS:
                raise GraspsimError(
                    f"Ray actors died {self.unattributed} times in a row before running any attempt ({detail}): each "
                    "actor builds the Rig and calls the policy's factory, so graspsim, the policy and its files "
                    "must be installed on every node (docs/cluster.md)"
                )
        self.suspects.append(running)
        print(
            f"graspsim: note: a Ray actor died ({detail}) running attempt {running}: it runs again alone on a "
            f"fresh actor" + (f"; {len(never_began)} queued behind it go to the others" if never_began else ""),
            file=sys.stderr,
            flush=True,
        )

    def _death_record(self, index: int, detail: str, board: dict[str, Any], seconds: float) -> Record:
        stage = board["stage"]
        error = f"worker died: {detail}, in {STAGE_WORDS.get(stage, stage)}; {AGAIN}"
        category = "policy_error" if stage == "policy" else "error"
        measurements = {"worker_exitcode": None, "died_in": stage}
        return lost_record(self.request.seed, index, category, error, board["scenario"], seconds, measurements)


__all__ = ["AGAIN", "RayBackend", "RaySettings"]
