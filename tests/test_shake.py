"""Transport-and-shake: an optional phase after the lift that swings the held object, with the hold judged
after it, so a success with the shake on is a grasp that survived it."""

import math

import numpy as np
import pytest

from graspsim.config import AttemptConfig, SceneConfig, ScoringConfig
from graspsim.control.execute import Executor
from graspsim.control.phases import Shake, default_phases, measure_rise, phase_names, sample_shake, shake_offsets
from graspsim.control.trace import PhaseTimer
from graspsim.errors import SpecError
from graspsim.grasp import GraspPose
from graspsim.scoring import judge

LONG_BOX = "box_long_120x40x50"


def test_the_shake_sits_between_the_lift_and_the_hold_only_when_asked():
    assert "shake" not in phase_names(default_phases(AttemptConfig()))
    shaken = default_phases(AttemptConfig(scoring=ScoringConfig(shake="on", shake_hz=3.0)))
    assert phase_names(shaken)[-3:] == ["lift", "shake", "hold"]
    assert shaken[-2] == Shake(0.05, 3.0, 2.0)
    with pytest.raises(SpecError, match="shake_s"):
        ScoringConfig(shake="on", shake_hz=0.2, shake_s=2.0)  # less than one period


def test_the_swing_starts_and_ends_at_rest_and_reaches_its_amplitude():
    offsets = shake_offsets(0.05, 2.0, 2.0, 0.01)
    assert len(offsets) == 200
    assert abs(offsets[0]) < 1e-4 and abs(offsets[-1]) < 1e-9
    assert 0.049 < np.max(np.abs(offsets)) <= 0.05
    assert np.max(np.abs(np.diff(offsets[:3]))) < 1e-3  # no jump in speed at the start


def _grasp_box(rig, config, mass_kg=None, off_centre_m=0.0, monitors=None):
    executor = Executor(rig.scene, rig.ik, config)
    if monitors is not None:
        executor.phases = [
            Shake(p.amplitude_m, p.hz, p.duration_s, monitors=monitors) if p.name == "shake" else p
            for p in executor.phases
        ]
    scene = rig.scene
    scene.place(LONG_BOX, 0.05, 0.0, 0.0)
    if mass_kg is not None:  # after place(), which restores the nominal mass
        body = scene.model.geom_bodyid[scene.target_geoms[0]]
        scale = mass_kg / scene.model.body_mass[body]
        scene.model.body_mass[body] *= scale
        scene.model.body_inertia[body] *= scale
    com, top = scene.target_com(), scene.target_top_z()
    pose = GraspPose((float(com[0]) + off_centre_m, float(com[1]), top - 0.02), math.pi / 2, 0.06, 0.10, top)
    trace = executor.execute(pose, PhaseTimer())
    return trace, judge(trace, config.scoring)


def test_a_good_grasp_survives_a_shake_that_really_swings_it(ec66_rig):
    xs: list[float] = []
    config = AttemptConfig(scoring=ScoringConfig(shake="on"))
    monitors = (measure_rise, sample_shake, lambda ctx: xs.append(float(ctx.scene.target_com()[0])))
    trace, outcome = _grasp_box(ec66_rig, config, monitors=monitors)
    assert outcome.category == "success", outcome
    assert outcome.measurements["lift_held"] is True and outcome.measurements["shake_held"] is True
    assert outcome.measurements["shake_hz"] == 2.0  # the EC66's joints are fast enough for 2 Hz
    assert 0.09 < max(xs) - min(xs) < 0.11  # the target swung +-5 cm along x, in the jaws
    assert len(trace.shake_rise_m) >= 200 and len(trace.hold_rise_m) >= 200  # the hold came after the shake


def test_the_kinova_shakes_within_its_joint_speed_limits(kinova_rig):
    config = AttemptConfig(scene=SceneConfig(robot="kinova"), scoring=ScoringConfig(shake="on"))
    trace, outcome = _grasp_box(kinova_rig, config)
    limits = kinova_rig.scene.robot.joint_speed_limits_rad_s
    assert trace.shake_hz < 2.0 and trace.shake_peak_joint_speed_rad_s <= max(limits) * 1.0001
    assert outcome.measurements["shake_hz"] == pytest.approx(trace.shake_hz, abs=1e-4)


@pytest.mark.slow  # attempts at several masses, shaken and not
def test_a_shake_fails_grasps_the_plain_lift_holds_and_never_saves_one(ec66_rig):
    """A heavier and heavier box, held 45 mm off its centre: somewhere the plain lift and hold still pass
    and the shake shakes it loose; nowhere does the shake pass where the plain lift fails."""
    plain, shaken = AttemptConfig(), AttemptConfig(scoring=ScoringConfig(shake="on"))
    results = []
    for mass in (1.0, 2.0, 2.5, 3.0, 3.5):
        held_plain = _grasp_box(ec66_rig, plain, mass, 0.045)[1].success
        trace, outcome = _grasp_box(ec66_rig, shaken, mass, 0.045)
        results.append((mass, held_plain, outcome.success, outcome.measurements["shake_held"]))
        assert not (outcome.success and not held_plain), results
    assert any(p and not s for _, p, s, _ in results), results
    assert any(p and s for _, p, s, _ in results), results
