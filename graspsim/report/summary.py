"""Summaries of a run: rates with Wilson intervals, outcome counts, per-object and per-light breakdowns.

A summary is a pure function of the records and the run's identity (what run.json holds): it reads no file
and imports nothing from the protocol side, so a report can be rebuilt from any attempts.jsonl.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import statistics
from collections import Counter, defaultdict
from typing import Any

import graspsim
from graspsim.config import AttemptConfig, ScoringConfig
from graspsim.scoring import CATEGORIES

_Z95 = 1.959963984540054
POLICY_FAILURES = ("policy_error", "invalid_prediction")  # outcomes that say the policy, not the grasp, failed
_TOP_ERRORS = 5  # messages kept in summary.json; the table prints the first 3
_HEADLINE_FIELDS = ("robot", "objects", "light")  # config fields the table's first line always names


def wilson_interval(successes: int, n: int, z: float = _Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion; (0, 1) when n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def rate_with_interval(successes: int, n: int) -> dict[str, Any]:
    """attempts, successes, the rate (4 digits; None of no attempt) and its Wilson 95 % interval: how every
    summary, comparison and check states a rate."""
    lo, hi = wilson_interval(successes, n)
    return {
        "attempts": n,
        "successes": successes,
        "rate": round(successes / n, 4) if n else None,
        "ci95": [round(lo, 4), round(hi, 4)],
    }


def percent_text(value: float) -> str:
    """A fraction as the check and the comparison print it: "87.5 %"."""
    return f"{value * 100:.1f} %"


def rate_text(rate: dict[str, Any]) -> str:
    """A rate_with_interval in words: "35/40 = 87.5 % (95 % CI 73.9-94.5 %, Wilson)"."""
    lo, hi = rate["ci95"]
    return (
        f"{rate['successes']}/{rate['attempts']} = {percent_text(rate['rate'] or 0.0)} "
        f"(95 % CI {lo * 100:.1f}-{hi * 100:.1f} %, Wilson)"
    )


def _grouped(records: list[dict[str, Any]], key: str) -> dict[str, Any]:
    counts: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for rec in records:
        scenario = rec.get("scenario") or {}
        name = str(scenario.get(key, "unknown"))
        counts[name][0] += int(rec["outcome"]["success"])
        counts[name][1] += 1
    return {name: rate_with_interval(s, n) for name, (s, n) in sorted(counts.items())}


def _error_line(text: str) -> str:
    """One line that identifies an error: a traceback's last line (the exception), at most 200 characters."""
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return (lines[-1] if lines else "")[:200]


def error_messages(records: list[dict[str, Any]], top: int = _TOP_ERRORS) -> list[dict[str, Any]]:
    """The most frequent error messages of the records, most frequent first (ties in first-seen order)."""
    counts = Counter(_error_line(r["error"]) for r in records if r.get("error"))
    return [{"message": message, "count": n} for message, n in counts.most_common(top)]


def policy_failures(summary: dict[str, Any]) -> int:
    """How many attempts ended because of the policy (it raised or returned an unusable grasp)."""
    return sum(summary["outcomes"].get(category, 0) for category in POLICY_FAILURES)


def summarise(records: list[dict[str, Any]], identity: dict[str, Any], wall_s: float = 0.0) -> dict[str, Any]:
    """The summary.json of a run: identity is what run.json holds (RunRequest.identity(): protocol, policy, seed,
    attempts, config; and the machine that started the run, and any that resumed it, where recorded)."""
    n = len(records)
    successes = sum(int(r["outcome"]["success"]) for r in records)
    outcomes = Counter(r["outcome"]["category"] for r in records)
    phases: dict[str, list[float]] = defaultdict(list)
    for rec in records:
        for phase, seconds in (rec.get("timings") or {}).items():
            if isinstance(seconds, (int, float)):  # not the per-phase mj_step breakdown
                phases[phase].append(seconds)
    overall = rate_with_interval(successes, n)
    # every rule's threshold the run was scored with, defaults filled in: success's height and hold, the
    # protective stop, the limits that explain a failure as a collision, the shake
    scored = identity["config"].get("scoring", {})
    rules = {f.name: scored.get(f.name, f.default) for f in dataclasses.fields(ScoringConfig)}
    return {
        "protocol": identity["protocol"],
        "policy": identity["policy"]["spec"],
        "graspsim_version": graspsim.__version__,
        "machine": copy.deepcopy(identity.get("machine")),  # the versions and CPU that made the outcomes
        **({"resumed_on": copy.deepcopy(identity["resumed_on"])} if identity.get("resumed_on") else {}),
        "config": copy.deepcopy(identity),
        "attempts": n,
        "successes": successes,
        "success_rate": overall["rate"],
        "ci95": overall["ci95"],
        "outcomes": {c: outcomes.get(c, 0) for c in CATEGORIES},
        "rules": rules,
        "per_object": _grouped(records, "target"),
        "per_light": _grouped(records, "light"),
        "wall_s": round(wall_s, 3),
        "timings": {p: round(statistics.median(v), 5) for p, v in sorted(phases.items())},
        "errors": error_messages(records),
        **closed_loop_summary(records),
    }


