"""Bowl: a revolved shell; most are wider than the jaw, hard on purpose (only the rim could be pinched)."""

import numpy as np
import trimesh

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Geometry, mesh_geometry

_PALETTE = ((0.95, 0.95, 0.92), (0.7, 0.5, 0.3), (0.3, 0.45, 0.7))


def build(radius: float, depth: float, wall: float) -> Geometry:
    angles = np.linspace(0.0, np.pi / 2, 10)
    outer = np.column_stack([0.35 * radius + 0.65 * radius * np.sin(angles), depth * (1 - np.cos(angles))])
    inner = outer[::-1] * [1.0, 1.0] + [-wall, wall]
    profile = np.vstack([[0.0, 0.0], outer, inner, [0.0, wall]])
    profile[:, 1] = np.clip(profile[:, 1], 0.0, depth)
    mesh = trimesh.creation.revolve(profile, sections=40)
    return mesh_geometry(mesh)


FAMILY = register(
    Family(
        "bowl",
        "daily",
        {"radius": (0.035, 0.08), "depth": (0.035, 0.06), "wall": (0.003, 0.006)},
        build,
        (1800, 2400),
        (0.5, 0.8),
        _PALETTE,
        "round bowl",
    )
)
