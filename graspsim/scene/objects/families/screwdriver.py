"""Screwdriver: a thick handle and a thin shaft, lying."""

import math

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound, quat_about

_PALETTE = ((0.85, 0.2, 0.1), (0.95, 0.8, 0.1), (0.1, 0.3, 0.7))


def build(handle_radius: float, handle_length: float, shaft_length: float) -> object:
    along_x = quat_about("y", math.pi / 2)
    shaft_r = 0.003
    return compound(
        [
            Part("cylinder", (handle_radius, handle_length / 2), (-handle_length / 2, 0.0, handle_radius), along_x),
            Part("cylinder", (shaft_r, shaft_length / 2), (shaft_length / 2, 0.0, handle_radius), along_x),
        ]
    )


FAMILY = register(
    Family(
        "screwdriver",
        "tool",
        {"handle_radius": (0.011, 0.017), "handle_length": (0.08, 0.1), "shaft_length": (0.07, 0.12)},
        build,
        (700, 1200),
        (0.6, 0.9),
        _PALETTE,
        "screwdriver, lying",
    )
)
