"""Rubik's-style cube."""

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound

_PALETTE = ((0.9, 0.15, 0.15), (0.15, 0.5, 0.9), (0.95, 0.85, 0.1), (0.2, 0.7, 0.3))


def build(size: float) -> object:
    return compound([Part("box", (size / 2,) * 3, (0.0, 0.0, size / 2))])


FAMILY = register(
    Family("rubiks_cube", "other", {"size": (0.054, 0.058)}, build, (500, 700), (0.5, 0.8), _PALETTE, "puzzle cube")
)
