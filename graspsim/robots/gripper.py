"""The parallel-jaw gripper (assets/grippers/parallel/gripper.xml), loaded for attachment to an arm."""

from __future__ import annotations

from dm_control import mjcf

from graspsim.paths import ASSETS_DIR

GRIPPER_XML = ASSETS_DIR / "grippers" / "parallel" / "gripper.xml"
MAX_OPENING_M = 0.085  # two jaws of 42.5 mm travel each

# names inside the gripper model, before the attachment prefix is added
TCP_SITE = "tcp"
JAW_ACTUATOR = "jaw"
JAW_JOINTS = ("left_jaw", "right_jaw")
LEFT_BODY = "left_jaw"
RIGHT_BODY = "right_jaw"


def build_gripper(grip_force_n: float) -> mjcf.RootElement:
    """The gripper with its jaw servo limited to `grip_force_n`, the squeeze on a stalled object."""
    if not grip_force_n > 0:
        raise ValueError(f"grip_force_n must be positive, got {grip_force_n!r}")
    model = mjcf.from_path(str(GRIPPER_XML))
    model.find("actuator", JAW_ACTUATOR).forcerange = [-grip_force_n, grip_force_n]
    return model
