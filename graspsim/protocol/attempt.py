"""One attempt: a pure function of (rig config, policy, seed, index) that always returns a record.

The record (README "What a run prints and writes"): `index`, `seed`, `prediction`, `pose`, `error`,
`scenario`, `outcome` (success, category, measurements) and `timings` (seconds per phase).  Whatever goes
wrong (the policy raises, predicts nonsense, the arm cannot reach, the physics blows up, a bug) becomes the
record's outcome category; run_attempt itself does not raise.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspsim.control.execute import ClosedLoopCalls, PhaseHook, StepHook
from graspsim.control.trace import PhaseTimer, Trace
from graspsim.errors import InvalidPredictionError
from graspsim.grasp import GraspPrediction, coerce_prediction, to_world
from graspsim.policy import policy_needs
from graspsim.protocol.rig import Rig
from graspsim.protocol.seeds import attempt_rng, sensor_rng
from graspsim.records import AttemptRecord, Record
from graspsim.scoring import Outcome, judge
from graspsim.time_limit import PolicyTimeout, call_with_time_limit
from graspsim.world import DESK_TOP_Z


@dataclass
class WallSeconds:
    """The wall seconds an attempt measures beside its record, until `timings` is made of them: inside mj_step
    per phase (the record's `physics` has the steps) and, in closed loop, each re-render's and re-prediction's."""

    mj_step: dict[str, float] = field(default_factory=dict)
    replans: list[tuple[float, float]] | None = None


def run_attempt(
    rig: Rig,
    policy: Any,
    seed: int,
    index: int,
    hook: PhaseHook | None = None,
    needs: frozenset[str] | None = None,
    step_hook: StepHook | None = None,
) -> Record:
    """Attempt `index` of `seed` with `policy` on `rig`, as the journal's object (record_attempt's to_dict)."""
    return record_attempt(rig, policy, seed, index, hook, needs, step_hook).to_dict()


def record_attempt(
    rig: Rig,
    policy: Any,
    seed: int,
    index: int,
    hook: PhaseHook | None = None,
    needs: frozenset[str] | None = None,
    step_hook: StepHook | None = None,
) -> AttemptRecord:
    """Attempt `index` of `seed` with `policy` on `rig`; hook(name) is called at "before" and every phase's hook.

    needs: the observation extras to provide (default: what the policy declares, policy_needs).  step_hook: called
    after every physics step of the arm's moves (a video's frames); it must only read."""
    needs = policy_needs(policy) if needs is None else needs
    timer, seconds = PhaseTimer(), WallSeconds()
    record = AttemptRecord(index, seed)
    report_stage("reset", index)
    try:
        outcome = _attempt(rig, policy, (hook, step_hook), needs, timer, record, seconds)
    except Exception as exc:
        record.physics_first = record.scenario is None  # raised before the scenario was described
        record.error = _memory_note(exc) + traceback.format_exc()
        outcome = Outcome(False, "error")
    report_stage("idle")
    record.outcome = outcome.to_dict()
    timings: dict[str, Any] = timer.stop()
    timings["total"] = round(sum(timings.values()), 5)
    # wall seconds inside mj_step per phase, beside the phases' own (record.physics has the steps)
    timings["mj_step"] = {phase: round(wall, 6) for phase, wall in seconds.mj_step.items()}
    if seconds.replans is not None:  # closed loop: each re-render's and re-prediction's wall seconds, in order
        timings["replans"] = {
            "render_s": [round(r, 6) for r, _ in seconds.replans],
            "predict_s": [round(p, 6) for _, p in seconds.replans],
        }
    record.timings = timings
    return record
def _attempt(
    rig: Rig,
    policy: Any,
    hooks: tuple[PhaseHook | None, StepHook | None],
    needs: frozenset[str],
    timer: PhaseTimer,
    record: AttemptRecord,
    seconds: WallSeconds,
) -> Outcome:
    hook, step_hook = hooks
    timer.start("reset")
    placement = rig.reset(record.seed, record.index)
    record.scenario = rig.describe(placement)
    report_stage("scenario", record.scenario)
    book_physics(record, seconds, "reset", *rig.scene.settle_physics)
    unstable = rig.scene.unstable_reason()
    if unstable is not None:  # the layout's settling blew up: this attempt's outcome, not a crash
        record.error = f"settling: {unstable}"
        return Outcome(False, "sim_unstable")
    if hook:
        hook("before")
    if rig.mount == "wrist":
        timer.start("observe_pose")
        rig.prepare_capture(step_hook)
    report_stage("render")
    timer.start("render")
    obs = rig.capture_attempt(needs)
    timer.start("policy")
    limit_s = rig.config.execution.policy_timeout_s
    try:
        raw = _predict(policy, obs, limit_s)
    except PolicyTimeout:  # a hung policy is this attempt's outcome; the run goes on with the next one
        record.error = f"policy.predict took longer than {limit_s:g} s"
        return Outcome(False, "policy_error", {"policy_timeout_s": limit_s})
    except Exception as exc:  # the policy's own failure is this attempt's outcome
        record.error = f"{_memory_note(exc)}{type(exc).__name__}: {exc}"
        return Outcome(False, "policy_error")
    try:
        prediction = coerce_prediction(raw)
        record.prediction = jsonable(prediction.to_dict())
        pose = to_world(prediction, obs, rig.config.execution, DESK_TOP_Z)
    except InvalidPredictionError as exc:
        record.error = str(exc)
        return Outcome(False, "invalid_prediction")
    record.pose = pose.to_dict()
    family = rig.requested_class(needs)
    if family is not None and rig.scene.retarget_to_class_under(family, np.asarray(pose.position)):
        record.scenario["target"] = rig.scene.target.id  # the object of the class it went for
    trace = _execute(rig, policy, pose, timer, hooks, needs)
    for phase, (steps, wall) in trace.physics.items():
        book_physics(record, seconds, phase, steps, wall)
    note_closed_loop(record, seconds, trace, obs)
    return judge(trace, rig.config.scoring)


def _execute(
    rig: Rig,
    policy: Any,
    pose: Any,
    timer: PhaseTimer,
    hooks: tuple[PhaseHook | None, StepHook | None],
    needs: frozenset[str],
) -> Trace:
    """The executor's run; in closed loop with the re-render and the re-prediction handed to its approach."""
    hook, step_hook = hooks
    if rig.config.execution.mode != "closed-loop":
        return rig.executor.execute(pose, timer, hook, step_hook=step_hook, push=rig.push)
    limit_s = rig.config.execution.policy_timeout_s

    def predict_world(obs: Any) -> list[tuple[Any, dict[str, Any]]]:
        """Every grasp the policy returned, best first, in the world with its record: the best must be valid
        (else the re-prediction is refused, as in open loop); a later candidate that is not is left out."""
        try:
            raw = _predict(policy, obs, limit_s)
        except PolicyTimeout:
            raise RuntimeError(f"policy.predict took longer than {limit_s:g} s") from None
        def placed(prediction: GraspPrediction) -> tuple[Any, dict[str, Any]]:
            return to_world(prediction, obs, rig.config.execution, DESK_TOP_Z), jsonable(prediction.to_dict())

        candidates = [placed(coerce_prediction(raw))]
        for other in list(raw)[1:] if isinstance(raw, (list, tuple)) else []:
            if not isinstance(other, GraspPrediction):  # not a grasp at all: left out, as an invalid one is
                continue
            try:
                candidates.append(placed(other))
            except InvalidPredictionError:
                continue
        return candidates

    loop = ClosedLoopCalls(observe=lambda k: rig.recapture(k, needs), predict_world=predict_world)
    return rig.executor.execute(pose, timer, hook, step_hook=step_hook, push=rig.push, closed_loop=loop)


def note_closed_loop(record: AttemptRecord, seconds: WallSeconds, trace: Trace, first: Any) -> None:
    """The closed loop's predictions and the push into the record, only where they happened (an open-loop record
    without a push keeps exactly its keys); their wall seconds go to `seconds`, for `timings`.  Each re-predicted
    grasp also gets `first_view_px`, where it lies in the first observation's image, so `graspsim show` can mark
    it on the policy's view without a camera."""
    if trace.push is not None:
        record.push = trace.push
    if trace.predictions is None:
        return
    for entry in trace.predictions:
        if entry.get("position") is not None:
            u, v, _ = first.project(np.asarray(entry["position"], dtype=float))[0]
            entry["first_view_px"] = [round(float(u), 2), round(float(v), 2)]
    approach_s, tracking_s = trace.approach_s or 0.0, trace.tracking_s or 0.0
    record.closed_loop = {
        "predictions": trace.predictions,
        "count": len(trace.predictions),
        "moved_target": sum(1 for p in trace.predictions if p.get("verdict") in ("accepted", "confirmed")),
        "approach_s": round(approach_s, 6),
        "tracking_s": round(tracking_s, 6),
        "rate_hz": round(len(trace.predictions) / tracking_s, 4) if tracking_s > 0 else None,
        "final_target": trace.final_target,
    }
    seconds.replans = trace.replan_wall_s


def _predict(policy: Any, obs: Any, limit_s: float) -> Any:
    """policy.predict(obs) under its time limit, reported as the "policy" stage (a pool worker that dies in it
    died of the policy).  A policy's sys.exit() is its failure, not the end of the run: a SystemExit raised in a
    pool worker would otherwise come back to the main process as the task's exception and end it."""
    report_stage("policy")
    try:
        return call_with_time_limit(policy.predict, obs, limit_s)
    except SystemExit as exc:
        raise RuntimeError(f"the policy called sys.exit({exc.code!r})") from None
    finally:
        report_stage("execute")


# ---- where an attempt is, for a pool worker's parent ---------------------------------------------------------

StageHook = Callable[[str, Any], None]
_stage_hook: list[StageHook] = []  # at most one: set in a pool worker (graspsim.protocol.backends)


def watch_stages(hook: StageHook | None) -> None:
    """Have run_attempt report each stage it enters: hook("reset", index), ("scenario", the record's scenario),
    ("render" | "policy" | "execute", None), ("idle", None) once the record is made; ("setup", index) comes from
    a caller building a Rig or a policy.  A pool worker writes them where its parent reads them, so an attempt
    whose process dies can still be named, placed and blamed on the stage it died in."""
    _stage_hook[:] = [hook] if hook is not None else []


def report_stage(stage: str, detail: Any = None) -> None:
    """Tell the stage hook (if any) that the attempt has entered `stage`; nothing elsewhere."""
    for hook in _stage_hook:
        hook(stage, detail)


def _memory_note(exc: BaseException) -> str:
    """"out of memory (limit N MB): " for an allocation that failed under an address-space limit (a pool
    worker's worker_memory_mb: MemoryError, or torch's and MuJoCo's own words for it), else ""."""
    if not (isinstance(exc, MemoryError) or "allocate memory" in str(exc)):
        return ""
    try:
        import resource  # POSIX only
    except ImportError:
        return ""
    limit = resource.getrlimit(resource.RLIMIT_AS)[0]
    return "" if limit == resource.RLIM_INFINITY else f"out of memory (limit {limit >> 20} MB): "


def lost_record(
    seed: int, index: int, category: str, error: str, scenario: Any, seconds: float, measurements: dict[str, Any]
) -> Record:
    """The record of an attempt whose process died before it could make one (graspsim.protocol.backends): the
    keys and shape of run_attempt's record for an attempt that raised, with what the parent knows."""
    return AttemptRecord(
        index,
        seed,
        error=error,
        scenario=scenario,
        outcome=Outcome(False, category, measurements).to_dict(),
        timings={"total": round(seconds, 5), "mj_step": {}},
    ).to_dict()


def book_physics(record: AttemptRecord, seconds: WallSeconds, phase: str, steps: int, wall_s: float) -> None:
    """A phase's physics steps into the record (`physics`: {phase: steps}, a pure function of the attempt, like
    the rest of the record) and the wall seconds inside mj_step aside, for `timings["mj_step"]`."""
    record.physics[phase] = int(steps)
    seconds.mj_step[phase] = float(wall_s)


def jsonable(obj: Any) -> Any:
    """Numpy scalars to Python numbers, non-finite floats to None: a record always serialises."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


__all__ = [
    "attempt_rng",
    "WallSeconds",
    "jsonable",
    "lost_record",
    "record_attempt",
    "report_stage",
    "run_attempt",
    "sensor_rng",
    "watch_stages",
]
