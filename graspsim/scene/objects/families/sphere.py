"""Sphere: balls."""

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound

_PALETTE = ((0.95, 0.45, 0.1), (0.9, 0.9, 0.2), (0.2, 0.6, 0.9))


def build(radius: float) -> object:
    return compound([Part("sphere", (radius,), (0.0, 0.0, radius))])


FAMILY = register(
    Family("sphere", "primitive", {"radius": (0.01, 0.06)}, build, (200, 700), (0.6, 1.0), _PALETTE, "ball")
)
