"""The Elite EC66-like arm (assets/robots/ec66/ec66.xml) with the parallel gripper on its flange."""

from __future__ import annotations

from dm_control import mjcf

from graspsim.paths import ASSETS_DIR
from graspsim.robots.gripper import build_gripper

EC66_XML = ASSETS_DIR / "robots" / "ec66" / "ec66.xml"
JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")


def build_ec66(grip_force_n: float) -> mjcf.RootElement:
    arm = mjcf.from_path(str(EC66_XML))
    arm.find("site", "flange").attach(build_gripper(grip_force_n))
    return arm
