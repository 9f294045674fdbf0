"""The world every scene shares, in one place: the desk, where objects go, the robot's and cameras' mounts.

World frame: the desk top is z = 0 and the work area's centre the origin; the robot stands on the desk at
its near edge (y < 0) facing +y; a fixed camera hangs above the origin looking straight down (Cornell-like).
graspsim/assets/scenes/tabletop.xml is the desk, floor and lights; graspsim/scene/tabletop.py sizes it from here.

Three areas, from large to small:

- the **desk** (`DESK_HALF_XY` about `DESK_CENTRE_XY`): the physical top, 1.2 x 1.05 m.  It covers every
  fixed camera preset's footprint at desk height (femto_w 0.89 x 0.80 m, kinect_v1 0.85 x 0.64 m, kinect_v2
  0.98 x 0.81 m from 0.70 m) with margin, so the frame sees desk, not floor (as in the papers' set-ups), and
  reaches 0.15 m behind the robot's base, which is bolted to it as a desk-mounted arm is;
- the **work area** (`WORK_AREA_HALF_XY`): the region policies are told about (`meta["workspace_px"]`), the
  square the map adapter crops around, and where an object counts as "on the table";
- the **object area** (`OBJECT_AREA_XY`, `CLUTTER_AREA_XY` for a pile): where objects' centres are placed,
  all of it in reach.

Gripper facts (maximum opening, TCP offset, palm and fingertip heights, pad size) are read from the
gripper's MJCF, not copied into Python: see `gripper_facts`.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from graspsim.paths import ASSETS_DIR

if TYPE_CHECKING:
    from graspsim.sensors.observation import Observation

DESK_TOP_Z = 0.0
DESK_CENTRE_XY = (0.0, -0.075)
DESK_HALF_XY = (0.60, 0.525)  # x from -0.60 to 0.60, y from -0.60 (behind the robot) to 0.45
DESK_THICKNESS_M = 0.03
DESK_HEIGHT_M = 0.75  # the floor is at z = -DESK_HEIGHT_M
DESK_LEG_HALF_WIDTH_M = 0.025
DESK_LEG_INSET_M = 0.05  # a leg's centre from the desk top's edges
TABLETOP_XML = ASSETS_DIR / "scenes" / "tabletop.xml"
WORK_AREA_HALF_XY = (0.30, 0.25)
OBJECT_AREA_XY = ((-0.20, 0.20), (-0.15, 0.15))
CLUTTER_AREA_XY = ((-0.12, 0.12), (-0.09, 0.09))

ROBOT_BASE_POS = (0.0, -0.45, 0.0)  # on the desk top, 0.15 m in from its near edge
ROBOT_BASE_YAW = math.pi / 2  # the arm's +x (its reach at joint 1 = 0) points along world +y

FIXED_CAMERA_POS = (0.0, 0.0, 0.70)  # overhead, looking straight down at the work area's centre
SIDE_CAMERA_EYE = (0.85, 0.55, 0.50)  # the viewer's camera of `graspsim show`
SIDE_CAMERA_TARGET = (0.0, -0.10, 0.18)
# wrist mount, in the gripper body's frame: on the housing's side, looking along the approach axis, 5 cm off
# it so the fingers stay out of view
WRIST_CAMERA_POS = (0.0, -0.05, 0.075)
# where the eye-in-hand camera captures from: above the desk centre, high enough to see the work area
WRIST_OBSERVATION_CAMERA_POS = (0.0, 0.0, 0.62)

# parked objects: rows of ten, 0.5 m apart so no two ever touch, far below and beside the desk
PARK_ORIGIN = (2.0, -2.0, -0.4)


def capture_height_m(mount: str) -> float:
    """How high above the desk top the camera captures, looking straight down: the fixed mount's height, or
    the wrist camera's in the observation pose the arm moves to first."""
    heights = {"fixed": FIXED_CAMERA_POS[2], "wrist": WRIST_OBSERVATION_CAMERA_POS[2]}
    if mount not in heights:
        raise ValueError(f"unknown mount {mount!r}; known: {', '.join(heights)}")
    return heights[mount] - DESK_TOP_Z


def on_work_area(x: float, y: float, z: float) -> bool:
    """Whether a point (an object's centre of mass) is above the desk top inside the work area."""
    hx, hy = WORK_AREA_HALF_XY
    return bool(z > DESK_TOP_Z and abs(x) < hx and abs(y) < hy)


def work_area_corners() -> list[tuple[float, float, float]]:
    """The work area's four corners on the desk top (world metres)."""
    hx, hy = WORK_AREA_HALF_XY
    return [(sx * hx, sy * hy, DESK_TOP_Z) for sx in (-1, 1) for sy in (-1, 1)]


