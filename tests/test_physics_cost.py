"""What makes a step cheap must not change what a step computes: sleeping parked objects, the in-step force
sensor, and the per-phase physics accounting `graspsim bench` reads."""

import math

import mujoco
import numpy as np
import pytest

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.control.phases import ExecutionContext, robot_net_force
from graspsim.control.trace import Trace
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.scene.scene import Scene

SLEEP = int(mujoco.mjtEnableBit.mjENBL_SLEEP)


@pytest.fixture(scope="module")
def household_scene() -> Scene:
    return Scene(AttemptConfig(scene=SceneConfig(objects="household30")))


def _drive(scene: Scene, sleep: bool, steps: int = 600) -> tuple[np.ndarray, np.ndarray, int]:
    """Place one object, keep it awake, drive the arm with a fixed control signal; the object's and the arm's
    final state and the trees awake.  Without sleep, every parked object is simulated too."""
    m, d = scene.model, scene.data
    m.opt.enableflags = (m.opt.enableflags | SLEEP) if sleep else (m.opt.enableflags & ~SLEEP)
    scene.place_many([(scene.objects[3].id, 0.02, -0.01, 0.03, 0.4)])
    policy = m.tree_sleep_policy[scene._obj_tree[3]]
    m.tree_sleep_policy[scene._obj_tree[3]] = int(mujoco.mjtSleepPolicy.mjSLEEP_NEVER)
    try:
        _steer(scene, steps)
    finally:
        m.tree_sleep_policy[scene._obj_tree[3]] = policy
    adr = scene._obj_qadr[3]
    return d.qpos[adr : adr + 7].copy(), d.qpos[scene.handles.arm_qpos_adr].copy(), int(d.ntree_awake)


def _steer(scene: Scene, steps: int) -> None:
    m, d = scene.model, scene.data
    for i in range(steps):
        d.ctrl[scene.handles.arm_actuators] = scene.home_qpos + 0.2 * math.sin(0.01 * i)
        mujoco.mj_step(m, d)


def test_sleeping_parked_objects_change_nothing_for_the_objects_in_play(household_scene):
    try:
        obj_off, arm_off, awake_off = _drive(household_scene, sleep=False)
        obj_on, arm_on, awake_on = _drive(household_scene, sleep=True)
    finally:
        household_scene.model.opt.enableflags |= SLEEP
    assert awake_off == len(household_scene.objects) + 1  # the arm's tree and every object's
    assert awake_on == 2  # the arm and the one object in play
    np.testing.assert_array_equal(obj_on, obj_off)  # bit for bit
    np.testing.assert_array_equal(arm_on, arm_off)


def test_the_parked_objects_fall_asleep_after_every_placement(household_scene):
    scene = household_scene
    for k in (0, 7):
        scene.place_many([(scene.objects[k].id, 0.0, 0.0, 0.05, 0.0)])  # dropped from 5 cm: it moves
        assert scene.data.ntree_awake == len(scene.objects) + 1  # a reset wakes every tree
        mujoco.mj_step(scene.model, scene.data, nstep=mujoco.mjMINAWAKE + 1)
        asleep = scene.data.tree_asleep[scene._obj_tree] >= 0
        assert not asleep[k] and asleep.sum() == len(scene.objects) - 1


def test_a_settled_object_sleeps_and_the_jaws_wake_it(ec66_rig):
    """Settling ends once the object has come to rest; asleep, it is still grasped and lifted."""
    scene = ec66_rig.scene
    record = run_attempt(ec66_rig, load_policy(PolicyRef("oracle")), 0, 2)
    steps, _ = scene.settle_physics
    assert 0 < steps < round(AttemptConfig().scene.settle_s / scene.model.opt.timestep)  # ended early: at rest
    assert record["outcome"]["success"], record["outcome"]
    assert not scene.at_rest()  # held in the jaws at the end of the hold: awake


def test_the_in_step_force_sensor_equals_the_sum_over_the_robot_bodies(ec66_rig):
    """The protective stop's reading against MuJoCo's per-body contact wrenches, through a grasp and lift."""
    scene = ec66_rig.scene
    m, d = scene.model, scene.data
    bodies = np.unique(m.geom_bodyid[np.nonzero(scene.is_robot)[0]])
    ctx = ExecutionContext(scene, AttemptConfig().execution, Trace())
    readings = []

    def compare(_: str) -> None:
        mujoco.mj_rnePostConstraint(m, d)
        readings.append((robot_net_force(ctx), float(np.linalg.norm(d.cfrc_ext[bodies, 3:].sum(axis=0)))))

    policy = load_policy(PolicyRef("oracle"))
    for index in range(2):
        run_attempt(ec66_rig, policy, 0, index, hook=compare)
    sensor, summed = np.array(readings).T
    assert summed.max() > 0.2  # the held object's weight, at the hooks after the close
    np.testing.assert_allclose(sensor, summed, rtol=1e-9, atol=1e-9)


def test_the_record_counts_every_physics_step_by_phase(ec66_rig):
    record = run_attempt(ec66_rig, load_policy(PolicyRef("oracle")), 0, 1)
    physics, inside_mj_step = record["physics"], record["timings"]["mj_step"]
    assert record["outcome"]["success"]
    assert set(physics) == set(inside_mj_step) == {"reset", "open", "pregrasp", "descend", "close", "lift", "hold"}
    dt = ec66_rig.scene.model.opt.timestep
    executed = sum(steps for phase, steps in physics.items() if phase != "reset")
    assert executed * dt == pytest.approx(record["outcome"]["measurements"]["sim_time_s"], abs=1e-6)
    assert physics["hold"] * dt == pytest.approx(AttemptConfig().scoring.hold_s, abs=0.011)
    for phase, seconds in inside_mj_step.items():
        assert 0.0 < seconds <= record["timings"][phase], phase
    assert run_attempt(ec66_rig, load_policy(PolicyRef("oracle")), 0, 1)["physics"] == physics  # no wall clock
