"""Baseline policies: the oracle (an upper bound from ground truth) and random (a floor)."""

from __future__ import annotations

import math

import numpy as np

from graspsim import GraspPrediction, Observation
from graspsim.toolkit import grasp_across, gripper_max_opening_m, robust_depth, surface_depth, workspace_box


def _image_grasp(
    obs: Observation, centre: np.ndarray, direction: np.ndarray, opening_m: float, z: float, quality: float = 1.0
) -> GraspPrediction:
    """A world grasp (centre xy, closing direction, opening) as an image rectangle whose centre pixel sees
    the surface straight above the centre xy.

    The camera's ray through a pixel meets the first surface it hits (a mug's inside bottom, not its rim), so
    the pixel is found by fixed-point iteration on the height of that surface, starting from z."""
    top = z
    for _ in range(4):
        u, v, _ = obs.project(np.array([[centre[0], centre[1], z]]))[0]
        if not (0 <= u <= obs.width - 1 and 0 <= v <= obs.height - 1):
            break
        d = robust_depth(obs.depth, u, v)
        if not math.isfinite(d):
            break
        z = float(np.clip(obs.back_project(u, v, d)[2], 0.0, top))  # another object or the floor: stay sane
    c = np.array([centre[0], centre[1], z])
    half = 0.5 * opening_m * np.array([direction[0], direction[1], 0.0])
    pts = obs.project(np.stack([c, c + half, c - half]))
    return grasp_across(pts[0], pts[1], pts[2], quality)


class OraclePolicy:
    """Through the centre of mass, across the narrowest horizontal extent, opening = extent + margin.

    Reads the target's true footprint from obs.meta["ground_truth"], which an observation carries only for
    policies that declare needs = {"ground_truth"}.
    """

    name = "oracle"
    needs = frozenset({"ground_truth"})
    inputs = "depth"  # the surface under the grasp centre comes from depth; no RGB is rendered for it

    def __init__(self, margin_m: float = 0.02, angle_steps: int = 180) -> None:
        self.margin_m = margin_m
        self.angle_steps = angle_steps

    def narrowest(self, gt: dict) -> tuple[float, float]:
        """The world angle across which the target's footprint is narrowest, and that extent (m)."""
        footprint = np.asarray(gt["footprint_world"], dtype=float)
        angles = np.linspace(0.0, np.pi, self.angle_steps, endpoint=False)
        extents = np.ptp(footprint @ np.stack([np.cos(angles), np.sin(angles)], axis=0), axis=0)
        best = int(np.argmin(extents))
        return float(angles[best]), float(extents[best])

    def predict(self, obs: Observation) -> GraspPrediction:
        gt = obs.meta["ground_truth"]
        angle, extent = self.narrowest(gt)
        direction = np.array([np.cos(angle), np.sin(angle)])
        com = np.asarray(gt["com"], dtype=float)
        return _image_grasp(obs, com[:2], direction, extent + self.margin_m, float(gt["top_z"]))


class SpoiledOraclePolicy(OraclePolicy):
    """The oracle's grasp spoiled on purpose, by a known amount along each axis: the benchmark's own probe of
    how its score responds to grasp error (the kind of error a network makes).

    rotation_deg turns the closing direction; shift_m moves the centre in a direction drawn from the
    attempt's rng_seed (so every attempt of a protocol is spoiled differently, and reproducibly);
    opening_error_m widens (> 0) or narrows (< 0) the opening.
    """

    name = "oracle-spoiled"

    def __init__(
        self, rotation_deg: float = 0.0, shift_m: float = 0.0, opening_error_m: float = 0.0, margin_m: float = 0.02
    ) -> None:
        super().__init__(margin_m=margin_m)
        self.rotation_rad = math.radians(rotation_deg)
        self.shift_m = shift_m
        self.opening_error_m = opening_error_m

    def predict(self, obs: Observation) -> GraspPrediction:
        gt = obs.meta["ground_truth"]
        narrowest_angle, extent = self.narrowest(gt)
        angle = narrowest_angle + self.rotation_rad
        heading = np.random.default_rng(obs.meta.get("rng_seed", 0)).uniform(0.0, 2.0 * np.pi)
        centre = np.asarray(gt["com"], dtype=float)[:2] + self.shift_m * np.array([np.cos(heading), np.sin(heading)])
        opening = max(0.005, extent + self.margin_m + self.opening_error_m)
        direction = np.array([np.cos(angle), np.sin(angle)])
        return _image_grasp(obs, centre, direction, opening, float(gt["top_z"]))


class RandomPolicy:
    """Uniform centre over the table area in the image, uniform angle, uniform opening up to the maximum."""

    name = "random"
    inputs = "depth"  # the table's depth sets the width scale; no RGB is rendered for it

    def __init__(self, max_opening_m: float | None = None) -> None:
        self.max_opening_m = gripper_max_opening_m() if max_opening_m is None else max_opening_m

    def predict(self, obs: Observation) -> GraspPrediction:
        rng = np.random.default_rng(obs.meta.get("rng_seed", 0))
        u0, v0, u1, v1 = workspace_box(obs)
        u, v = rng.uniform(u0, u1), rng.uniform(v0, v1)
        angle = rng.uniform(-math.pi / 2, math.pi / 2)
        table_depth = surface_depth(obs)
        if not math.isfinite(table_depth):
            table_depth = 0.7  # no reading at all: a nominal camera height, so the width stays finite
        max_width_px = self.max_opening_m * obs.K[0, 0] / table_depth
        width = rng.uniform(0.05, 1.0) * max_width_px
        return GraspPrediction(float(u), float(v), float(angle), float(width), 0.0)
