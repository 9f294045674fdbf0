"""`graspsim bench`'s physics floor: each attempt's grasp executed again on a Rig compiled with only its target
object, placed and drawn as the attempt had it; the floor of a phase is the wall time inside mj_step there."""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspsim.config import AttemptConfig
from graspsim.control.trace import PhaseTimer
from graspsim.grasp import GraspPose
from graspsim.protocol.rig import Rig
from graspsim.scene.scene import Scene
from graspsim.scene.tabletop import object_name
from graspsim.scene.target_rule import DEFAULT_TARGET_RULE
from graspsim.studies.bench_phases import booked_physics, execution_phases, median_or_none, ms, phase_seconds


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


@dataclass(frozen=True)
class FloorSample:
    """One attempt's seconds and steps summed over some phases: the harness's wall seconds, the floor's seconds
    inside mj_step and its steps, and the harness's own mj_step seconds and steps (None where its record does
    not carry them for every one of the phases)."""

    harness_s: float
    floor_s: float
    floor_steps: int
    harness_mj_step_s: float | None
    harness_steps: int | None


def _sample(record: dict[str, Any], floor: dict[str, Any], phases: Sequence[str]) -> FloorSample | None:
    """One attempt's seconds and steps summed over `phases`; None where either side did not run one of them."""
    wall, booked = phase_seconds(record["timings"]), booked_physics(record)
    if not all(p in wall and p in floor["physics"] for p in phases):
        return None
    harness = [booked[p] for p in phases if p in booked and booked[p][1] is not None]
    complete = len(harness) == len(phases)
    return FloorSample(
        sum(wall[p] for p in phases),
        sum(float(floor["physics"][p]["mj_step_s"]) for p in phases),
        sum(int(floor["physics"][p]["steps"]) for p in phases),
        sum(seconds for _, seconds in harness) if complete else None,
        sum(steps for steps, _ in harness) if complete else None,
    )


def _floor_row(samples: Sequence[FloorSample | None], timestep: float) -> dict[str, Any] | None:
    """Medians of the samples there are: harness, floor, overhead (harness - floor), ratio, simulated time;
    the harness's own mj_step time and steps where its records carry `physics`."""
    kept = [s for s in samples if s is not None]
    if not kept:
        return None
    harness = statistics.median(s.harness_s for s in kept)
    floor = statistics.median(s.floor_s for s in kept)
    steps = statistics.median(s.floor_steps for s in kept)
    booked_s = [s.harness_mj_step_s for s in kept if s.harness_mj_step_s is not None]
    booked_steps = [s.harness_steps for s in kept if s.harness_steps is not None]
    return {
        "n": len(kept),
        "harness_ms": ms(harness),
        "floor_ms": ms(floor),
        "overhead_ms": ms(harness - floor),
        "ratio": round(harness / floor, 2) if floor > 0 else None,
        "floor_steps": steps,
        "sim_s": round(steps * timestep, 4),
        "harness_mj_step_ms": ms(median_or_none(booked_s)),
        "harness_steps": median_or_none(booked_steps),
    }


__all__ = ["FloorSample", "PhysicsFloor", "copy_drawn_physics", "summarise_floor"]
