"""`graspsim bench`: the one place for the harness's performance numbers, each section a plain dict (JSON as is).

Sections (SECTIONS; any may be skipped):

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

Numbers only: nothing here judges a speed (tests assert structure and counts, never time).
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib.metadata
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from graspsim.config import AttemptConfig
from graspsim.control.trace import PhaseTimer
from graspsim.errors import SpecError
from graspsim.grasp import GraspPose
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.rig import Rig
from graspsim.scene.scene import Scene
from graspsim.scene.tabletop import object_name
from graspsim.scene.target_rule import DEFAULT_TARGET_RULE

SECTIONS = ("phases", "floor", "render", "workers", "machine")
NOT_EXECUTION = ("reset", "observe_pose", "render", "policy", "total")  # timings keys before the executor runs
NETWORK_SIZE = 224  # the second render size: what a grasp network is fed
Log = Callable[[str], None]


@dataclass(frozen=True)
class BenchRequest:
    """What to measure: the attempts' config and policy, how many attempts (the phases, the floor and a worker's
    memory), how many in each run of the throughput (more: a spawned worker's second of start-up must not be
    most of the run), which sections."""

    config: AttemptConfig
    policy: PolicyRef
    attempts: int = 20
    seed: int = 0
    workers_max: int = 2
    render_repeats: int = 10
    skip: frozenset[str] = frozenset()
    workers_attempts: int = 100

    def wants(self, section: str) -> bool:
        return section not in self.skip


def parse_skip(text: str | None) -> frozenset[str]:
    """`render,workers` -> the sections to leave out; an unknown name is refused with the known ones."""
    names = frozenset(part.strip() for part in (text or "").split(",") if part.strip())
    unknown = sorted(names - set(SECTIONS))
    if unknown:
        raise SpecError("command line", "--skip", text, f"unknown section {unknown[0]!r}; known: {', '.join(SECTIONS)}")
    return names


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


# ---- statistics ------------------------------------------------------------------------------------------


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(1000.0 * seconds, 3)


def spread_ms(values: Sequence[float]) -> dict[str, Any]:
    """n, median, p90 and max of seconds, in ms (None where there are no values)."""
    if not values:
        return {"n": 0, "median_ms": None, "p90_ms": None, "max_ms": None}
    return {
        "n": len(values),
        "median_ms": _ms(statistics.median(values)),
        "p90_ms": _ms(float(np.percentile(values, 90))),
        "max_ms": _ms(max(values)),
    }


def _median(values: Sequence[float]) -> float | None:
    return statistics.median(values) if values else None


# ---- phases and the physics floor -------------------------------------------------------------------------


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


def summarise_phases(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-phase spread of the records' `timings`, in the order the phases ran; outcomes counted."""
    by_phase: dict[str, list[float]] = {}
    for record in records:
        for phase, seconds in phase_seconds(record["timings"]).items():
            by_phase.setdefault(phase, []).append(seconds)
    categories: dict[str, int] = {}
    for record in records:
        category = record["outcome"]["category"]
        categories[category] = categories.get(category, 0) + 1
    wall = sum(by_phase.get("total", []))
    return {
        "attempts": len(records),
        "successes": sum(int(r["outcome"]["success"]) for r in records),
        "categories": categories,
        "phases": {phase: spread_ms(values) for phase, values in by_phase.items()},
        "attempts_per_s": round(len(records) / wall, 3) if wall > 0 else None,
    }


def phase_seconds(timings: dict[str, Any]) -> dict[str, float]:
    """A record's wall seconds per phase (and `total`), leaving out what is not a phase's number (such as
    `timings["mj_step"]`, the seconds inside mj_step per phase, where records carry it)."""
    return {phase: float(value) for phase, value in timings.items() if isinstance(value, (int, float))}


def booked_physics(record: dict[str, Any]) -> dict[str, tuple[int, float | None]]:
    """A record's physics per phase as (steps, seconds inside mj_step or None): the steps from `physics`, the
    seconds from `timings["mj_step"]` (None for a phase it lacks)."""
    seconds = record["timings"].get("mj_step") or {}
    return {
        phase: (int(steps), None if seconds.get(phase) is None else float(seconds[phase]))
        for phase, steps in (record.get("physics") or {}).items()
    }


