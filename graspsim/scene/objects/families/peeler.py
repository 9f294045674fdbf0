"""Peeler: a handle and a flat blade frame, lying."""

import math

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound, quat_about

_PALETTE = ((0.2, 0.2, 0.2), (0.3, 0.6, 0.3), (0.8, 0.3, 0.1))


def build(handle_length: float, blade_width: float) -> object:
    r = 0.009
    frame = 0.055
    return compound(
        [
            Part("capsule", (r, handle_length / 2 - r), (-handle_length / 2, 0.0, r), quat_about("y", math.pi / 2)),
            Part("box", (frame / 2, blade_width / 2, 0.003), (frame / 2, 0.0, 0.003)),
        ]
    )


FAMILY = register(
    Family(
        "peeler",
        "tool",
        {"handle_length": (0.09, 0.11), "blade_width": (0.03, 0.045)},
        build,
        (1000, 1500),
        (0.5, 0.8),
        _PALETTE,
        "vegetable peeler, lying",
    )
)
