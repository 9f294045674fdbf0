"""`graspsim bench`'s phase times: each record's `timings` spread per phase (median, p90), and the statistics
every section uses."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any

import numpy as np

NOT_EXECUTION = ("reset", "observe_pose", "render", "policy", "total")  # timings keys before the executor runs


def ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(1000.0 * seconds, 3)


def spread_ms(values: Sequence[float]) -> dict[str, Any]:
    """n, median, p90 and max of seconds, in ms (None where there are no values)."""
    if not values:
        return {"n": 0, "median_ms": None, "p90_ms": None, "max_ms": None}
    return {
        "n": len(values),
        "median_ms": ms(statistics.median(values)),
        "p90_ms": ms(float(np.percentile(values, 90))),
        "max_ms": ms(max(values)),
    }


def median_or_none(values: Sequence[float]) -> float | None:
    return statistics.median(values) if values else None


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


__all__ = [
    "NOT_EXECUTION",
    "booked_physics",
    "execution_phases",
    "median_or_none",
    "ms",
    "phase_seconds",
    "spread_ms",
    "summarise_phases",
]
