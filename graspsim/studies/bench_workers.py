"""`graspsim bench`'s workers and memory: a spawned worker's start-up, its resident memory after building and
after N attempts, and attempts per second through run_protocol for 1, 2, ... workers."""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from graspsim.config import AttemptConfig
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.rig import Rig
from graspsim.studies.bench_request import BenchRequest


def resident_kb() -> dict[str, int | None]:
    """This process's resident set now and at its peak, kB (/proc/self/status; getrusage's peak elsewhere)."""
    found: dict[str, int | None] = {"rss_kb": None, "peak_rss_kb": None}
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                found["rss_kb" if key == "VmRSS" else "peak_rss_kb"] = int(value.split()[0])
    except OSError:
        import resource

        found["peak_rss_kb"] = int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    return found


_BENCH_WORKER: dict[str, Any] = {}


def _init_bench_worker(config: AttemptConfig, policy_ref: PolicyRef, threads: int) -> None:
    """A worker set up as the process pool's (graspsim.protocol.backends), timing what it does."""
    from graspsim.protocol.backends import prepare_worker_process

    _BENCH_WORKER["init_started"] = time.time()
    start = time.perf_counter()
    prepare_worker_process(threads)
    _BENCH_WORKER["setup_s"] = time.perf_counter() - start
    start = time.perf_counter()
    rig = Rig(config)
    _BENCH_WORKER["rig_build_s"] = time.perf_counter() - start
    start = time.perf_counter()
    _BENCH_WORKER["policy"] = load_policy(policy_ref)
    _BENCH_WORKER["policy_load_s"] = time.perf_counter() - start
    _BENCH_WORKER["rig"] = rig
    _BENCH_WORKER["after_build"] = resident_kb()


def _bench_worker_ready() -> dict[str, Any]:
    keys = ("init_started", "setup_s", "rig_build_s", "policy_load_s", "after_build")
    return {key: _BENCH_WORKER[key] for key in keys} | {"pid": os.getpid()}


def _bench_worker_attempts(seed: int, indices: Sequence[int]) -> dict[str, Any]:
    rig, policy = _BENCH_WORKER["rig"], _BENCH_WORKER["policy"]
    start = time.perf_counter()
    for index in indices:
        run_attempt(rig, policy, seed, index)
    return {"attempts": len(indices), "attempts_s": time.perf_counter() - start, "after_attempts": resident_kb()}


def measure_worker_start(request: BenchRequest) -> dict[str, Any]:
    """One spawned worker: submit to ready (interpreter, imports, Rig, policy), then its memory over N attempts."""
    import multiprocessing

    threads = max(1, os.cpu_count() or 1)  # one worker: the pool would give it every core
    context = multiprocessing.get_context("spawn")
    initargs = (request.config, request.policy, threads)
    with ProcessPoolExecutor(1, mp_context=context, initializer=_init_bench_worker, initargs=initargs) as pool:
        submitted, start = time.time(), time.perf_counter()
        ready = pool.submit(_bench_worker_ready).result()
        startup_s = time.perf_counter() - start
        ran = pool.submit(_bench_worker_attempts, request.seed, range(request.attempts)).result()
    return {
        "startup_s": round(startup_s, 4),  # submit -> a built Rig and policy, ready for the first attempt
        "interpreter_and_imports_s": round(ready["init_started"] - submitted, 4),  # spawn to the initializer
        "worker_setup_s": round(ready["setup_s"], 4),  # backends.prepare_worker_process
        "rig_build_s": round(ready["rig_build_s"], 4),
        "policy_load_s": round(ready["policy_load_s"], 4),
        "rss_after_build_kb": ready["after_build"]["rss_kb"],
        "attempts": ran["attempts"],
        "attempts_per_s": round(ran["attempts"] / ran["attempts_s"], 3) if ran["attempts_s"] > 0 else None,
        "rss_after_attempts_kb": ran["after_attempts"]["rss_kb"],
        "peak_rss_kb": ran["after_attempts"]["peak_rss_kb"],
    }


