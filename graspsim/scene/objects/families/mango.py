"""Mango (replica): an elongated, flattened lumpy ellipsoid, lying; nearly convex."""

from graspsim.scene.objects.families.fruit_shape import lumpy_sphere
from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import mesh_geometry

_PALETTE = ((0.95, 0.7, 0.15), (0.7, 0.75, 0.2), (0.9, 0.45, 0.15))


def build(length: float, width: float) -> object:
    return mesh_geometry(lumpy_sphere((length / 2, width / 2, 0.4 * width), 0.03, 37), convex=True)


FAMILY = register(
    Family(
        "mango",
        "fruit",
        {"length": (0.09, 0.12), "width": (0.06, 0.075)},
        build,
        (800, 1000),
        (0.5, 0.8),
        _PALETTE,
        "mango replica",
    )
)
