"""Folded umbrella: a long thin cone (the furled canopy) and a handle, lying."""

import math

import trimesh

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Geometry, Part, convex_part, primitive_mesh, quat_about

_PALETTE = ((0.1, 0.1, 0.15), (0.6, 0.1, 0.15), (0.15, 0.3, 0.5))


def build(length: float, radius: float) -> Geometry:
    canopy = trimesh.creation.cone(radius=radius, height=length, sections=24)
    canopy.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    canopy.apply_translation([0.0, 0.0, radius])
    handle = Part("cylinder", (0.7 * radius, 0.06), (-0.06, 0.0, radius), quat_about("y", math.pi / 2))
    solid = trimesh.util.concatenate([canopy, primitive_mesh(handle)])
    return Geometry((convex_part(canopy), handle), solid, solid)


FAMILY = register(
    Family(
        "umbrella",
        "other",
        {"length": (0.22, 0.3), "radius": (0.022, 0.03)},
        build,
        (250, 450),
        (0.6, 0.9),
        _PALETTE,
        "folded umbrella, lying",
    )
)