def execution_phases(timings: dict[str, Any]) -> list[str]:
    """The phases the executor ran (plan, open, ..., hold), in order, from a timings dict."""
    return [phase for phase in phase_seconds(timings) if phase not in NOT_EXECUTION]


def _object_parts(scene: Scene, object_id: str) -> tuple[int, np.ndarray]:
    """An object's body id and its collision geoms (named OBJ_c0, OBJ_c1, ... by tabletop.add_objects)."""
    model = scene.model
    body = model.body(object_name(object_id)).id
    prefix = f"{object_name(object_id)}_c"
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom(g).name.startswith(prefix)]
    return body, np.array(geoms, dtype=int)


def copy_drawn_physics(source: Scene, target: Scene, object_id: str) -> None:
    """Give the floor's object the mass, inertia and friction the attempt drew for it (Scene.randomise), read
    from the harness scene right after the attempt (they stay until its next placement)."""
    body_from, geoms_from = _object_parts(source, object_id)
    body_to, geoms_to = _object_parts(target, object_id)
    target.model.body_mass[body_to] = source.model.body_mass[body_from]
    target.model.body_inertia[body_to] = source.model.body_inertia[body_from]
    if len(geoms_from) == len(geoms_to):
        target.model.geom_friction[geoms_to] = source.model.geom_friction[geoms_from]


class PhysicsFloor:
    """Replays attempts' grasps on Rigs holding only their target object (one Rig per object, built once)."""

    def __init__(self, config: AttemptConfig) -> None:
        # one object on the desk: the single layout, whatever the attempts' layout was
        scene = dataclasses.replace(config.scene, layout="single", target_rule=DEFAULT_TARGET_RULE)
        self.config = dataclasses.replace(config, scene=scene)
        self.rigs: dict[str, Rig] = {}
        self.build_s = 0.0

    def rig(self, object_id: str) -> Rig:
        if object_id not in self.rigs:
            start = time.perf_counter()
            rig = Rig(self.config, object_ids=(object_id,))
            rig.camera.close()  # the floor renders nothing: no GL context held per object
            self.rigs[object_id] = rig
            self.build_s += time.perf_counter() - start
        return self.rigs[object_id]

    def replay(self, record: dict[str, Any], harness: Scene) -> dict[str, Any] | None:
        """The floor run of one attempt: its timings, physics, steps and outcome; None where the attempt
        executed no grasp (the policy failed, the prediction was refused, the settling blew up)."""
        scenario, pose = record.get("scenario"), record.get("pose")
        if not scenario or not pose:
            return None
        target, where = scenario["target"], scenario["placement"]
        rig = self.rig(target)
        timer = PhaseTimer()
        timer.start("reset")
        rig.scene.place(target, where["x"], where["y"], where["yaw"])
        physics = {"reset": _entry(*rig.scene.settle_physics)}
        copy_drawn_physics(harness, rig.scene, target)
        if rig.mount == "wrist":  # the harness captured from the observation pose and planned from there
            timer.start("observe_pose")
            rig.executor.move_to_observation_pose()
        trace = rig.executor.execute(GraspPose.from_dict(pose), timer, push=rig.push)
        physics.update({phase: _entry(*tally) for phase, tally in trace.physics.items()})
        return {
            "target": target,
            "timings": timer.stop(),
            "physics": physics,  # {phase: {"steps", "mj_step_s"}}, the settling under "reset"
            "sim_steps": int(round(trace.sim_time_s / float(rig.scene.model.opt.timestep))),
            "phase_reached": trace.phase_reached,
        }


def _entry(steps: int, seconds: float) -> dict[str, Any]:
    return {"steps": int(steps), "mj_step_s": float(seconds)}


def _floor_attempt(record: dict[str, Any], floor: dict[str, Any], timestep: float) -> dict[str, Any]:
    """One attempt beside its floor run: what each executed and how many physics steps each took."""
    harness_phases = execution_phases(record["timings"])
    floor_phases = execution_phases(floor["timings"])
    sim_s = record["outcome"]["measurements"].get("sim_time_s") or 0.0
    return {
        "index": record["index"],
        "target": floor["target"],
        "category": record["outcome"]["category"],
        "harness_phases": harness_phases,
        "floor_phases": floor_phases,
        "harness_steps": int(round(sim_s / timestep)),
        "floor_steps": floor["sim_steps"],
        "harness_phase_reached": record["outcome"]["measurements"].get("phase_reached"),
        "floor_phase_reached": floor["phase_reached"],
    }


