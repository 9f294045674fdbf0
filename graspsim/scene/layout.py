"""Layouts: where an attempt's objects go, drawn from the attempt's random generator."""

from __future__ import annotations

import numpy as np

from graspsim.scene.tabletop import WORKSPACE_XY


def sample_single_pose(rng: np.random.Generator) -> tuple[float, float, float]:
    """`single` layout: one object uniformly inside the workspace (in view and in reach), random yaw."""
    (x0, x1), (y0, y1) = WORKSPACE_XY
    x = rng.uniform(x0, x1)
    y = rng.uniform(y0, y1)
    yaw = rng.uniform(-np.pi, np.pi)
    return float(x), float(y), float(yaw)
