"""Two sets of attempts paired by index: the 2 x 2 table, the attempts whose success flipped, and the exact
McNemar test on them.  `graspsim compare` (graspsim.report.paired) and `graspsim check`
(graspsim.studies.check_verdict) both pair this way; each decides for itself whether two runs may be paired.

Attempt i of two runs on the same seed saw the same scene (DESIGN.md section 5), so only the attempts whose
outcome differs carry evidence of a difference.  The exact McNemar test (McNemar, "Note on the sampling error
of the difference between correlated proportions or percentages", Psychometrika, 1947; exact form): of the b + c
discordant attempts, b succeeded only in A; under no difference b ~ Binomial(b + c, 1/2).  It is exact at any
count, where the chi-square form is poor under ~25 discordant pairs, the usual case for a few hundred attempts
of two similar policies.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from scipy import stats

MCNEMAR_METHOD = "exact McNemar test: two-sided binomial test of the discordant attempts at p = 1/2"


@dataclass(frozen=True)
class PairedTable:
    """The 2 x 2 table of paired outcomes: both succeeded, only A, only B, neither."""

    both: int
    only_a: int
    only_b: int
    neither: int

    @property
    def n(self) -> int:
        return self.both + self.only_a + self.only_b + self.neither

    @property
    def a_successes(self) -> int:
        return self.both + self.only_a

    @property
    def b_successes(self) -> int:
        return self.both + self.only_b

    @property
    def discordant(self) -> int:
        return self.only_a + self.only_b


@dataclass(frozen=True)
class AttemptOutcome:
    """What pairing reads of one attempt: whether it succeeded, its category, its target object."""

    success: bool
    category: str
    target: str

    @classmethod
    def of_record(cls, record: Mapping[str, Any]) -> AttemptOutcome:
        """An attempt record's outcome (attempts.jsonl): the target from its scenario, "?" where it has none."""
        outcome = record["outcome"]
        target = str((record.get("scenario") or {}).get("target", "?"))
        return cls(bool(outcome["success"]), str(outcome["category"]), target)


@dataclass(frozen=True)
class Flip:
    """One attempt whose success differs between the runs."""

    index: int
    target: str
    category_a: str
    category_b: str

    @property
    def failed_in(self) -> str:
        """Which run the attempt failed in: "A" or "B"."""
        return "B" if self.category_a == "success" else "A"


@dataclass(frozen=True)
class Pairing:
    """The paired attempts of runs A and B, in the order given: (index, A's outcome, B's outcome)."""

    pairs: tuple[tuple[int, AttemptOutcome, AttemptOutcome], ...]

    @property
    def table(self) -> PairedTable:
        successes = [(a.success, b.success) for _, a, b in self.pairs]
        return PairedTable(
            both=successes.count((True, True)),
            only_a=successes.count((True, False)),
            only_b=successes.count((False, True)),
            neither=successes.count((False, False)),
        )

    @property
    def flips(self) -> tuple[Flip, ...]:
        """The attempts that succeeded in one run only, the target named as A saw it."""
        return tuple(Flip(i, a.target, a.category, b.category) for i, a, b in self.pairs if a.success != b.success)

    @property
    def lost(self) -> tuple[Flip, ...]:
        """The attempts that succeeded in A and failed in B."""
        return tuple(Flip(i, a.target, a.category, b.category) for i, a, b in self.pairs if a.success and not b.success)

    @property
    def failures_changed_category(self) -> int:
        """Attempts that failed in both runs, but in another category."""
        return sum(1 for _, a, b in self.pairs if not a.success and not b.success and a.category != b.category)

    @property
    def same_category(self) -> int:
        """Attempts that ended in the same category in both runs."""
        return sum(a.category == b.category for _, a, b in self.pairs)


def pair_outcomes(a: Mapping[int, AttemptOutcome], b: Mapping[int, AttemptOutcome], indices: Iterable[int]) -> Pairing:
    """The attempts `indices` (each held by both) paired: A's outcome against B's."""
    return Pairing(tuple((i, a[i], b[i]) for i in indices))


def outcomes_by_index(records: Iterable[Mapping[str, Any]]) -> dict[int, AttemptOutcome]:
    """Attempt records' outcomes by attempt index."""
    return {int(record["index"]): AttemptOutcome.of_record(record) for record in records}


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value: the binomial test of only_a out of the discordant pairs at p = 1/2;
    1.0 when no pair is discordant (no evidence of any difference)."""
    discordant = only_a + only_b
    if discordant == 0:
        return 1.0
    return float(stats.binomtest(only_a, discordant, 0.5, alternative="two-sided").pvalue)


def mcnemar_exact_worse(only_a: int, only_b: int) -> float:
    """One-sided exact McNemar p-value that B is worse than A: P(X >= only_a) for X ~ Binomial(only_a + only_b,
    1/2); 1.0 when no pair is discordant, so two runs that repeat every outcome can never differ by chance."""
    discordant = only_a + only_b
    return 1.0 if discordant == 0 else float(stats.binomtest(only_a, discordant, 0.5, "greater").pvalue)


__all__ = [
    "MCNEMAR_METHOD",
    "AttemptOutcome",
    "Flip",
    "PairedTable",
    "Pairing",
    "mcnemar_exact",
    "mcnemar_exact_worse",
    "outcomes_by_index",
    "pair_outcomes",
]
