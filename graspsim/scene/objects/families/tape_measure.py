"""Tape measure: a rounded case with a belt clip."""

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound

_PALETTE = ((0.95, 0.8, 0.1), (0.2, 0.2, 0.2), (0.85, 0.2, 0.15))


def build(size: float, thickness: float) -> object:
    h = thickness / 2
    r = 0.12 * size
    return compound(
        [
            Part("box", (size / 2 - r, size / 2, h), (0.0, 0.0, h)),
            Part("box", (size / 2, size / 2 - r, h), (0.0, 0.0, h)),
            *(
                Part("cylinder", (r, h), (sx * (size / 2 - r), sy * (size / 2 - r), h))
                for sx in (-1, 1)
                for sy in (-1, 1)
            ),
            Part("box", (0.005, 0.01, 0.003), (size / 2 + 0.005, 0.0, 0.003)),
        ]
    )


FAMILY = register(
    Family(
        "tape_measure",
        "tool",
        {"size": (0.06, 0.075), "thickness": (0.03, 0.04)},
        build,
        (900, 1300),
        (0.6, 0.9),
        _PALETTE,
        "tape measure, lying on its side",
    )
)