def summarise_floor(
    records: Sequence[dict[str, Any]], floors: Sequence[dict[str, Any] | None], timestep: float, build_s: float
) -> dict[str, Any]:
    """Per phase that steps physics, and for all of them together (`total`): the harness's median wall time,
    the floor's median mj_step time, their difference and ratio, the simulated seconds; with each replayed
    attempt beside its floor run."""
    pairs = [(r, f) for r, f in zip(records, floors, strict=True) if f is not None]
    harness_physics = bool(records) and all(_times_physics(r) for r in records)
    order: list[str] = []
    for record, floor in pairs:
        order += [p for p in phase_seconds(record["timings"]) if p in floor["physics"] and p not in order]
    phases = {phase: _floor_row([_sample(r, f, (phase,)) for r, f in pairs], timestep) for phase in order}
    phases = {phase: row for phase, row in phases.items() if row is not None}
    if pairs:  # the phases both stepped, summed per attempt
        phases["total"] = _floor_row([_sample(r, f, tuple(f["physics"])) for r, f in pairs], timestep)
    steps = sum(e["steps"] for _, f in pairs for e in f["physics"].values())
    seconds = sum(e["mj_step_s"] for _, f in pairs for e in f["physics"].values())
    return {
        "replayed": len(pairs),
        "not_replayed": len(records) - len(pairs),  # attempts that executed no grasp
        "floor_rigs": len({f["target"] for _, f in pairs}),
        "floor_build_s": round(build_s, 4),
        "timestep_s": timestep,
        "harness_physics": harness_physics,  # whether the records carry `physics` (mj_step time per phase)
        "floor_steps_per_s": round(steps / seconds, 1) if seconds > 0 else None,
        "phases": phases,
        "per_attempt": [_floor_attempt(r, f, timestep) for r, f in pairs],
    }


def _times_physics(record: dict[str, Any]) -> bool:
    """Whether the record says how long its phases spent inside mj_step (records before `physics` do not)."""
    return "physics" in record and all(seconds is not None for _, seconds in booked_physics(record).values())


_Sample = tuple[float, float, int, float | None, int | None]  # harness s, floor s, floor steps, harness mj_step


def _sample(record: dict[str, Any], floor: dict[str, Any], phases: Sequence[str]) -> _Sample | None:
    """One attempt's seconds and steps summed over `phases`; None where either side did not run one of them."""
    wall, booked = phase_seconds(record["timings"]), booked_physics(record)
    if not all(p in wall and p in floor["physics"] for p in phases):
        return None
    harness = [booked[p] for p in phases if p in booked and booked[p][1] is not None]
    complete = len(harness) == len(phases)
    return (
        sum(wall[p] for p in phases),
        sum(float(floor["physics"][p]["mj_step_s"]) for p in phases),
        sum(int(floor["physics"][p]["steps"]) for p in phases),
        sum(seconds for _, seconds in harness) if complete else None,  # type: ignore[misc]
        sum(steps for steps, _ in harness) if complete else None,
    )


def _floor_row(samples: Sequence[_Sample | None], timestep: float) -> dict[str, Any] | None:
    """Medians of the samples there are: harness, floor, overhead (harness - floor), ratio, simulated time;
    the harness's own mj_step time and steps where its records carry `physics`."""
    kept = [s for s in samples if s is not None]
    if not kept:
        return None
    harness, floor, steps = (statistics.median(s[k] for s in kept) for k in range(3))
    booked = [s for s in kept if s[3] is not None]
    return {
        "n": len(kept),
        "harness_ms": _ms(harness),
        "floor_ms": _ms(floor),
        "overhead_ms": _ms(harness - floor),
        "ratio": round(harness / floor, 2) if floor > 0 else None,
        "floor_steps": steps,
        "sim_s": round(steps * timestep, 4),
        "harness_mj_step_ms": _ms(_median([s[3] for s in booked])),  # type: ignore[misc]
        "harness_steps": _median([s[4] for s in booked]),  # type: ignore[misc]
    }


