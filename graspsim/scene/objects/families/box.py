"""Box: a cuboid lying on its largest face."""

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound

_PALETTE = ((0.8, 0.2, 0.2), (0.2, 0.55, 0.85), (0.95, 0.75, 0.15), (0.3, 0.7, 0.35))


def build(x: float, y: float, z: float) -> object:
    return compound([Part("box", (x / 2, y / 2, z / 2), (0.0, 0.0, z / 2))])


FAMILY = register(
    Family(
        "box",
        "primitive",
        {"x": (0.015, 0.15), "y": (0.015, 0.15), "z": (0.008, 0.12)},
        build,
        (300, 800),
        (0.6, 1.0),
        _PALETTE,
        "cuboid (full extents x, y, z)",
    )
)
