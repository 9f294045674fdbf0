"""The comparison statistics against published values and brute force, and `graspsim power` as a user types it.

Published values: the Cavo et al. (2012) paired table of Fagerland, Lydersen and Laake, "Statistical Analysis
of Contingency Tables" (CRC, 2017), chapter 8: Newcombe's square-and-add interval -0.1186 to -0.0046 and
the exact McNemar P = 0.052479; R's power.prop.test documentation example (p1 0.50, p2 0.75, power 0.90:
n = 76.7 per group); Connor's (Biometrics, 1987) paired example (p01 0.45, p10 0.05, power 0.80: 23 pairs).
"""

from __future__ import annotations

import itertools
import json
import math

import pytest
from scipy import stats

from graspsim.cli import main
from graspsim.report.pairing import PairedTable, mcnemar_exact
from graspsim.report.stats import (
    discordance_range,
    exact_mcnemar_power,
    independent_discordance,
    paired_attempts,
    paired_difference_interval,
    unpaired_attempts,
)

CAVO = PairedTable(both=59, only_a=6, only_b=16, neither=80)  # Fagerland et al.'s rows: A; columns: B


def test_mcnemar_exact_on_published_and_hand_computed_tables():
    # Cavo et al.: 6 and 16 discordant pairs; by hand 2 * sum_{k<=6} C(22, k) / 2^22
    by_hand = 2 * sum(math.comb(22, k) for k in range(7)) / 2**22
    assert mcnemar_exact(6, 16) == pytest.approx(by_hand, abs=1e-12)
    assert mcnemar_exact(6, 16) == pytest.approx(0.052479, abs=5e-7)
    assert mcnemar_exact(16, 6) == pytest.approx(mcnemar_exact(6, 16))  # two-sided: symmetric
    assert mcnemar_exact(0, 8) == pytest.approx(2 / 2**8)  # all eight flips one way
    assert mcnemar_exact(3, 3) == 1.0
    assert mcnemar_exact(0, 0) == 1.0  # nothing discordant: no evidence


def test_newcombe_interval_matches_the_published_cavo_example():
    estimate, low, high = paired_difference_interval(CAVO)  # B - A, the book's p1+ - p+1 turned round
    assert estimate == pytest.approx(10 / 161)
    assert (round(low, 4), round(high, 4)) == (0.0046, 0.1186)
    mirrored = paired_difference_interval(PairedTable(59, 16, 6, 80))
    assert mirrored == pytest.approx((-estimate, -high, -low))


def test_newcombe_interval_contains_its_estimate_on_every_small_table():
    """Every table of 8 paired attempts: the interval lies in [-1, 1] and holds the point estimate, strictly
    inside unless the estimate is at -1 or 1; an empty table of discordance contains 0."""
    n = 8
    for both, only_a, only_b in itertools.product(range(n + 1), repeat=3):
        if both + only_a + only_b > n:
            continue
        table = PairedTable(both, only_a, only_b, n - both - only_a - only_b)
        estimate, low, high = paired_difference_interval(table)
        assert -1.0 <= low <= estimate <= high <= 1.0, table
        assert low < high, table
        if only_a == only_b:
            assert low < 0.0 < high, table


def test_unpaired_size_matches_r_power_prop_test():
    size = unpaired_attempts(0.50, 0.25, alpha=0.05, power=0.90)
    assert size.exact_value == pytest.approx(76.7, abs=0.05)
    assert size.attempts == 77
    assert unpaired_attempts(0.75, -0.25, power=0.90).attempts == 77  # the direction does not matter


def test_paired_size_matches_connors_example_and_the_exact_power_is_brute_forced():
    size = paired_attempts(0.5, -0.40, discordant=0.50, alpha=0.05, power=0.80)
    assert math.ceil(size.exact_value) == 23 and size.attempts == 23
    # the exact test's power for n = 6 by enumerating every table of discordant counts
    n, psi, delta, alpha = 6, 0.5, 0.3, 0.05
    p_a, p_b = (psi + delta) / 2, (psi - delta) / 2
    brute = 0.0
    for only_a in range(n + 1):
        for only_b in range(n + 1 - only_a):
            if mcnemar_exact(only_a, only_b) <= alpha:
                concordant = n - only_a - only_b
                brute += stats.multinomial.pmf([only_a, only_b, concordant], n, [p_a, p_b, 1 - psi])
    assert exact_mcnemar_power(n, psi, delta, alpha) == pytest.approx(brute, abs=1e-12)
    assert size.exact_attempts is not None and size.exact_attempts >= size.attempts


def test_discordance_bounds_and_the_independent_default():
    low, high = discordance_range(0.9, -0.1)
    assert (low, high) == pytest.approx((0.1, 0.1 + 2 * 0.1))
    assert independent_discordance(0.9, -0.1) == pytest.approx(0.9 * 0.2 + 0.8 * 0.1)
    assert low <= independent_discordance(0.9, -0.1) <= high


def test_power_command_prints_the_size_and_its_assumptions(capsys):
    assert main(["power", "--rate", "0.5", "--delta", "0.25", "--power", "0.9"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("77 attempts in each of the two runs")
    assert "normal approximation without continuity correction" in out and "alpha 0.05" in out
    assert main(["power", "--rate", "0.5", "--delta", "0.15", "--paired", "--discordant", "0.45", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["attempts_per_run"] == 155 and result["paired"] and not result["discordant_default"]
    assert result["attempts_if_every_flip_one_way"] < result["attempts_per_run"]


@pytest.mark.parametrize(
    "argv, flag, value",
    [
        (["--rate", "0.9", "--delta", "0.2"], "--delta", "0.2"),  # 1.1 is no rate
        (["--rate", "0.5", "--delta", "0.15", "--paired", "--discordant", "0.05"], "--discordant", "0.05"),
        (["--rate", "0.5", "--delta", "0.15", "--discordant", "0.3"], "--discordant", "0.3"),  # unpaired
    ],
)
def test_power_refuses_impossible_combinations_in_one_line(capsys, argv, flag, value):
    assert main(["power", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and flag in err and value in err
