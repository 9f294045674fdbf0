"""The judge gives exactly one category, with a broken rule outranking what happened after it."""

import pytest

from graspsim.config import ScoringConfig
from graspsim.control.execute import Trace
from graspsim.report.summary import wilson_interval
from graspsim.scoring import Outcome, judge

RULES = ScoringConfig()


def held(**kw):
    base = dict(
        hold_samples=100,
        hold_ok_samples=100,
        final_rise_m=0.15,
        max_rise_m=0.15,
        close_contacts=(True, True),
        close_opening_m=0.04,
        phase_reached="done",
    )
    base.update(kw)
    return Trace(**base)


@pytest.mark.parametrize(
    "trace, category",
    [
        (held(), "success"),
        (held(hold_ok_samples=99), "slipped"),  # lost for one sample of the hold
        (held(final_rise_m=0.05, hold_ok_samples=40), "slipped"),
        (Trace(close_contacts=(False, False), max_rise_m=0.0, phase_reached="done", hold_samples=100), "missed"),
        (held(table_force_n=50.0), "collision"),
        (held(target_push_m=0.05), "collision"),
        (held(target_force_n=30.0), "collision"),
        (
            Trace(close_contacts=(True, False), phase_reached="done", hold_samples=100, lifted_others=["mug"]),
            "wrong_object",
        ),
        (Trace(reached=False, ik_failure="pre-grasp"), "unreachable"),
        (Trace(unstable="MuJoCo warning mjWARN_BADQACC"), "sim_unstable"),
    ],
)
def test_categories(trace, category):
    outcome = judge(trace, RULES)
    assert outcome.category == category
    assert outcome.success == (category == "success")


def test_outcome_rejects_inconsistent_success():
    with pytest.raises(ValueError):
        Outcome(True, "missed")
    with pytest.raises(ValueError):
        Outcome(False, "not_a_category")


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
    lo, hi = wilson_interval(189, 200)  # seed 001's physical result, 94.5 %
    assert lo == pytest.approx(0.9043, abs=1e-3) and hi == pytest.approx(0.9694, abs=1e-3)
    assert wilson_interval(0, 0) == (0.0, 1.0)
