"""Judging an attempt: success and exactly one outcome category (DESIGN.md section 3)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from graspsim.config import ScoringConfig
from graspsim.control.execute import Trace

CATEGORIES = (
    "success",
    "missed",
    "slipped",
    "collision",
    "wrong_object",
    "unreachable",
    "invalid_prediction",
    "policy_error",
    "sim_unstable",
    "error",
)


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


def _measurements(trace: Trace) -> dict[str, Any]:
    def r(x: float) -> float | None:
        return None if x != x else round(float(x), 5)  # NaN -> null in JSON

    return {
        "phase_reached": trace.phase_reached,
        "lift_height_m": r(trace.final_rise_m),
        "max_rise_m": r(trace.max_rise_m),
        "hold_s": r(trace.held_s),
        "grip_width_m": r(trace.close_opening_m),
        "contacts_at_close": list(trace.close_contacts),
        "table_force_n": r(trace.table_force_n),
        "target_push_m": r(trace.target_push_m),
        "target_force_n": r(trace.target_force_n),
        "sim_time_s": r(trace.sim_time_s),
        "ik_failure": trace.ik_failure,
        "unstable": trace.unstable,
        "lifted_others": list(trace.lifted_others),
    }


def judge(trace: Trace, rules: ScoringConfig) -> Outcome:
    """One category, checked in order: a broken rule outranks what happened after it."""
    meas = _measurements(trace)
    if not trace.reached:
        return Outcome(False, "unreachable", meas)
    if trace.unstable is not None:
        return Outcome(False, "sim_unstable", meas)
    struck = trace.table_force_n > rules.table_force_limit_n or trace.target_force_n > rules.strike_force_limit_n
    if struck or trace.target_push_m > rules.push_limit_m:
        return Outcome(False, "collision", meas)
    held = trace.hold_samples > 0 and trace.hold_ok_samples == trace.hold_samples
    if held and trace.final_rise_m >= rules.lift_height_m:
        return Outcome(True, "success", meas)
    if trace.lifted_others:
        return Outcome(False, "wrong_object", meas)
    if trace.max_rise_m >= rules.lifted_min_m or any(trace.close_contacts):
        return Outcome(False, "slipped", meas)
    return Outcome(False, "missed", meas)
