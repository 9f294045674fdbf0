"""The parallel-jaw gripper (graspsim/assets/grippers/parallel/gripper.xml), loaded for attachment to an arm."""

from __future__ import annotations

from dm_control import mjcf

from graspsim.world import GRIPPER_JAW_JOINTS as JAW_JOINTS
from graspsim.world import GRIPPER_TCP_SITE as TCP_SITE
from graspsim.world import GRIPPER_XML, gripper_facts

# names inside the gripper model, before the attachment prefix is added
JAW_ACTUATOR = "jaw"
OPENING_TENDON = "opening"
LEFT_BODY = "left_jaw"
RIGHT_BODY = "right_jaw"


def build_gripper(grip_force_n: float) -> mjcf.RootElement:
    """The gripper whose drive pushes each jaw with `grip_force_n` once the jaws stall on an object.

    The drive's lowest target lies far enough beyond closed (2 x force / kp) that the servo's force saturates
    at the grip force at every opening, so a thin object is squeezed as hard as a wide one.
    """
    if not grip_force_n > 0:
        raise ValueError(f"grip_force_n must be positive, got {grip_force_n!r}")
    model = mjcf.from_path(str(GRIPPER_XML))
    drive = model.find("actuator", JAW_ACTUATOR)
    drive.forcerange = [-grip_force_n, grip_force_n]
    drive.ctrlrange = [-2.0 * grip_force_n / float(drive.kp), gripper_facts().max_opening_m]
    return model


MAX_OPENING_M = gripper_facts().max_opening_m  # the widest the jaws open, from the MJCF (85 mm)
__all__ = ["GRIPPER_XML", "JAW_JOINTS", "MAX_OPENING_M", "TCP_SITE", "build_gripper", "gripper_facts"]
