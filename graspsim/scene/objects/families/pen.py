"""Pen or marker: a barrel with a cap, lying; the thinnest pens are barely pinchable."""

import math

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound, quat_about

_PALETTE = ((0.1, 0.2, 0.7), (0.1, 0.1, 0.1), (0.8, 0.1, 0.1), (0.1, 0.6, 0.2))


def build(radius: float, length: float) -> object:
    along_x = quat_about("y", math.pi / 2)
    cap = 0.3 * length
    return compound(
        [
            Part("cylinder", (radius, (length - cap) / 2), (-cap / 2, 0.0, radius), along_x),
            Part("cylinder", (radius * 1.12, cap / 2), ((length - cap) / 2, 0.0, radius * 1.12), along_x),
        ]
    )


FAMILY = register(
    Family(
        "pen",
        "daily",
        {"radius": (0.004, 0.01), "length": (0.12, 0.15)},
        build,
        (900, 1200),
        (0.5, 0.8),
        _PALETTE,
        "pen or marker, lying",
    )
)