def worker_counts(workers_max: int) -> list[int]:
    """1, 2, 4, ... up to workers_max, workers_max included."""
    counts = [1]
    while counts[-1] * 2 < workers_max:
        counts.append(counts[-1] * 2)
    return sorted({*counts, max(1, workers_max)})


def measure_throughput(
    request: BenchRequest, workers: int, out_dir: Path, backend: Any = None, connect_s: float | None = None
) -> dict[str, Any]:
    """`workers_attempts` attempts through run_protocol with `workers` (one: in this process, as `graspsim run`
    does; more: this process and workers - 1 spawned ones), into a fresh run directory.  `steady_attempts_per_s` is the
    rate over the run's second half, once every spawned worker has long started (this process runs attempts
    while they start up, so the first records do not say when all are running): what a long run gets.  backend:
    a RayBackend of `workers` actors (already joined to its cluster, in `connect_s`) instead of the local pool."""
    from graspsim.protocol.request import RunRequest
    from graspsim.protocol.runner import run_protocol

    arrivals: list[float] = []
    start, cpu_start = time.perf_counter(), time.process_time()
    run_protocol(
        RunRequest(request.config, request.policy, request.workers_attempts, request.seed),
        out_dir,
        workers=workers,
        on_record=lambda _: arrivals.append(time.perf_counter()),
        backend=backend,
    )
    wall_s, driver_cpu_s = time.perf_counter() - start, time.process_time() - cpu_start
    later = arrivals[len(arrivals) // 2 :]
    steady = (len(later) - 1) / (later[-1] - later[0]) if len(later) > 1 and later[-1] > later[0] else None
    return {
        "backend": "local" if backend is None else "ray",
        "workers": workers,
        **({} if connect_s is None else {"connect_s": round(connect_s, 3)}),
        # this process's CPU per attempt: on Ray the driver's whole share (probe, journal, scheduling)
        "driver_cpu_ms_per_attempt": round(1000 * driver_cpu_s / max(1, len(arrivals)), 2),
        "attempts": len(arrivals),
        "wall_s": round(wall_s, 3),
        "attempts_per_s": round(len(arrivals) / wall_s, 3),
        "first_record_s": round(arrivals[0] - start, 3) if arrivals else None,
        "steady_attempts_per_s": None if steady is None else round(steady, 3),
    }


def measure_workers(request: BenchRequest) -> dict[str, Any]:
    """Start-up and memory of one worker; attempts per second for each worker count, and each over one's."""
    start = measure_worker_start(request)
    with tempfile.TemporaryDirectory(prefix="graspsim-bench-") as tmp:
        runs = [measure_throughput(request, n, Path(tmp) / f"workers-{n}") for n in worker_counts(request.workers_max)]
        if request.ray is not None:
            runs += _ray_throughput(request, Path(tmp))
    one = runs[0]
    for run in runs:  # each count's rate over the local pool's one worker
        for key, ratio in (("attempts_per_s", "speedup"), ("steady_attempts_per_s", "steady_speedup")):
            mine, base = run[key], one[key]
            run[ratio] = round(mine / base, 3) if mine and base else None
    return {"start": start, "throughput": runs}


def _ray_throughput(request: BenchRequest, tmp: Path) -> list[dict[str, Any]]:
    """The throughput runs again on Ray actors, 1, 2, ... of them (at most --ray-actors, else workers_max),
    each a fresh set of actors; joining the cluster (or starting Ray here) timed once, apart."""
    import dataclasses

    from graspsim.protocol.ray_backend import RayBackend
    from graspsim.protocol.ray_cluster import connect, disconnect

    started = time.perf_counter()
    connect(request.ray)
    connect_s = time.perf_counter() - started
    runs = []
    try:
        for n in worker_counts(request.ray.actors or request.workers_max):
            backend = RayBackend(dataclasses.replace(request.ray, actors=n))
            try:
                runs.append(measure_throughput(request, n, tmp / f"ray-{n}", backend, connect_s))
            finally:
                backend.close(leave=False)  # its actors; the cluster stays joined for the next count
    finally:
        disconnect()
    return runs


__all__ = ["measure_throughput", "measure_worker_start", "measure_workers", "resident_kb", "worker_counts"]
