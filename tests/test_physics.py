"""Physics decides: a grasp across a box's short side lifts it; the same grasp turned 90 degrees fails."""

import math

import mujoco
import numpy as np
import pytest

from graspsim.config import AttemptConfig
from graspsim.control.trace import PhaseTimer
from graspsim.grasp import GraspPose
from graspsim.protocol import Rig
from graspsim.robots.gripper import MAX_OPENING_M
from graspsim.scoring import judge

LONG_BOX = "box_long_120x40x50"  # 120 x 40 x 50 mm: longer than the 85 mm opening


def _grasp_box(rig: Rig, yaw_of_jaws: float, opening: float):
    scene = rig.scene
    scene.place(LONG_BOX, 0.05, 0.0, 0.0)  # long side along world x
    com = scene.target_com()
    pose = GraspPose(
        position=(float(com[0]), float(com[1]), scene.target_top_z() - 0.02),
        yaw=yaw_of_jaws,
        opening_m=opening,
        approach_height_m=0.10,
        surface_z=scene.target_top_z(),
    )
    trace = rig.executor.execute(pose, PhaseTimer())
    return trace, judge(trace, AttemptConfig().scoring)


@pytest.mark.parametrize("rig_name", ["ec66_rig", "kinova_rig"])
def test_short_side_succeeds_long_side_fails(rig_name, request):
    rig = request.getfixturevalue(rig_name)
    trace, outcome = _grasp_box(rig, math.pi / 2, 0.06)  # jaws close along y: across the 40 mm side
    assert outcome.category == "success", outcome
    assert 0.035 < trace.close_opening_m < 0.045  # the jaws stalled on the 40 mm box
    assert trace.final_rise_m >= 0.10
    trace, outcome = _grasp_box(rig, 0.0, MAX_OPENING_M)  # along x: the 120 mm side cannot fit
    assert not outcome.success
    assert outcome.category == "collision", outcome  # the fingertips land on the box's top
    assert trace.target_force_n > AttemptConfig().scoring.strike_force_limit_n


def test_grip_force_is_the_configured_limit(ec66_rig):
    """Once the jaws stall on an object, the drive pushes each jaw with its force limit (a band, not a point)."""
    scene = ec66_rig.scene
    trace, outcome = _grasp_box(ec66_rig, math.pi / 2, 0.06)
    assert outcome.success
    force = abs(float(scene.data.actuator_force[scene.handles.jaw_actuator]))
    limit = AttemptConfig().execution.grip_force_n
    assert 0.9 * limit <= force <= 1.0001 * limit


def _jaw_forces(scene) -> tuple[float, float]:
    """The sum of the normal forces of every contact between each jaw (left, right) and the target."""
    m, d = scene.model, scene.data
    totals, force = [0.0, 0.0], np.zeros(6)
    for i in range(d.ncon):
        g1, g2 = d.contact.geom1[i], d.contact.geom2[i]
        if not (scene.is_target[g1] or scene.is_target[g2]):
            continue
        other = g2 if scene.is_target[g1] else g1
        mujoco.mj_contactForce(m, d, i, force)
        for side, on_jaw in enumerate((scene.is_left, scene.is_right)):
            totals[side] += float(force[0]) if on_jaw[other] else 0.0
    return totals[0], totals[1]


def test_the_flat_box_is_squeezed_with_the_grip_force_not_wedged(ec66_rig):
    """Oracle attempt 12 of seed 0 on primitives: the flat 80 x 50 x 25 mm box, grasped across its 50 mm side.

    The old jaws (1.33 m/s) batted the box up and tilted it; its top edge went into the seam between the
    upper and the lower pad of one jaw and was squeezed between the two (1.5-3 kN, normals vertical and
    sideways), forces internal to the jaw that no actuator limits.  Closing at 2F-85 speed keeps it flat."""
    scene = ec66_rig.scene
    scene.place("box_flat_80x50x25", -0.03054, 0.03918, -1.32337)
    pose = GraspPose((-0.03053, 0.039176, 0.024), 0.244346, 0.070235, 0.10, 0.025)
    seen: dict[str, tuple[float, float]] = {}
    trace = ec66_rig.executor.execute(pose, PhaseTimer(), hook=lambda name: seen.update({name: _jaw_forces(scene)}))
    assert judge(trace, AttemptConfig().scoring).category == "success"
    grip = AttemptConfig().execution.grip_force_n
    for name in ("closed", "lifted", "end of hold"):
        for force in seen[name]:
            assert force == pytest.approx(grip, rel=0.10), (name, seen[name])


