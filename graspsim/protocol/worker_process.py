"""Inside a spawned worker process: what every worker does first (exit with its parent, render headless, share
the cores, report its stages into its pool's StageWatch) and the address-space limit it lives under."""

from __future__ import annotations

import os
import sys
import threading
import time

from graspsim.protocol import attempt as attempt_module
from graspsim.protocol.worker_pool import StageWatch

_MEMORY_POLL_S = 0.2  # how often a worker under a memory limit notes its address space


def _watch_over(parent: int, watch: StageWatch | None, slot: int, memory_mb: int | None) -> None:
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


def prepare_worker_process(threads: int, watch: StageWatch | None = None, memory_mb: int | None = None) -> None:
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


__all__ = ["limit_memory", "prepare_worker_process"]
