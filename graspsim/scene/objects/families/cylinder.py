"""Cylinder: standing on its base (cans, pucks, rods)."""

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound

_PALETTE = ((0.75, 0.75, 0.8), (0.55, 0.3, 0.7), (0.15, 0.15, 0.15), (0.85, 0.4, 0.2))


def build(radius: float, height: float) -> object:
    return compound([Part("cylinder", (radius, height / 2), (0.0, 0.0, height / 2))])


FAMILY = register(
    Family(
        "cylinder",
        "primitive",
        {"radius": (0.008, 0.06), "height": (0.01, 0.2)},
        build,
        (300, 800),
        (0.6, 1.0),
        _PALETTE,
        "upright cylinder",
    )
)
