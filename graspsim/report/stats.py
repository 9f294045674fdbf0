"""The statistics of comparing runs: the paired difference's interval, and how many attempts a comparison needs
(the paired table and the exact McNemar test are graspsim.report.pairing's, shared with `graspsim check`).

Two runs on the same scene seeds are paired: attempt i of both saw the same layout, so the question is how
often the outcome changed, not how two independent samples differ.  Methods, and why these:

- **Newcombe's hybrid score interval for a paired difference** (method 10 of Newcombe, "Improved confidence
  intervals for the difference between binomial proportions based on paired data", Statistics in Medicine,
  1998): the two rates' Wilson intervals combined with the pairs' phi correlation (the n/2 correction of the
  published method included); it stays inside [-1, 1], never degenerates at 0 or n successes, and holds its
  level near 95 % where the Wald interval does not.
- **Sample size, unpaired**: the two-proportion normal-approximation formula without continuity correction
  (Fleiss, Levin and Paik, "Statistical Methods for Rates and Proportions", Wiley, 2003, eq. 4.14; what R's
  power.prop.test solves); **paired**: Connor's formula for McNemar's test (Connor, "Sample size for testing
  differences in proportions for the paired-sample design", Biometrics, 1987), which needs the discordant
  fraction, plus the exact test's power at the size found (the compare command runs the exact test).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy import stats

from graspsim.report.pairing import PairedTable
from graspsim.report.summary import wilson_interval

Z_DEFAULT_CONFIDENCE = 0.95
NEWCOMBE_METHOD = "Newcombe's hybrid score interval for paired proportions, method 10 of Newcombe 1998"


def z_of(confidence: float) -> float:
    """The two-sided standard normal quantile for a confidence level (1.96 for 0.95)."""
    return float(stats.norm.ppf(0.5 + confidence / 2))


def _phi(table: PairedTable) -> float:
    """The correlation of the paired outcomes with Newcombe's correction: ad - bc shrunk by n/2 towards 0
    when positive (0 inside [0, n/2]), as published; 0 when a margin is empty."""
    a, b, c, d = table.both, table.only_a, table.only_b, table.neither
    margins = (a + b) * (c + d) * (a + c) * (b + d)
    if margins == 0:
        return 0.0
    cross = a * d - b * c
    if cross > table.n / 2:
        cross -= table.n / 2
    elif cross >= 0:
        cross = 0.0
    return cross / math.sqrt(margins)


def paired_difference_interval(
    table: PairedTable, confidence: float = Z_DEFAULT_CONFIDENCE
) -> tuple[float, float, float]:
    """(estimate, low, high) of rate B - rate A on paired attempts, by Newcombe's method 10."""
    n = table.n
    if n == 0:
        return 0.0, -1.0, 1.0
    z = z_of(confidence)
    p_a, p_b = table.a_successes / n, table.b_successes / n
    low_a, high_a = wilson_interval(table.a_successes, n, z)
    low_b, high_b = wilson_interval(table.b_successes, n, z)
    phi = _phi(table)
    estimate = p_b - p_a
    below = math.sqrt(max(0.0, (p_b - low_b) ** 2 - 2 * phi * (p_b - low_b) * (high_a - p_a) + (high_a - p_a) ** 2))
    above = math.sqrt(max(0.0, (high_b - p_b) ** 2 - 2 * phi * (high_b - p_b) * (p_a - low_a) + (p_a - low_a) ** 2))
    return estimate, max(-1.0, estimate - below), min(1.0, estimate + above)


# ---- sample size ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SampleSize:
    """Attempts needed per run (each of the two runs), the method, and the assumptions it rests on."""

    attempts: int
    exact_value: float  # the formula's value before rounding up
    method: str
    assumptions: tuple[str, ...]
    achieved_power: float | None = None  # the exact McNemar test's power at `attempts` (paired only)
    exact_attempts: int | None = None  # the fewest attempts (on a coarse scan) at which the exact test has the power


def unpaired_attempts(rate: float, delta: float, alpha: float = 0.05, power: float = 0.8) -> SampleSize:
    """Attempts per run to detect rate -> rate + delta with two independent runs (different scenes): Fleiss's
    normal approximation without continuity correction, two-sided at alpha."""
    other = rate + delta
    z_alpha, z_beta = z_of(1 - alpha), float(stats.norm.ppf(power))
    mean = (rate + other) / 2
    spread = z_alpha * math.sqrt(2 * mean * (1 - mean)) + z_beta * math.sqrt(rate * (1 - rate) + other * (1 - other))
    n = (spread / delta) ** 2
    return SampleSize(
        attempts=math.ceil(n - 1e-9),
        exact_value=n,
        method="two-proportion normal approximation without continuity correction (Fleiss, Levin and Paik 2003)",
        assumptions=(
            f"rates {rate:g} and {other:g}, two independent runs (different scene seeds)",
            f"two-sided test at alpha {alpha:g}, power {power:g}",
        ),
    )