# ---- rendering ----------------------------------------------------------------------------------------------


def camera_presets() -> dict[str, Any]:
    from graspsim.sensors.camera import CAMERAS

    return dict(CAMERAS)


def _timed(fn: Callable[[], Any], repeats: int) -> dict[str, Any]:
    """Spread of `repeats` calls after one untimed call (the first pays for allocations and caches)."""
    fn()
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        seconds.append(time.perf_counter() - start)
    return spread_ms(seconds)


def _offers_depth_only(camera: Any) -> bool:
    """Whether the camera's capture takes rgb=False (a depth-only capture, for depth-only policies)."""
    import inspect

    return "rgb" in inspect.signature(camera.capture).parameters


def render_row(rig: Rig, spec: Any, seed: int, repeats: int) -> dict[str, Any]:
    """Every render and sensor-model stage of one camera preset at one size, on the rig's scene as it is."""
    from graspsim.config import SensorConfig
    from graspsim.protocol.seeds import sensor_streams
    from graspsim.sensors.camera import RGBDCamera
    from graspsim.sensors.pipeline import SensorPipeline

    native = spec is rig.camera.spec
    camera = rig.camera if native else RGBDCamera(rig.scene.model, rig.scene.camera_name, spec)
    data, light, streams = rig.scene.data, rig.light, sensor_streams(seed, 0)
    ideal = camera.capture(data, light)
    # each model alone, through the sensor pipeline as an attempt runs it (whatever the config switches off)
    colour = SensorPipeline(spec, SensorConfig(sensor_model=True, depth_noise="off"))
    noise = SensorPipeline(spec, SensorConfig(sensor_model=False, depth_noise="on"))
    stages: dict[str, Callable[[], Any]] = {
        "rgb": lambda: camera.render_rgb(data),
        "depth": lambda: camera.render_depth(data),
        "rgb_depth": lambda: camera.capture(data, light),  # what the Rig renders for an RGB-D policy
        "segmentation": lambda: camera.render_segmentation(data),  # what a mask adds
        "colour_model": lambda: colour.process(ideal.rgb, ideal.depth, spec.K, streams),
        "depth_noise": lambda: noise.process(ideal.rgb, ideal.depth, spec.K, streams),
    }
    if _offers_depth_only(camera):
        stages["depth_only"] = lambda: camera.capture(data, light, rgb=False)
    row: dict[str, Any] = {"camera": rig.config.sensor.camera, "width": spec.width, "height": spec.height}
    row["mount"] = rig.mount
    row.update({stage: _timed(fn, repeats) for stage, fn in stages.items()})
    if "depth_only" not in stages:
        row["depth_only"] = None  # this camera class captures RGB with every depth image
    medians = [row[s]["median_ms"] for s in ("rgb_depth", "colour_model", "depth_noise")]
    row["capture_and_models_ms"] = round(sum(medians), 3)
    if not native:
        camera.close()
    return row


def gl_renderer() -> str | None:
    """The OpenGL renderer of the current context (llvmpipe: software; a GPU's name otherwise), if readable."""
    try:
        from OpenGL import GL

        name = GL.glGetString(GL.GL_RENDERER)
        return name.decode() if isinstance(name, bytes) else None
    except Exception:  # no PyOpenGL, or no current context: the machine section says MUJOCO_GL anyway
        return None


def measure_render(config: AttemptConfig, seed: int, repeats: int) -> dict[str, Any]:
    """Per camera preset (on its own mount, attempt (seed, 0)'s scene): native size and NETWORK_SIZE square."""
    rows, renderer = [], None
    for name, spec in camera_presets().items():
        sensor = dataclasses.replace(config.sensor, camera=name, mount=None, perturbations=())
        rig = Rig(dataclasses.replace(config, sensor=sensor))
        rig.reset(seed, 0)
        rig.prepare_capture()
        rig.camera.render_rgb(rig.scene.data)  # its GL context current: the renderer can be read
        renderer = renderer or gl_renderer()
        for size_spec in (rig.camera.spec, spec.resized(NETWORK_SIZE, NETWORK_SIZE)):
            rows.append(render_row(rig, size_spec, seed, repeats))
        rig.camera.close()
    return {"repeats": repeats, "gl_renderer": renderer, "rows": rows}


