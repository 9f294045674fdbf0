"""The decision of `graspsim check`: does a candidate run's policy still grasp as well as its baseline says,
and the explanation the command prints and the pytest plugin fails a test with.

The decision, and why these tests:

- **Paired**, where the baseline ran the same protocol (equal sha256) and holds the candidate's attempt indices:
  attempt i of both saw the same scene (DESIGN.md section 5), so only the discordant attempts carry evidence.
  The one-sided exact McNemar test (graspsim.report.pairing, shared with `graspsim compare`): b attempts
  succeeded only in the baseline, c only in the candidate, p = P(X >= b) for X ~ Binomial(b + c, 1/2).  On the
  same machine an unchanged policy repeats every outcome bit for bit, so b = c = 0 and p = 1: a pass cannot turn
  into a fail by chance.
- **Unpaired** otherwise (another protocol, or indices the baseline lacks): the one-sided exact binomial test of
  the candidate's successes against the baseline's rate taken as known, p = P(X <= k), X ~ Binomial(n, rate).
- It passes iff the candidate's rate is at least `min_rate` and p >= alpha (not significantly below).
"""

from __future__ import annotations

import dataclasses
import shlex
from pathlib import Path
from typing import Any

from scipy import stats

from graspsim.policy import PolicyRef
from graspsim.provenance import machine, machine_differences
from graspsim.report.pairing import mcnemar_exact_worse, outcomes_by_index, pair_outcomes
from graspsim.report.summary import percent_text, rate_text, rate_with_interval
from graspsim.studies.check_baseline import Baseline, Record, attempt_row, differences_text, protocol_differences

DEFAULT_ALPHA = 0.05
PAIRED_TEST = "one-sided exact McNemar test (binomial test of the discordant attempts at p = 1/2)"
UNPAIRED_TEST = "one-sided exact binomial test against the baseline's rate"
MACHINE_CAVEAT = "(outcomes may flip across machines: a flip may be the machine's, not the policy's)"
# the share of attempts that end in another category when only the floating-point path changes: at most 1 of 200
# in every comparison measured (another CPU's kernels imitated for torch, numpy and OpenBLAS, libm, or all three;
# the Xeon that made tests/baselines against an EPYC; MuJoCo 4.2.0 against 4.0.1): experiments/results/fp-paths
CROSS_MACHINE_FLIP_RATE = 1 / 200
_SHOWN_FLIPS = 20  # flipped attempts listed in the explanation; the rest are counted


@dataclasses.dataclass(frozen=True)
class Regression:
    """An attempt that succeeded in the baseline and failed in the candidate (a flip of
    graspsim.report.pairing), with the command that replays it."""

    index: int
    object: str
    category: str  # the candidate's failure
    replay: str  # the command that re-runs it