def closed_loop_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Closed loop's figures (only where a record has them: an open-loop summary keeps its keys): predictions per
    attempt and the control rate achieved (predictions per simulated second of the approach's tracking part,
    before its blind way down from the floor), medians over the attempts that reached the approach; with a push,
    how far it moved the target (median, m)."""
    loops = [r["closed_loop"] for r in records if r.get("closed_loop")]
    pushes = [r["push"]["moved_m"] for r in records if r.get("push")]
    out: dict[str, Any] = {}
    if loops:
        rates = [loop["rate_hz"] for loop in loops if loop.get("rate_hz") is not None]
        out["closed_loop"] = {
            "attempts": len(loops),
            "predictions_median": statistics.median(loop["count"] for loop in loops),
            "target_moves_median": statistics.median(loop["moved_target"] for loop in loops),
            "control_rate_hz_median": round(statistics.median(rates), 3) if rates else None,
            "approach_s_median": round(statistics.median(loop["approach_s"] for loop in loops), 4),
            "tracking_s_median": round(statistics.median(loop.get("tracking_s", 0.0) for loop in loops), 4),
        }
    if pushes:
        out["push"] = {"attempts": len(pushes), "moved_m_median": round(statistics.median(pushes), 5)}
    return out


def config_differences(config: dict[str, Any]) -> list[tuple[str, Any]]:
    """(field, value) for every config field that differs from AttemptConfig's defaults, in section order; a
    field name that two sections share (settle_s) is prefixed by its section."""
    defaults = AttemptConfig().to_dict()
    names = Counter(name for section in defaults.values() for name in section)
    rows = []
    for section, fields in defaults.items():
        given = config.get(section, {})
        for name, default in fields.items():
            value = given.get(name, default)
            if _plain(value) != _plain(default):
                rows.append((f"{section}.{name}" if names[name] > 1 else name, value))
    return rows


def _plain(value: Any) -> Any:
    """Tuples and lists alike, as JSON gives them back."""
    return [_plain(v) for v in value] if isinstance(value, (list, tuple)) else value


def _shown(name: str, value: Any) -> str:
    if name == "perturbations":
        return "perturb " + ",".join(f"{label}={amount:g}" for label, amount in value)
    return f"{name} {value}"


def _header(summary: dict[str, Any]) -> list[str]:
    """What the run was: policy, the headline fields, the seed, then every field that is not the default."""
    identity = summary["config"]
    config = identity["config"]
    args = identity["policy"].get("args") or {}
    policy = summary["policy"] + (f" ({', '.join(f'{k}={v}' for k, v in args.items())})" if args else "")
    scene = config["scene"]
    first = f"policy {policy}  " + "  ".join(f"{name} {scene[name]}" for name in _HEADLINE_FIELDS)
    lines = [f"{first}  seed {identity['seed']}"]
    others = [_shown(n, v) for n, v in config_differences(config) if n not in _HEADLINE_FIELDS]
    if others:
        lines.append("not default: " + "  ".join(others))
    return lines


def format_table(summary: dict[str, Any]) -> str:
    """The result table `graspsim run` prints; the most frequent error messages close it."""
    lines = _header(summary)
    if summary.get("feed"):
        lines.append(f"fed: {summary['feed']['summary']}")
    lines += [f"policy check: {note}" for note in summary.get("policy_check") or ()]
    rate = summary["success_rate"]
    lo, hi = summary["ci95"]
    lines.append(
        f"success {summary['successes']}/{summary['attempts']} = "
        f"{(rate or 0) * 100:.1f} %  (95 % CI {lo * 100:.1f}-{hi * 100:.1f} %)"
    )
    lines.append("")
    lines.append(f"{'outcome':<20}{'count':>7}")
    for cat, count in summary["outcomes"].items():
        if count:
            lines.append(f"{cat:<20}{count:>7}")
    lines.append("")
    lines.append(f"{'object':<28}{'n':>5}{'success':>9}{'rate':>8}   95 % CI")
    for name, row in summary["per_object"].items():
        lo, hi = row["ci95"]
        lines.append(
            f"{name:<28}{row['attempts']:>5}{row['successes']:>9}{(row['rate'] or 0) * 100:>7.1f}%"
            f"   {lo * 100:.0f}-{hi * 100:.0f} %"
        )
    t = summary["timings"]
    if t:
        lines.append("")
        lines.append("median seconds per attempt: " + ", ".join(f"{k} {v:.3f}" for k, v in t.items()))
    errors = summary.get("errors") or []
    if errors:
        lines.append("")
        lines.append("most frequent errors:")
        lines += [f"{row['count']:>5} x {row['message']}" for row in errors[:3]]
    lines.append(f"wall time {summary['wall_s']:.1f} s")
    return "\n".join(lines)