# ---- worker processes ---------------------------------------------------------------------------------------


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


def measure_throughput(request: BenchRequest, workers: int, out_dir: Path) -> dict[str, Any]:
    """`workers_attempts` attempts through run_protocol with `workers` (one: in this process, as `graspsim run`
    does; more: this process and workers - 1 spawned ones), into a fresh run directory.  `steady_attempts_per_s` is the
    rate over the run's second half, once every spawned worker has long started (this process runs attempts
    while they start up, so the first records do not say when all are running): what a long run gets."""
    from graspsim.protocol.request import RunRequest
    from graspsim.protocol.runner import run_protocol

    arrivals: list[float] = []
    start = time.perf_counter()
    run_protocol(
        RunRequest(request.config, request.policy, request.workers_attempts, request.seed),
        out_dir,
        workers=workers,
        on_record=lambda _: arrivals.append(time.perf_counter()),
    )
    wall_s = time.perf_counter() - start
    later = arrivals[len(arrivals) // 2 :]
    steady = (len(later) - 1) / (later[-1] - later[0]) if len(later) > 1 and later[-1] > later[0] else None
    return {
        "workers": workers,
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
    one = runs[0]
    for run in runs:  # each count's rate over one worker's
        for key, ratio in (("attempts_per_s", "speedup"), ("steady_attempts_per_s", "steady_speedup")):
            mine, base = run[key], one[key]
            run[ratio] = round(mine / base, 3) if mine and base else None
    return {"start": start, "throughput": runs}


# ---- the machine --------------------------------------------------------------------------------------------


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_facts() -> dict[str, Any]:
    """What the numbers were measured on (torch's version from its metadata: importing it takes seconds)."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None
    return {
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable,
        "load_average_at_start": load,  # 1, 5, 15 minutes: others' load skews every number here
        "python": platform.python_version(),
        "platform": platform.platform(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "torch": _version("torch"),
        "graspsim": _version("graspsim"),
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "gl_renderer": None,  # filled in by the render section, which holds a GL context
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


# ---- the table ----------------------------------------------------------------------------------------------


def _cell(value: Any, width: int, digits: int = 1) -> str:
    if value is None:
        return f"{'-':>{width}}"
    if isinstance(value, float):
        return f"{value:>{width}.{digits}f}"
    return f"{value!s:>{width}}"


def _machine_lines(m: dict[str, Any]) -> list[str]:
    load = " ".join(f"{x:g}" for x in m["load_average_at_start"] or [])
    return [
        f"machine: {m['cpu_model']}, {m['cpus_usable']} of {m['cpu_count']} CPUs usable, load {load} at start",
        f"  python {m['python']}, mujoco {m['mujoco']}, numpy {m['numpy']}, torch {m['torch']}, "
        f"MUJOCO_GL={m['mujoco_gl']} ({m.get('gl_renderer') or 'renderer not read'}), {m['date']}",
    ]


def _phase_lines(p: dict[str, Any]) -> list[str]:
    d = p["decomposition"]
    lines = [
        f"scene build {p['scene_build_s']:.2f} s, policy load {p['policy_load_s']:.2f} s "
        f"(CoACD runs {d['coacd_runs']}, cache hits {d['cache_hits']})",
        f"{'phase':<14}{'median ms':>10}{'p90 ms':>9}{'max ms':>9}{'n':>5}",
    ]
    for phase, s in p["phases"].items():
        lines.append(f"{phase:<14}{_cell(s['median_ms'], 10)}{_cell(s['p90_ms'], 9)}{_cell(s['max_ms'], 9)}{s['n']:>5}")
    categories = ", ".join(f"{k} {v}" for k, v in p["categories"].items())
    lines.append(f"{p['attempts']} attempts, {p['attempts_per_s']} attempts/s in one process: {categories}")
    return lines


def _floor_lines(f: dict[str, Any]) -> list[str]:
    extra = f"{'harness mj ms':>14}{'steps':>7}" if f["harness_physics"] else ""
    lines = [
        "physics floor: the same grasp on a model with only the robot, the gripper and the object (mj_step time)",
        f"{'phase':<14}{'harness ms':>11}{'floor ms':>9}{'overhead':>9}{'ratio':>7}{'sim s':>7}{'steps':>7}{extra}",
    ]
    for phase, r in f["phases"].items():
        line = (
            f"{phase:<14}{_cell(r['harness_ms'], 11)}{_cell(r['floor_ms'], 9)}{_cell(r['overhead_ms'], 9)}"
            f"{_cell(r['ratio'], 7)}{_cell(r['sim_s'], 7, 2)}{_cell(r['floor_steps'], 7, 0)}"
        )
        if f["harness_physics"]:
            line += f"{_cell(r.get('harness_mj_step_ms'), 14)}{_cell(r.get('harness_steps'), 7, 0)}"
        lines.append(line)
    note = "" if f["harness_physics"] else "; the records carry no `physics`: harness mj_step time not shown"
    lines.append(
        f"{f['replayed']} attempts replayed ({f['not_replayed']} executed no grasp) on {f['floor_rigs']} floor rigs "
        f"(built in {f['floor_build_s']:.2f} s); the floor steps {f['floor_steps_per_s']} steps/s{note}"
    )
    return lines


_RENDER_COLUMNS = (
    ("rgb", "rgb"),
    ("depth", "depth"),
    ("rgb_depth", "rgb+d"),
    ("depth_only", "d only"),
    ("segmentation", "seg"),
    ("colour_model", "colour"),
    ("depth_noise", "noise"),
)


def _render_lines(r: dict[str, Any]) -> list[str]:
    head = "".join(f"{title:>8}" for _, title in _RENDER_COLUMNS)
    lines = [
        f"render: median ms of {r['repeats']} (GL renderer {r['gl_renderer'] or 'not read'}); "
        "last column: rgb+d + colour + noise",
        f"{'camera':<11}{'size':>9}{head}{'total':>8}",
    ]
    for row in r["rows"]:
        cells = "".join(_cell((row[key] or {}).get("median_ms"), 8) for key, _ in _RENDER_COLUMNS)
        size = f"{row['width']}x{row['height']}"
        lines.append(f"{row['camera']:<11}{size:>9}{cells}{_cell(row['capture_and_models_ms'], 8)}")
    return lines


def _worker_lines(w: dict[str, Any]) -> list[str]:
    s = w["start"]

    def mb(kb: int | None) -> str:
        return "-" if kb is None else f"{kb / 1024:.0f} MB"

    lines = [
        f"one worker: start-up {s['startup_s']:.2f} s (interpreter and imports {s['interpreter_and_imports_s']:.2f}, "
        f"set-up {s['worker_setup_s']:.2f}, rig {s['rig_build_s']:.2f}, policy {s['policy_load_s']:.2f})",
        f"  resident {mb(s['rss_after_build_kb'])} built, {mb(s['rss_after_attempts_kb'])} after {s['attempts']} "
        f"attempts (peak {mb(s['peak_rss_kb'])})",
        f"{'workers':<9}{'attempts':>9}{'wall s':>8}{'per s':>8}{'steady/s':>9}{'speedup':>8}{'steady':>8}",
    ]
    for t in w["throughput"]:
        lines.append(
            f"{t['workers']:<9}{t['attempts']:>9}{_cell(t['wall_s'], 8, 2)}{_cell(t['attempts_per_s'], 8, 2)}"
            f"{_cell(t['steady_attempts_per_s'], 9, 2)}{_cell(t['speedup'], 8, 2)}{_cell(t['steady_speedup'], 8, 2)}"
        )
    return lines


def format_bench(result: dict[str, Any]) -> str:
    """The bench's dict as readable tables, one block per section measured."""
    blocks = []
    for key, lines in (
        ("machine", _machine_lines),
        ("phases", _phase_lines),
        ("floor", _floor_lines),
        ("render", _render_lines),
        ("workers", _worker_lines),
    ):
        if key in result:
            blocks.append("\n".join(lines(result[key])))
    if result.get("skipped"):
        blocks.append(f"skipped: {', '.join(result['skipped'])}")
    return "\n\n".join(blocks)


__all__ = ["SECTIONS", "BenchRequest", "format_bench", "parse_skip", "run_bench"]