def discordance_range(rate: float, delta: float) -> tuple[float, float]:
    """The fractions of attempts on which two policies of rates `rate` and `rate + delta` can disagree: at
    least |delta| (every flip one way), at most |delta| + 2 min(lower rate, 1 - higher rate)."""
    low, high = sorted((rate, rate + delta))
    return abs(delta), abs(delta) + 2 * min(low, 1 - high)


def independent_discordance(rate: float, delta: float) -> float:
    """The discordant fraction if the two policies' outcomes on a scene were independent: the default
    assumption, cautious for policies that succeed on the same easy scenes (they disagree less)."""
    other = rate + delta
    return rate * (1 - other) + other * (1 - rate)


def exact_mcnemar_power(n: int, discordant: float, delta: float, alpha: float = 0.05) -> float:
    """Power of the exact McNemar test with n paired attempts: the discordant count m ~ Binomial(n, psi), the
    flips one way ~ Binomial(m, p), p = (psi + |delta|) / (2 psi); reject where the two-sided p <= alpha."""
    p_one_way = (discordant + abs(delta)) / (2 * discordant)
    total = 0.0
    for m in range(1, n + 1):
        weight = stats.binom.pmf(m, n, discordant)
        if weight < 1e-12:
            continue
        k = _mcnemar_critical(m, alpha)
        if k is None:
            continue
        # two-sided region symmetric under p = 1/2: k or fewer one way, or m - k or more
        total += weight * (stats.binom.cdf(k, m, p_one_way) + stats.binom.sf(m - k - 1, m, p_one_way))
    return float(total)


def _mcnemar_critical(m: int, alpha: float) -> int | None:
    """The largest k with 2 P(X <= k) <= alpha for X ~ Binomial(m, 1/2) (k < m/2), or None if none rejects."""
    k = int(stats.binom.ppf(alpha / 2, m, 0.5))
    while k >= 0 and 2 * stats.binom.cdf(k, m, 0.5) > alpha:
        k -= 1
    while 2 * stats.binom.cdf(k + 1, m, 0.5) <= alpha and k + 1 < m / 2:
        k += 1
    return k if k >= 0 and k < m / 2 else None


def paired_attempts(
    rate: float, delta: float, discordant: float, alpha: float = 0.05, power: float = 0.8
) -> SampleSize:
    """Paired attempts (the same scenes in both runs) to detect rate -> rate + delta with McNemar's test:
    Connor's formula n = (z_a sqrt(psi) + z_b sqrt(psi - delta^2))^2 / delta^2, psi the discordant fraction."""
    z_alpha, z_beta = z_of(1 - alpha), float(stats.norm.ppf(power))
    n = ((z_alpha * math.sqrt(discordant) + z_beta * math.sqrt(discordant - delta**2)) / delta) ** 2
    attempts = math.ceil(n - 1e-9)
    achieved = exact_mcnemar_power(attempts, discordant, delta, alpha)
    return SampleSize(
        attempts=attempts,
        exact_value=n,
        method="McNemar's test, Connor's normal-approximation formula (Connor 1987)",
        assumptions=(
            f"rates {rate:g} and {rate + delta:g} on the same scenes (paired seeds)",
            f"the policies disagree on a fraction {discordant:g} of the attempts (discordant pairs)",
            f"two-sided test at alpha {alpha:g}, power {power:g}",
        ),
        achieved_power=achieved,
        exact_attempts=attempts if achieved >= power else _exact_attempts(attempts, discordant, delta, alpha, power),
    )


def _exact_attempts(start: int, discordant: float, delta: float, alpha: float, power: float) -> int | None:
    """The first size from `start` up (in steps of about 1 %, at most 60 tries) where the exact McNemar test
    reaches `power`: the exact test is conservative, so it needs somewhat more than the normal formula."""
    step = max(1, start // 100)
    for n in range(start + step, start + 60 * step + 1, step):
        if exact_mcnemar_power(n, discordant, delta, alpha) >= power:
            return n
    return None


__all__ = [
    "NEWCOMBE_METHOD",
    "SampleSize",
    "discordance_range",
    "exact_mcnemar_power",
    "independent_discordance",
    "paired_attempts",
    "paired_difference_interval",
    "unpaired_attempts",
    "z_of",
]
