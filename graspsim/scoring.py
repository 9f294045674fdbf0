"""Judging an attempt: success and exactly one outcome category (DESIGN.md section 3).

The execution's phases only measure (graspsim.control.trace.Trace); every rule that turns measurements into a
verdict lives here: which hold samples count as held, how long the target was held, which other objects
were lifted, whether the plain lift and the shake held, and the order of the categories: the protective stop
first, then the lift and hold alone for success, and the touch rules only to explain a failure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from graspsim.config import ScoringConfig
from graspsim.control.trace import Trace
from graspsim.records import CATEGORIES  # the outcome taxonomy: part of the record's format


@dataclass(frozen=True)
class Outcome:
    success: bool
    category: str
    measurements: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.category not in CATEGORIES:
            raise ValueError(f"unknown outcome category {self.category!r}")
        if self.success != (self.category == "success"):
            raise ValueError("success must be True exactly when the category is 'success'")

    def to_dict(self) -> dict[str, Any]:
        return {"success": self.success, "category": self.category, "measurements": self.measurements}


def hold_verdicts(trace: Trace, rules: ScoringConfig) -> list[bool]:
    """Per hold sample: the target at lift height with both jaws touching it."""
    return [
        rise >= rules.lift_height_m and left and right
        for rise, (left, right) in zip(trace.hold_rise_m, trace.hold_contacts, strict=True)
    ]


def held_throughout(trace: Trace, rules: ScoringConfig) -> bool:
    """Every hold sample held, over a hold at least as long as the rule's (half a sample of rounding allowed),
    so a shortened hold phase cannot pass for a full one."""
    verdicts = hold_verdicts(trace, rules)
    long_enough = len(verdicts) * trace.hold_dt_s >= rules.hold_s - trace.hold_dt_s / 2
    return bool(verdicts) and long_enough and all(verdicts)


def held_seconds(trace: Trace, rules: ScoringConfig) -> float:
    """Time held, counted from the hold's start until the first sample that is not held."""
    held = 0.0
    for ok in hold_verdicts(trace, rules):
        if not ok:
            break
        held += trace.hold_dt_s
    return held


def lifted_others(trace: Trace, rules: ScoringConfig) -> list[str]:
    """Objects other than the target that were up at lift height when the hold ended."""
    return [object_id for object_id, rise in trace.others_rise_m.items() if rise >= rules.lift_height_m]


def lift_held(trace: Trace, rules: ScoringConfig) -> bool | None:
    """The plain lift's verdict: at the lift's end the target at lift height with both jaws on it (None: the
    lift was not reached).  With a shake after it, this is the figure to set beside the shaken success."""
    if trace.lift_end_rise_m is None:
        return None
    return trace.lift_end_rise_m >= rules.lift_height_m and all(trace.lift_end_contacts)


def shake_held(trace: Trace, rules: ScoringConfig) -> bool | None:
    """Whether the target stayed at lift height in both jaws at every sample of the shake (None: no shake)."""
    if trace.shake_hz is None:
        return None
    samples = zip(trace.shake_rise_m, trace.shake_contacts, strict=True)
    return bool(trace.shake_rise_m) and all(rise >= rules.lift_height_m and all(jaws) for rise, jaws in samples)


def struck_or_pushed(trace: Trace, rules: ScoringConfig) -> bool:
    """Before the jaws closed, the robot pressed on the desk or the target, or pushed the target away: the
    explanation of a failed attempt, never a reason to fail a held one."""
    struck = trace.table_force_n > rules.table_force_limit_n or trace.target_force_n > rules.strike_force_limit_n
    return struck or trace.target_push_m > rules.push_limit_m


def _measurements(trace: Trace, rules: ScoringConfig) -> dict[str, Any]:
    def r(x: float | None) -> float | None:
        return None if x is None or x != x else round(float(x), 5)  # NaN -> null in JSON

    return {
        "phase_reached": trace.phase_reached,
        "lift_height_m": r(trace.final_rise_m),
        "max_rise_m": r(trace.max_rise_m),
        "hold_s": r(held_seconds(trace, rules)),
        "lift_held": lift_held(trace, rules),
        "shake_held": shake_held(trace, rules),
        "shake_hz": r(trace.shake_hz),
        "shake_peak_joint_speed_rad_s": r(trace.shake_peak_joint_speed_rad_s),
        "preshape_opening_m": r(trace.preshape_opening_m),
        "grip_width_m": r(trace.close_opening_m),
        "contacts_at_close": list(trace.close_contacts),
        "table_force_n": r(trace.table_force_n),
        "target_push_m": r(trace.target_push_m),
        "target_force_n": r(trace.target_force_n),
        "robot_force_n": r(trace.robot_force_n),
        "stop_force_n": r(trace.stop_force_n),
        "stop_touched": trace.stop_touched,
        "stop_phase": trace.stop_phase,
        "sim_time_s": r(trace.sim_time_s),
        "ik_failure": trace.ik_failure,
        "unstable": trace.unstable,
        "lifted_others": lifted_others(trace, rules),
    }


def judge(trace: Trace, rules: ScoringConfig) -> Outcome:
    """One category, checked in order: a broken rule outranks what happened after it.

    The protective stop (the physics halted the arm) is a collision.  Below it the physics decides: success is
    the lift and the hold alone (every sample of a hold of rules.hold_s at lift height with both jaws on the
    target, and the target still up at the end), whatever the gripper touched or pushed on the way.  Only a
    failed attempt is explained by those touches: a strike on the target or the desk, or a push, before the
    jaws closed makes it a collision."""
    meas = _measurements(trace, rules)
    if not trace.reached:
        return Outcome(False, "unreachable", meas)
    if trace.unstable is not None:
        return Outcome(False, "sim_unstable", meas)
    if trace.stopped:
        return Outcome(False, "collision", meas)
    if held_throughout(trace, rules) and trace.final_rise_m >= rules.lift_height_m:
        return Outcome(True, "success", meas)
    if struck_or_pushed(trace, rules):
        return Outcome(False, "collision", meas)
    if meas["lifted_others"]:
        return Outcome(False, "wrong_object", meas)
    if trace.max_rise_m >= rules.lifted_min_m or any(trace.close_contacts):
        return Outcome(False, "slipped", meas)
    return Outcome(False, "missed", meas)