@pytest.mark.parametrize("rig_name", ["ec66_rig", "kinova_rig"])
def test_no_planned_move_exceeds_a_joint_speed_limit(rig_name, request, monkeypatch):
    """Every commanded arm target moves no faster than the robot's own limit (capped by joint_speed_rad_s);
    the Kinova's are dm_control's 36 / 48 deg/s, below the 1.2 rad/s the moves were planned at before."""
    from graspsim.control import phases

    rig = request.getfixturevalue(rig_name)
    scene = rig.scene
    caps = np.minimum(scene.robot.joint_speed_limits_rad_s, AttemptConfig().execution.joint_speed_rad_s)
    targets: list[np.ndarray] = []
    step = phases.ExecutionContext.step

    def recording_step(ctx, monitors=()):
        targets.append(ctx.scene.data.ctrl[ctx.scene.handles.arm_actuators].copy())
        return step(ctx, monitors)

    monkeypatch.setattr(phases.ExecutionContext, "step", recording_step)
    trace, _ = _grasp_box(rig, math.pi / 2, 0.06)
    assert trace.phase_reached == "done"
    dt = scene.model.opt.timestep * AttemptConfig().execution.control_period_steps
    speeds = np.abs(np.diff(np.array(targets), axis=0)) / dt
    assert speeds.max() > 0.5 * caps.min()  # the moves do run near the limit: the check is not vacuous
    assert (speeds <= caps * 1.001).all(), speeds.max(axis=0) / caps


def test_unreachable_pose_is_an_outcome_not_a_crash(ec66_rig):
    scene = ec66_rig.scene
    scene.place(LONG_BOX, 0.05, 0.0, 0.0)
    far = GraspPose((2.0, 2.0, 0.05), 0.0, 0.05, 0.10, 0.05)
    trace = ec66_rig.executor.execute(far, PhaseTimer())
    assert judge(trace, AttemptConfig().scoring).category == "unreachable"
    assert np.isfinite(scene.data.qpos).all()


def test_an_ik_refusal_says_which_rule_the_solution_broke():
    """A pose the arm reaches exactly is still refused when a link would go under the link floor, and the
    refusal names the link, its height and the floor instead of a position error of 0.0000 m."""
    from graspsim.config import ExecutionConfig
    from graspsim.control.ik import IKSolver, top_down_rotation
    from graspsim.robots import get_robot

    robot = get_robot("ec66")
    target, rotation = np.array([0.05, 0.0, 0.10]), top_down_rotation(0.0)
    free = IKSolver(robot, ExecutionConfig()).solve_robust(target, rotation, np.asarray(robot.home_qpos))
    assert free.converged and free.refusal == ""
    strict = IKSolver(robot, ExecutionConfig(ik_min_link_height_m=0.5))
    refused = strict.solve(target, rotation, free.qpos)
    assert not refused.converged
    assert refused.position_error_m < ExecutionConfig().ik_position_tol_m  # converged, yet refused
    name, height = strict.lowest_link()
    assert height < 0.5
    assert refused.refusal == (
        f"the {name} link would be {100 * height:.1f} cm above the desk, below the 50 cm floor for arm links"
    )


def test_an_unreachable_attempt_names_the_waypoint_and_the_refusal(ec66_rig):
    """Oracle attempt 54 of seed 1 on primitives is unreachable: the descent would put the forearm under
    the 6 cm link floor (the journal used to read "position error 0.0000 m")."""
    from graspsim.policy import PolicyRef, load_policy
    from graspsim.protocol import run_attempt

    record = run_attempt(ec66_rig, load_policy(PolicyRef("oracle")), 1, 54)
    assert record["outcome"]["category"] == "unreachable"
    reason = record["outcome"]["measurements"]["ik_failure"]
    assert reason.startswith("descend: at s=0.20 of the line, the forearm link would be ")
    assert reason.endswith("cm above the desk, below the 6 cm floor for arm links")
    assert "position error" not in reason
