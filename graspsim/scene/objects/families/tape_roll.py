"""Tape roll: an annulus lying flat; the big rolls are wider than the jaw (hard on purpose)."""

import trimesh

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Geometry, mesh_geometry

_PALETTE = ((0.85, 0.75, 0.55), (0.6, 0.6, 0.62), (0.9, 0.85, 0.3))


def build(outer_radius: float, inner_radius: float, width: float) -> Geometry:
    inner_radius = min(inner_radius, outer_radius - 0.006)  # at least a 6 mm wall of tape
    mesh = trimesh.creation.annulus(r_min=inner_radius, r_max=outer_radius, height=width, sections=40)
    mesh.apply_translation([0.0, 0.0, width / 2])
    return mesh_geometry(mesh)


FAMILY = register(
    Family(
        "tape_roll",
        "daily",
        {"outer_radius": (0.03, 0.056), "inner_radius": (0.018, 0.04), "width": (0.018, 0.05)},
        build,
        (900, 1300),
        (0.6, 0.9),
        _PALETTE,
        "roll of adhesive tape, lying flat",
    )
)
