"""A small toolkit for policy writers: the image and geometry helpers graspsim's own policies share.

Public so that a user's policy need not copy them: angle wrapping, robust depth under a pixel, back-projection
of pixels to camera or world points, the work area's box in the image, a grasp rectangle between two image
points, and the few facts of the set-up a policy may use (the gripper's maximum opening, the object families,
where a built-in network's checkpoint lives).  It imports neither torch nor MuJoCo.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from graspsim.grasp import GraspPrediction, robust_depth, wrap_angle
from graspsim.paths import WEIGHTS_DIR
from graspsim.sensors.observation import Observation

__all__ = [
    "camera_points",
    "checkpoint_path",
    "grasp_across",
    "gripper_max_opening_m",
    "object_families",
    "robust_depth",
    "surface_depth",
    "workspace_box",
    "workspace_mask",
    "world_points",
    "wrap_angle",
]

def workspace_box(obs: Observation) -> tuple[float, float, float, float]:
    """The work area's bounding box in the image, (u_min, v_min, u_max, v_max) pixels, clipped to the image;
    the whole image when the observation does not carry meta["workspace_px"]."""
    u0, v0, u1, v1 = (float(x) for x in obs.meta.get("workspace_px", (0, 0, obs.width - 1, obs.height - 1)))
    return max(u0, 0.0), max(v0, 0.0), min(u1, obs.width - 1.0), min(v1, obs.height - 1.0)


def workspace_mask(obs: Observation) -> np.ndarray:
    """Bool (H, W): the pixels of workspace_box (its corners rounded to whole pixels)."""
    u0, v0, u1, v1 = (int(round(x)) for x in workspace_box(obs))
    mask = np.zeros((obs.height, obs.width), dtype=bool)
    mask[v0 : v1 + 1, u0 : u1 + 1] = True
    return mask


def camera_points(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W, 3) camera-frame point of every pixel (OpenCV axes, metres); pixels without depth are zeros."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    z = depth.astype(np.float64)
    return np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)


def world_points(obs: Observation, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(N, 3) world points of the pixels (rows, cols) at their depth: Observation.back_project, vectorised."""
    z = obs.depth[rows, cols].astype(np.float64)
    fx, fy, cx, cy = obs.K[0, 0], obs.K[1, 1], obs.K[0, 2], obs.K[1, 2]
    cam = np.column_stack([(cols - cx) / fx * z, (rows - cy) / fy * z, z])
    return cam @ obs.T_world_cam[:3, :3].T + obs.T_world_cam[:3, 3]


def surface_depth(obs: Observation) -> float:
    """Median of the valid depth readings: the distance to the surface that fills most of the frame (the desk);
    NaN with no reading at all."""
    valid = obs.depth[obs.depth > 0]
    return float(np.median(valid)) if valid.size else math.nan


def grasp_across(
    centre: Sequence[float], end_a: Sequence[float], end_b: Sequence[float], quality: float = 1.0
) -> GraspPrediction:
    """The image grasp centred at `centre` whose jaws close along the segment end_a - end_b (pixels): its
    angle wrapped to (-pi/2, pi/2], its width the segment's length."""
    du, dv = float(end_a[0]) - float(end_b[0]), float(end_a[1]) - float(end_b[1])
    angle = wrap_angle(math.atan2(dv, du))
    return GraspPrediction(float(centre[0]), float(centre[1]), angle, math.hypot(du, dv), quality)


def gripper_max_opening_m() -> float:
    """The parallel gripper's widest opening (both jaws' travel), read from its MJCF."""
    from graspsim.world import gripper_facts

    return gripper_facts().max_opening_m


@functools.cache
def object_families() -> tuple[str, ...]:
    """The names of graspsim's object families, sorted: the classes a class protocol may ask for."""
    from graspsim.scene.objects.families import FAMILIES

    return tuple(sorted(FAMILIES))


def checkpoint_path(name: str) -> Path:
    """Where the trained checkpoint of the built-in network `name` lives: graspsim/assets/weights/NAME.pt."""
    return WEIGHTS_DIR / f"{name}.pt"
