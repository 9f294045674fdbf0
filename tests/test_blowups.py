"""No physics blow-ups: the eraser case of household30 (seed 21, attempt 28) and the cause found behind it.

The jaws batted the 50 x 22 x 12 mm eraser into a spin of 50-200 rad/s; in free flight, with no contact,
implicitfast (which leaves the gyroscopic terms out of its implicit step) pumped energy into that spin every
step until the eraser left at kilometres per second or MuJoCo raised mjWARN_BADQACC.  The scene now runs the
full implicit integrator (graspsim/assets/scenes/tabletop.xml).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from fixtures.eraser_blowup_policy import ERASER_PREDICTION, make

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.rig import Rig
from graspsim.scene.scene import Scene


@pytest.fixture(scope="module")
def household_rig() -> Rig:
    return Rig(AttemptConfig(scene=SceneConfig(objects="household30")))


# the eraser's state 4.05 s into that attempt (freejoint qpos, qvel), 60 mm above the desk and touching nothing,
# and its mass and principal moments as that attempt drew them (a 4.6 g eraser, before real masses)
ERASER_QPOS = (-0.53791, 1.00147, 0.09915, -0.84412, -0.46208, -0.27092, 0.02324)
ERASER_QVEL = (-2.50295, 5.00729, -0.08155, 37.08605, 10.91904, 3.05064)
ERASER_MASS_KG = 0.0046327
ERASER_MOMENTS = (2.96490e-07, 1.02073e-06, 1.15199e-06)


def _free_flight_peak_spin(scene: Scene, seconds: float) -> float:
    """Set the eraser to that state a metre higher (nothing within reach), fly it, and return its peak
    angular speed (rad/s); gravity stays on, no torque acts, so an exact integrator keeps |omega| near 39."""
    m, d = scene.model, scene.data
    scene.place("eraser", 0.0, 0.0, 0.0)
    body = scene._obj_body[scene.target_index]
    qadr, dof = m.jnt_qposadr[m.body_jntadr[body]], m.jnt_dofadr[m.body_jntadr[body]]
    mass, moments = m.body_mass[body], m.body_inertia[body].copy()
    try:
        m.body_mass[body], m.body_inertia[body] = ERASER_MASS_KG, ERASER_MOMENTS
        d.qpos[qadr : qadr + 7] = ERASER_QPOS
        d.qpos[qadr + 2] += 1.0
        d.qvel[dof : dof + 6] = ERASER_QVEL
        peak = 0.0
        for _ in range(int(round(seconds / m.opt.timestep))):
            mujoco.mj_step(m, d)
            assert not any(body in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]) for c in d.contact[: d.ncon])
            peak = max(peak, float(np.linalg.norm(d.qvel[dof + 3 : dof + 6])))
        return peak
    finally:
        m.body_mass[body], m.body_inertia[body] = mass, moments


def test_a_spinning_eraser_in_free_flight_does_not_spin_up(household_rig):
    """The cause itself.  Under implicitfast this spin grows from 39 to 186 rad/s in 0.2 s with no contact
    (and in the attempt on to 18 km/s); under implicit, Euler and RK4 it stays at 39-40 rad/s."""
    scene = household_rig.scene
    assert scene.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICIT
    start = float(np.linalg.norm(ERASER_QVEL[3:]))
    assert _free_flight_peak_spin(scene, 0.2) < 1.1 * start


def test_the_eraser_attempt_of_seed_21_no_longer_blows_up(household_rig):
    """household30, seed 21, attempt 28 with the prediction that blew up: a physical outcome, and the eraser
    stays on or near the desk (before: sim_unstable, or scored `slipped` 1,852 m above the desk)."""
    record = run_attempt(household_rig, make(), 21, 28)
    assert record["scenario"]["target"] == "eraser"
    assert record["prediction"]["u"] == ERASER_PREDICTION.u
    outcome = record["outcome"]
    assert outcome["category"] != "sim_unstable", (outcome, record["error"])
    assert outcome["category"] not in ("error", "invalid_prediction", "policy_error"), record["error"]
    measurements = outcome["measurements"]
    assert measurements["unstable"] is None
    assert abs(measurements["max_rise_m"]) < 0.5, measurements
    eraser = household_rig.scene.com(household_rig.scene.target_index)
    assert np.isfinite(eraser).all() and np.linalg.norm(eraser[:2]) < 1.0, eraser


def test_an_object_flying_off_is_a_blow_up_even_without_a_mujoco_warning(household_rig):
    """MuJoCo warns only at 1e10; an eraser leaving at 17 km/s was scored `slipped`.  Faster than 20 m/s is
    sim_unstable, while the 6 m/s of a batted eraser is physics."""
    scene = household_rig.scene
    scene.place("eraser", 0.0, 0.0, 0.0)
    m, d = scene.model, scene.data
    dof = m.jnt_dofadr[m.body_jntadr[scene._obj_body[scene.target_index]]]
    d.qvel[dof : dof + 3] = (0.0, 6.0, 0.0)
    assert scene.unstable_reason() is None
    d.qvel[dof : dof + 3] = (0.0, 25.0, 3.0)
    reason = scene.unstable_reason()
    assert reason is not None and "eraser" in reason and "m/s" in reason, reason
