"""The floating-gripper trial labels grasps as the arm's physics does: fits succeed, misses and strikes fail."""

from __future__ import annotations

import math

import pytest

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.control.trace import PhaseTimer
from graspsim.dataset.floating import FloatingGripperRig, TrialResult
from graspsim.grasp import GraspPose
from graspsim.protocol import Rig
from graspsim.scoring import judge
from graspsim.world import DESK_TOP_Z

LONG_BOX = "box_long_120x40x50"  # 120 x 40 x 50 mm: longer than the 85 mm opening
BOX_AT = (0.05, 0.0, 0.0)  # long side along world x
BOX_MID_Z = DESK_TOP_Z + 0.025  # half the box's 50 mm height


@pytest.fixture(scope="module")
def floating() -> FloatingGripperRig:
    return FloatingGripperRig(AttemptConfig())


def _box_pose(yaw: float, opening: float, dy: float = 0.0) -> GraspPose:
    """A grasp at the box's mid-height, `dy` beside its centre across its 40 mm side."""
    return GraspPose((BOX_AT[0], BOX_AT[1] + dy, BOX_MID_Z), yaw, opening, 0.10, DESK_TOP_Z + 0.05)


def test_short_side_succeeds(floating: FloatingGripperRig) -> None:
    result = floating.trial(LONG_BOX, BOX_AT, _box_pose(math.pi / 2, 0.06))  # jaws close along y: across 40 mm
    assert result.success and result.category == "success", result
    assert 0.035 < result.close_opening_m < 0.045  # the jaws stalled on the 40 mm box
    assert result.measurements["lift_height_m"] >= AttemptConfig().scoring.lift_height_m
    assert result.steps > 0 and math.isclose(result.sim_time_s, result.steps * 0.002, rel_tol=1e-6)


def test_long_side_fails(floating: FloatingGripperRig) -> None:
    """Turned 90 degrees the 120 mm side cannot fit in 85 mm: the fingertips land on the box's top, which the
    arm's rules call a collision (tests/test_physics.py), not a miss."""
    result = floating.trial(LONG_BOX, BOX_AT, _box_pose(0.0, 0.06))
    assert not result.success
    assert result.category == "collision", result
    assert result.reason in ("collision-stop", "collision-target"), result


def test_grasp_beside_the_object_misses(floating: FloatingGripperRig) -> None:
    """5 cm beside the box's 20 mm half width: the jaws close on air."""
    result = floating.trial(LONG_BOX, BOX_AT, _box_pose(math.pi / 2, 0.06, dy=0.02 + 0.05))
    assert not result.success
    assert result.category == "missed", result
    assert result.close_opening_m < 0.005  # closed on nothing


def test_trials_are_deterministic(floating: FloatingGripperRig) -> None:
    """The same inputs give the same result, whatever ran on the rig in between."""
    pose = _box_pose(math.pi / 2, 0.06)
    first = floating.trial(LONG_BOX, BOX_AT, pose)
    floating.trial("sphere_ball_40", (-0.1, 0.05, 0.3), GraspPose((-0.1, 0.05, 0.02), 0.0, 0.04, 0.1, 0.04))
    again = floating.trial(LONG_BOX, BOX_AT, pose)
    assert isinstance(first, TrialResult)
    assert first == again
    assert first.measurements == again.measurements


# oracle poses of `graspsim run --policy oracle --seed 0` (run_attempt's record `pose` and `scenario.placement`),
# and spoiled ones (shifted along the closing line, too narrow) whose arm verdict is a failure
_PRIMITIVES = [
    ("cylinder_rod_30x80", (-0.04715, 0.01432, -0.55645), (-0.047159, 0.014307, 0.06), -1.047198, 0.049851, 0.08),
    ("box_flat_80x50x25", (-0.03054, 0.03918, -1.32337), (-0.030535, 0.039182, 0.024), 0.244346, 0.070247, 0.024),
    ("box_cube_45", (0.05478, -0.06906, -2.88415), (0.054775, -0.069051, 0.025), -1.308997, 0.065183, 0.045),
]
_HOUSEHOLD = [
    ("mug_white", (0.05478, -0.06906, -2.88415), (0.054773, -0.069048, 0.064), 1.43117, 0.085, 0.006),
    ("banana", (-0.04715, 0.01432, -0.55645), (-0.043551, 0.020071, 0.024), 1.012291, 0.063777, 0.035),
    ("hair_comb", (-0.03054, 0.03918, -1.32337), (-0.030535, 0.039182, 0.024), 0.244346, 0.05546, 0.002),
]


def _shifted(case: tuple, along_m: float) -> tuple:
    """The case's grasp moved along its closing line, so one fingertip comes down on the object."""
    obj, placement, (x, y, z), yaw, opening, surface = case
    return obj, placement, (x + along_m * math.cos(yaw), y + along_m * math.sin(yaw), z), yaw, opening, surface


def _agree(rig: Rig, floating: FloatingGripperRig, case: tuple) -> tuple[str, str]:
    """The arm's and the floating gripper's category for the same placement and pose."""
    obj, placement, position, yaw, opening, surface = case
    pose = GraspPose(position, yaw, opening, 0.10, surface)
    rig.scene.place(obj, *placement)
    arm = judge(rig.executor.execute(pose, PhaseTimer()), rig.config.scoring)
    return arm.category, floating.trial(obj, placement, pose).category


def test_labels_agree_with_the_arm_on_primitives(ec66_rig: Rig, floating: FloatingGripperRig) -> None:
    cases = [*_PRIMITIVES[:2], _shifted(_PRIMITIVES[2], 0.03)]
    verdicts = [_agree(ec66_rig, floating, case) for case in cases]
    assert [arm == "success" for arm, _ in verdicts] == [True, True, False]  # positives and a negative
    assert all((arm == "success") == (fl == "success") for arm, fl in verdicts), verdicts


@pytest.mark.slow  # household30 compiled, arm and floating gripper
def test_labels_agree_with_the_arm_on_household30() -> None:
    config = AttemptConfig(scene=SceneConfig(objects="household30"))
    ids = [case[0] for case in _HOUSEHOLD]
    rig, floating = Rig(config, object_ids=ids), FloatingGripperRig(config, object_ids=ids)
    verdicts = [_agree(rig, floating, case) for case in _HOUSEHOLD]
    assert [arm == "success" for arm, _ in verdicts] == [True, True, False]
    assert all((arm == "success") == (fl == "success") for arm, fl in verdicts), verdicts


def test_pressing_the_desk_is_a_desk_collision(floating: FloatingGripperRig) -> None:
    """Beside the box with the TCP at the desk top, the fingertips are driven 2 cm into the desk."""
    result = floating.trial(LONG_BOX, BOX_AT, GraspPose((BOX_AT[0], 0.15, DESK_TOP_Z), 0.0, 0.06, 0.10, DESK_TOP_Z))
    assert not result.success
    assert (result.category, result.reason) == ("collision", "collision-desk"), result
