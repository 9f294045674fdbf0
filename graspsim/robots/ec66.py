"""The Elite EC66-like arm (graspsim/assets/robots/ec66/ec66.xml) with the parallel gripper on its flange."""

from __future__ import annotations

from dm_control import mjcf

from graspsim.paths import ASSETS_DIR
from graspsim.robots.gripper import build_gripper

EC66_XML = ASSETS_DIR / "robots" / "ec66" / "ec66.xml"
JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
# the joints' rated top speeds, rad/s, from Elite Robots' own EC66 description (the Elite-Robots/ROS
# repository's elite_description/urdf/ec66_description.urdf, velocity limits): 2.62 (150 deg/s) on J1-J2,
# 3.32 on J3, 4.54 on J4-J6; all above ExecutionConfig.joint_speed_rad_s, which therefore governs the EC66
JOINT_SPEED_LIMITS_RAD_S = (2.62, 2.62, 3.32, 4.54, 4.54, 4.54)


def build_ec66(grip_force_n: float) -> mjcf.RootElement:
    arm = mjcf.from_path(str(EC66_XML))
    arm.find("site", "flange").attach(build_gripper(grip_force_n))
    return arm
