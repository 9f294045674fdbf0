"""Fault injection for tests/test_faults_workers.py: the oracle's grasps, with a fault on chosen attempts.

A fault fires only in a spawned worker process (never in the process that runs the command, which is the test's
own: a serial run of the same policy is the oracle's, and the policy check at load never sees a fault), and
only on the attempt whose `obs.meta["rng_seed"]` is `rng_seed` (a test learns each attempt's from a serial run
with `fault=record`), or on every attempt where `rng_seed` is left out.

    fault=record   path=FILE        append each attempt's rng_seed to FILE (in index order, in a serial run)
    fault=exit     code=N           os._exit(N)
    fault=segv                      SIGSEGV to itself, as a crash in native code
    fault=hog                       allocate 64 MB arrays without bound (under worker_memory_mb: MemoryError)
    fault=pause    path=FILE        write its pid to FILE and sleep `seconds`, for the test to kill -9 it; where
                                    FILE exists already (the retry), nothing
    anywhere=1                      fire in the command's own process too (a serial run's death)
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np

from graspsim import GraspPrediction, Observation
from graspsim.policy import PolicyRef, load_policy

FAULTS = ("record", "exit", "segv", "hog", "pause")


class FaultyOracle:
    """The oracle, but for its fault."""

    name = "faulty-oracle"

    def __init__(self, fault: str, rng_seed: int | None, code: int, path: str, seconds: float, anywhere: bool) -> None:
        if fault not in FAULTS:
            raise ValueError(f"fault must be one of {', '.join(FAULTS)}, got {fault!r}")
        self.inner: Any = load_policy(PolicyRef("oracle"))
        self.needs, self.inputs = self.inner.needs, self.inner.inputs
        self.fault, self.rng_seed, self.code, self.path = fault, rng_seed, code, path
        self.seconds, self.anywhere = seconds, anywhere

    def predict(self, obs: Observation) -> GraspPrediction:
        seed = int(obs.meta["rng_seed"])
        if self.fault == "record":
            if seed != 0:  # the load check's probe carries 0
                with open(self.path, "a") as out:
                    out.write(f"{seed}\n")
        elif self._fires(seed):
            self._fire()
        return self.inner.predict(obs)

    def _fires(self, seed: int) -> bool:
        in_worker = multiprocessing.parent_process() is not None
        return (in_worker or self.anywhere) and seed != 0 and self.rng_seed in (None, seed)

    def _fire(self) -> None:
        if self.fault == "exit":
            os._exit(self.code)
        if self.fault == "segv":
            os.kill(os.getpid(), signal.SIGSEGV)
        if self.fault == "hog":
            hoard = []
            while True:
                hoard.append(np.ones(64 << 20, dtype=np.uint8))
        if self.fault == "pause" and not Path(self.path).exists():
            Path(self.path).write_text(str(os.getpid()))
            time.sleep(self.seconds)


def make_policy(
    fault: str = "record",
    rng_seed: Any = None,
    code: Any = 3,
    path: str = "",
    seconds: Any = 30,
    anywhere: Any = 0,
) -> FaultyOracle:
    """--policy-arg values arrive as numbers where they read as numbers."""
    seed = None if rng_seed in (None, "") else int(rng_seed)
    return FaultyOracle(str(fault), seed, int(code), str(path), float(seconds), str(anywhere) in ("1", "True", "true"))
