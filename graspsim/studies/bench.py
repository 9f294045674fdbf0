"""`graspsim bench`: the one place for the harness's performance numbers, each section a plain dict (JSON as is).

Sections (BENCH_SECTIONS; any may be skipped):

- `phases`: wall seconds per phase of N attempts in this process (median, p90), from each record's `timings`,
  and what building the scene and loading the policy cost.
- `floor`: the physics floor of the same attempts.  Attempt i's grasp (its record's world `pose`) is executed
  again on a Rig compiled with only that attempt's target object (robot, gripper, desk, the object), placed
  where the attempt placed it and given the mass and friction the attempt drew; the floor of a phase is the
  wall time spent inside `mujoco.mj_step` there.  Harness minus floor is what the harness adds over the
  physics it cannot avoid: the parked objects, the monitors, the Python around each step.
- `render`: per camera preset, at its native size and at 224 x 224: RGB, depth, the capture the Rig makes,
  a depth-only capture where the camera offers one, the colour model and the depth noise model.
- `workers`: a spawned worker's start-up (submit to a built Rig and policy), its resident memory after
  building and after N attempts, and attempts per second through `run_protocol` for 1, 2, ... workers.
- `machine`: CPU, library versions, MUJOCO_GL, the load average when the bench started, the date.

Each section is its own module (bench_phases, bench_floor, bench_render, bench_workers; bench_table prints
them); this one runs the request (bench_request) and says what the machine is (graspsim.provenance's facts and
what only a benchmark needs: the usable CPUs, the load, MUJOCO_GL, the date).  Numbers only: nothing here judges a
speed (tests assert structure and counts, never time).
"""

from __future__ import annotations

import datetime
import os
import platform
import time
from typing import Any

from graspsim.policy import load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.rig import Rig
from graspsim.provenance import machine
from graspsim.studies.bench_floor import PhysicsFloor, summarise_floor
from graspsim.studies.bench_phases import booked_physics, execution_phases, summarise_phases
from graspsim.studies.bench_render import camera_presets, measure_render
from graspsim.studies.bench_request import BENCH_SECTIONS, BenchRequest, Log, parse_skip
from graspsim.studies.bench_table import format_bench
from graspsim.studies.bench_workers import measure_workers, worker_counts


def run_bench(request: BenchRequest, policy: Any = None, log: Log | None = None) -> dict[str, Any]:
    """Every section the request wants, in one dict; `policy`: the one loaded and checked already (or None)."""
    say = log or (lambda _: None)
    result: dict[str, Any] = {
        "request": {
            "config": request.config.to_dict(),
            "policy": {"spec": request.policy.spec, "args": dict(request.policy.args)},
            "attempts": request.attempts,
            "seed": request.seed,
            "workers_max": request.workers_max,
            "workers_attempts": request.workers_attempts,
            "render_repeats": request.render_repeats,
        },
        "skipped": sorted(request.skip),
    }
    if request.wants("machine"):  # first: the load average before the bench itself loads the machine
        result["machine"] = machine_facts()
    if request.wants("phases") or request.wants("floor"):
        say(f"bench: {request.attempts} attempts in this process" + (", each on its floor" * request.wants("floor")))
        phases, floor = measure_attempts(request, policy)
        if request.wants("phases"):
            result["phases"] = phases
        if floor is not None:
            result["floor"] = floor
    if request.wants("render"):
        say(f"bench: rendering, {len(camera_presets())} camera presets x 2 sizes x {request.render_repeats}")
        result["render"] = measure_render(request.config, request.seed, request.render_repeats)
        if "machine" in result:
            result["machine"]["gl_renderer"] = result["render"].get("gl_renderer")
    if request.wants("workers"):
        counts = worker_counts(request.workers_max)
        say(f"bench: worker start-up, and {request.workers_attempts} attempts with each of {counts} workers")
        result["workers"] = measure_workers(request)
    return result


def measure_attempts(request: BenchRequest, policy: Any = None) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Run the attempts (each followed by its floor, interleaved, so both see the same machine load)."""
    from graspsim.scene.objects.decompose import DecompositionStats

    start = time.perf_counter()
    policy = policy if policy is not None else load_policy(request.policy)
    policy_s = time.perf_counter() - start
    start = time.perf_counter()
    rig = Rig(request.config)
    build_s = time.perf_counter() - start
    decomposition = {"coacd_runs": DecompositionStats.runs, "cache_hits": DecompositionStats.hits}  # before floors
    floor = PhysicsFloor(request.config) if request.wants("floor") else None
    records, floors = [], []
    for index in range(request.attempts):
        record = run_attempt(rig, policy, request.seed, index)
        records.append(record)
        if floor is not None:
            floors.append(floor.replay(record, rig.scene))
    phases = summarise_phases(records)
    phases.update(
        scene_build_s=round(build_s, 4),
        policy_load_s=round(policy_s, 4),
        decomposition=decomposition,
    )
    timestep = float(rig.scene.model.opt.timestep)
    return phases, (None if floor is None else summarise_floor(records, floors, timestep, floor.build_s))


def machine_facts() -> dict[str, Any]:
    """What the numbers were measured on: graspsim.provenance's machine (versions from the packages' metadata:
    importing torch takes seconds), with what only a benchmark reads beside it (the CPUs this process may use,
    the load average, MUJOCO_GL, the date)."""
    facts = machine()
    versions = facts["versions"]
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None
    return {
        "cpu_model": facts["cpu"]["model"] or platform.machine(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable,
        "load_average_at_start": load,  # 1, 5, 15 minutes: others' load skews every number here
        "python": facts["python"],
        "platform": facts["platform"],
        "mujoco": versions["mujoco"],
        "numpy": versions["numpy"],
        "torch": versions["torch"],
        "graspsim": versions["graspsim"],
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "gl_renderer": None,  # filled in by the render section, which holds a GL context
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


__all__ = [
    "BENCH_SECTIONS",
    "BenchRequest",
    "PhysicsFloor",
    "booked_physics",
    "execution_phases",
    "format_bench",
    "machine_facts",
    "measure_render",
    "measure_workers",
    "parse_skip",
    "run_bench",
    "worker_counts",
]