def square_side_px(box: Sequence[float], width: int, height: int) -> int:
    """The side of the table crop's square around a work-area box: its longer side, no larger than the image."""
    u_min, v_min, u_max, v_max = box
    side = int(round(max(u_max - u_min, v_max - v_min))) + 1
    return max(8, min(side, height, width))


def view_at_scale_px(obs: Observation, metres: float) -> list[float]:
    """A square box of `metres` on the desk plane around where the camera's axis meets it, in the image's pixels
    (it may reach past the border): closed loop's re-renders carry it as meta["view_px"], so a network's table
    crop shows the desk at the first observation's scale however near the wrist camera has come."""
    camera = obs.T_world_cam[:3, 3]
    axis = obs.T_world_cam[:3, 2]
    reach = (DESK_TOP_Z - camera[2]) / axis[2] if axis[2] < -1e-6 else 0.0
    u, v, depth = obs.project((camera + reach * axis)[None])[0]
    half = 0.5 * metres * float(obs.K[0, 0]) / max(float(depth), 1e-6)
    return [float(u - half), float(v - half), float(u + half), float(v + half)]


def work_area_px(obs: Observation) -> list[float]:
    """The work area's bounding box in an observation's image, [u_min, v_min, u_max, v_max] pixels, clipped to
    the image: what every observation carries as meta["workspace_px"]."""
    uv = obs.project(np.array(work_area_corners()))[:, :2]
    lo = np.clip(uv.min(axis=0), 0, [obs.width - 1, obs.height - 1])
    hi = np.clip(uv.max(axis=0), 0, [obs.width - 1, obs.height - 1])
    return [float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])]


GRIPPER_XML = ASSETS_DIR / "grippers" / "parallel" / "gripper.xml"
GRIPPER_TCP_SITE = "tcp"
GRIPPER_JAW_JOINTS = ("left_jaw", "right_jaw")


GRIPPER_JAW_BODY = "left_jaw"
GRIPPER_FINGER_GEOM = "left_finger"
GRIPPER_PAD_CLASS = "pad"


@dataclass(frozen=True)
class GripperFacts:
    """What the rest of graspsim needs to know about the gripper, read from its MJCF once.

    Heights are along the approach axis (the gripper body's +z, pointing down at a grasp), from the TCP.
    """

    max_opening_m: float  # both jaws' travel: the jaw joint's range, twice
    tcp_pos: tuple[float, float, float]  # the "tcp" site in the gripper body's frame
    palm_above_tcp_m: float  # the palm's underside, where the jaws hang from, over the TCP
    fingertip_below_tcp_m: float  # the fingers' lowest point under the TCP
    pad_half_size: tuple[float, float, float]  # one pad box's half sizes (thickness, width, height)

    @property
    def tcp_offset(self) -> np.ndarray:
        return np.asarray(self.tcp_pos, dtype=float)


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split())


def _named(root: ET.Element, tag: str, name: str) -> ET.Element:
    return next(el for el in root.iter(tag) if el.get("name") == name)


def _class_default(root: ET.Element, class_name: str, tag: str, attribute: str) -> str:
    default = next(el for el in root.iter("default") if el.get("class") == class_name)
    return default.find(tag).get(attribute)


@functools.cache
def gripper_facts() -> GripperFacts:
    """Opening, TCP and finger geometry from graspsim/assets/grippers/parallel/gripper.xml (no copies in Python)."""
    root = ET.parse(GRIPPER_XML).getroot()
    tcp = _floats(_named(root, "site", GRIPPER_TCP_SITE).get("pos", "0 0 0"))
    jaw = _named(root, "joint", GRIPPER_JAW_JOINTS[0])
    low, high = _floats(jaw.get("range") or _class_default(root, jaw.get("class"), "joint", "range"))
    jaw_z = _floats(_named(root, "body", GRIPPER_JAW_BODY).get("pos"))[2]
    finger = _named(root, "geom", GRIPPER_FINGER_GEOM)
    fingertip_z = jaw_z + _floats(finger.get("pos"))[2] + _floats(finger.get("size"))[2]
    pad = _floats(_class_default(root, GRIPPER_PAD_CLASS, "geom", "size"))
    return GripperFacts(
        max_opening_m=round(2 * (high - low), 6),
        tcp_pos=(tcp[0], tcp[1], tcp[2]),
        palm_above_tcp_m=round(tcp[2] - jaw_z, 6),
        fingertip_below_tcp_m=round(fingertip_z - tcp[2], 6),
        pad_half_size=(pad[0], pad[1], pad[2]),
    )
