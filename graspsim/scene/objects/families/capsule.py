"""Capsule: a rounded rod lying on its side."""

import math

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound, quat_about

_PALETTE = ((0.3, 0.5, 0.8), (0.8, 0.3, 0.5))


def build(radius: float, length: float) -> object:
    return compound([Part("capsule", (radius, length / 2), (0.0, 0.0, radius), quat_about("y", math.pi / 2))])


FAMILY = register(
    Family(
        "capsule",
        "primitive",
        {"radius": (0.008, 0.035), "length": (0.02, 0.15)},
        build,
        (300, 800),
        (0.6, 1.0),
        _PALETTE,
        "rod with round ends, lying (length between centres)",
    )
)
