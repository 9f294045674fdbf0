"""Mug: a revolved cup (wall and bottom) with a handle; the cup is decomposed by CoACD."""

import numpy as np
import trimesh

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Geometry, Part, primitive_mesh

_PALETTE = ((0.9, 0.9, 0.88), (0.2, 0.35, 0.6), (0.75, 0.2, 0.2), (0.3, 0.6, 0.4))


def build(radius: float, height: float, wall: float) -> Geometry:
    bottom = max(wall, 0.006)
    profile = np.array(
        [[0.0, 0.0], [radius, 0.0], [radius, height], [radius - wall, height], [radius - wall, bottom], [0.0, bottom]]
    )
    cup = trimesh.creation.revolve(profile, sections=40)
    # the handle: a bar parallel to the wall and two arms joining it, all boxes (convex parts as they are)
    reach, t = 0.022, 0.006
    handle = [
        Part("box", (t / 2, 0.006, 0.32 * height), (radius + reach, 0.0, 0.5 * height)),
        Part("box", (reach / 2 + t / 2, 0.006, t / 2), (radius + reach / 2, 0.0, 0.8 * height)),
        Part("box", (reach / 2 + t / 2, 0.006, t / 2), (radius + reach / 2, 0.0, 0.2 * height)),
    ]
    solid = trimesh.util.concatenate([cup, *(primitive_mesh(p) for p in handle)])
    return Geometry(tuple(handle), solid, solid, decompose=cup)


FAMILY = register(
    Family(
        "mug",
        "daily",
        {"radius": (0.028, 0.045), "height": (0.07, 0.11), "wall": (0.003, 0.006)},
        build,
        (1800, 2400),
        (0.5, 0.8),
        _PALETTE,
        "ceramic mug with a handle",
    )
)