@dataclasses.dataclass(frozen=True)
class CheckResult:
    """The check's verdict and everything its explanation says."""

    passed: bool
    reasons: tuple[str, ...]  # why it failed (empty when it passed)
    candidate: dict[str, Any]  # label, attempts, successes, rate, ci95
    baseline: dict[str, Any]  # the same over the attempts compared, plus path
    test: str
    paired: bool
    p_value: float
    alpha: float
    min_rate: float
    discordant: tuple[int, int]  # (succeeded only in the baseline, only in the candidate); paired only
    flips: tuple[Regression, ...]
    notes: tuple[str, ...]  # what the reader should know (not paired and why, the machines differ)
    identical: int | None = None  # paired: attempts whose whole outcome equals the baseline's
    same_category: int | None = None  # paired: attempts that ended in the baseline's category
    records: tuple[Record, ...] = dataclasses.field(default=(), repr=False, compare=False)

    @property
    def exit_code(self) -> int:
        return 0 if self.passed else 1

    def explanation(self) -> str:
        return format_result(self)

    def to_json(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data.pop("records")
        return data


def _paired_indices(
    baseline: Baseline, protocol: dict[str, Any], records: list[Record]
) -> tuple[list[int], str | None]:
    """The indices to pair on, or none and the reason the runs are not paired."""
    if protocol.get("sha256") != baseline.sha256:
        differences = protocol_differences(baseline.data["run"].get("protocol") or {}, protocol)
        if differences:
            made, here = baseline.sha256[:12], str(protocol.get("sha256"))[:12]
            return [], f"protocol sha256 {made}... in the baseline, {here}... here: {differences_text(differences)}"
    rows = baseline.rows
    indices = [int(r["index"]) for r in records]
    lacking = [i for i in indices if i not in rows]
    if lacking:
        return [], f"the baseline lacks attempts {lacking[0]}-{lacking[-1]} of this run ({len(rows)} held)"
    return indices, None


def _binomial_below(successes: int, n: int, rate: float) -> float:
    """The unpaired p-value: P(X <= successes), X ~ Binomial(n, rate); 1.0 with no attempt or a zero rate."""
    if n == 0 or rate <= 0.0:
        return 1.0
    return float(stats.binomtest(successes, n, min(rate, 1.0), "less").pvalue)


def replay_command(baseline_path: Path, index: int, policy: PolicyRef, baseline_policy: PolicyRef) -> str:
    """`graspsim replay BASELINE --index I`, with the candidate's --policy where it is not the baseline's."""
    words = ["graspsim", "replay", str(baseline_path), "--index", str(index)]
    if policy != baseline_policy:
        words += ["--policy", policy.spec, *(f"--policy-arg={k}={v}" for k, v in policy.args)]
    return shlex.join(words)


@dataclasses.dataclass(frozen=True)
class _Paired:
    """What the paired test reads off the attempts both runs hold (or nothing, unpaired)."""

    lost: tuple[Regression, ...] = ()
    gained: int = 0
    base_rate: dict[str, Any] = dataclasses.field(default_factory=dict)
    identical: int | None = None
    same_category: int | None = None


def _pair_with_baseline(baseline: Baseline, request: Any, records: list[Record], indices: list[int]) -> _Paired:
    """The baseline's rows against the candidate's records on `indices`: the flips both ways, the baseline's rate
    over them, and how many outcomes repeat whole or in category."""
    rows = baseline.rows
    pairing = pair_outcomes(baseline.outcomes, outcomes_by_index(records), indices)
    table = pairing.table
    by_index = {int(r["index"]): r for r in records}
    policies = request.policy, baseline.policy
    lost = tuple(
        Regression(f.index, f.target, f.category_b, replay_command(baseline.path, f.index, *policies))
        for f in pairing.lost
    )
    return _Paired(
        lost=lost,
        gained=table.only_b,
        base_rate=rate_with_interval(table.a_successes, table.n),
        identical=sum(attempt_row(by_index[i])["outcome_sha256"] == rows[i].get("outcome_sha256") for i in indices),
        same_category=pairing.same_category,
    )


def decide(
    baseline: Baseline,
    request: Any,
    records: list[Record],
    min_rate: float = 0.0,
    alpha: float = DEFAULT_ALPHA,
    here: dict[str, Any] | None = None,
) -> CheckResult:
    """The verdict on a candidate run's records against a baseline (see the module's docstring).  `here`: the
    machine the candidate's attempts were made on (its summary's `machine`; default this one), whose differences
    from the baseline's are one note."""
    protocol = request.protocol if isinstance(request.protocol, dict) else {}
    indices, unpaired_reason = _paired_indices(baseline, protocol, records)
    paired = bool(indices)
    successes = sum(bool(r["outcome"]["success"]) for r in records)
    candidate = {"label": _label(request.policy), **rate_with_interval(successes, len(records))}
    if paired:
        found = _pair_with_baseline(baseline, request, records, indices)
        p = mcnemar_exact_worse(len(found.lost), found.gained)
    else:
        found = _Paired(base_rate=rate_with_interval(int(baseline.data["successes"]), len(baseline.rows)))
        p = _binomial_below(successes, len(records), found.base_rate["rate"] or 0.0)
    reasons = _reasons(candidate, min_rate, p, alpha)
    notes = [f"not paired: {unpaired_reason}"] if unpaired_reason else []
    differences = machine_differences(baseline.data["machine"], here or machine(), now="in the candidate")
    if differences:
        notes.append(f"machine: {'; '.join(differences)} {MACHINE_CAVEAT}")
        notes.append(_expected_flips(len(indices) if paired else len(records)))
    return CheckResult(
        passed=not reasons,
        reasons=tuple(reasons),
        candidate=candidate,
        baseline={"label": _label(baseline.policy), "path": str(baseline.path), **found.base_rate},
        test=PAIRED_TEST if paired else UNPAIRED_TEST,
        paired=paired,
        p_value=p,
        alpha=alpha,
        min_rate=min_rate,
        discordant=(len(found.lost), found.gained),
        flips=found.lost,
        notes=tuple(notes),
        identical=found.identical,
        same_category=found.same_category,
        records=tuple(records),
    )


def _expected_flips(attempts: int) -> str:
    """What another machine alone does to this many attempts, so a flip or two is read as the machine's."""
    return (
        f"the machine alone: up to 1 attempt in {round(1 / CROSS_MACHINE_FLIP_RATE)} ends in another category "
        f"across CPUs and library builds (docs/ci.md), about {attempts * CROSS_MACHINE_FLIP_RATE:.1f} of these "
        f"{attempts}"
    )


def _label(policy: PolicyRef) -> str:
    args = " ".join(f"{k}={v}" for k, v in policy.args)
    return policy.spec + (f" ({args})" if args else "")


def _reasons(candidate: dict[str, Any], min_rate: float, p: float, alpha: float) -> list[str]:
    reasons = []
    rate = candidate["rate"] or 0.0
    if rate < min_rate:
        reasons.append(f"the success rate {percent_text(rate)} is below --min-rate {percent_text(min_rate)}")
    if p < alpha:
        reasons.append(f"significantly below the baseline: p = {p:.3g} < alpha {alpha:g}")
    return reasons


# ---- the explanation ------------------------------------------------------------------------------------------------


def _test_line(result: CheckResult) -> str:
    base, cand = result.discordant
    verdict = "significantly worse" if result.p_value < result.alpha else "not significantly worse"
    if result.paired:
        same = (
            f"; {result.same_category} of {result.baseline['attempts']} in the baseline's category, "
            f"{result.identical} of {result.baseline['attempts']} outcomes bit-identical to the baseline's"
        )
        return (
            f"test: {result.test}: {base} attempts succeeded only in the baseline, {cand} only in the candidate; "
            f"p = {result.p_value:.3g} ({verdict} at alpha {result.alpha:g}){same}"
        )
    return f"test: {result.test}: p = {result.p_value:.3g} ({verdict} at alpha {result.alpha:g})"


def format_result(result: CheckResult) -> str:
    """What `graspsim check` prints and the pytest plugin fails a test with: the verdict and why, both rates
    with Wilson intervals, the test and its p-value, the flipped attempts with a replay command each."""
    head = "PASS" if result.passed else "FAIL: " + "; ".join(result.reasons)
    compared = "the same attempts" if result.paired else "its own attempts"
    lines = [
        f"graspsim check: {head}",
        f"  candidate {result.candidate['label']}: {rate_text(result.candidate)}",
        f"  baseline  {result.baseline['label']} ({result.baseline['path']}, {compared}): {rate_text(result.baseline)}",
        f"  {_test_line(result)}",
    ]
    if result.min_rate > 0:
        lines.append(f"  min rate {percent_text(result.min_rate)}")
    lines += [f"  {note}" for note in result.notes]
    if result.flips:
        lines.append(f"  attempts that flipped from success to failure: {len(result.flips)}")
        width = max(len(flip.object) for flip in result.flips)
        for flip in result.flips[:_SHOWN_FLIPS]:
            lines.append(f"    {flip.index:>4}  {flip.object:<{width}}  {flip.category:<18}  {flip.replay}")
        if len(result.flips) > _SHOWN_FLIPS:
            lines.append(f"    ... and {len(result.flips) - _SHOWN_FLIPS} more (--json lists them all)")
    return "\n".join(lines)


__all__ = [
    "CROSS_MACHINE_FLIP_RATE",
    "DEFAULT_ALPHA",
    "MACHINE_CAVEAT",
    "PAIRED_TEST",
    "UNPAIRED_TEST",
    "CheckResult",
    "Regression",
    "decide",
    "format_result",
    "replay_command",
]
