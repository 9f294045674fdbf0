"""Bottle: a revolved profile (body, shoulder, neck, cap), standing."""

import numpy as np
import trimesh

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Geometry, mesh_geometry

_PALETTE = ((0.2, 0.5, 0.3), (0.35, 0.6, 0.85), (0.85, 0.85, 0.9), (0.6, 0.3, 0.15))


def build(radius: float, height: float, neck_radius: float) -> Geometry:
    shoulder = 0.68 * height
    neck = 0.85 * height
    profile = np.array(
        [[0.0, 0.0], [radius, 0.0], [radius, shoulder], [neck_radius, neck], [neck_radius, height], [0.0, height]]
    )
    mesh = trimesh.creation.revolve(profile, sections=40)
    return mesh_geometry(mesh)


FAMILY = register(
    Family(
        "bottle",
        "daily",
        {"radius": (0.025, 0.038), "height": (0.14, 0.22), "neck_radius": (0.01, 0.016)},
        build,
        (150, 400),
        (0.5, 0.8),
        _PALETTE,
        "plastic bottle, standing (light: nearly empty)",
    )
)
