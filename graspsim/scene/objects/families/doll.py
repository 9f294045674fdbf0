"""Doll-like figure: torso, head, arms and legs as primitives, lying on its back."""

import math

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound, quat_about

_PALETTE = ((0.95, 0.75, 0.65), (0.6, 0.3, 0.6), (0.3, 0.5, 0.8))


def build(height: float, girth: float) -> object:
    along_x = quat_about("y", math.pi / 2)
    r = girth / 2
    torso = 0.38 * height
    head = 0.11 * height
    limb_r = 0.35 * r
    leg = 0.38 * height
    arm = 0.3 * height
    return compound(
        [
            Part("capsule", (r, torso / 2 - r), (0.0, 0.0, r), along_x),
            Part("sphere", (head,), (torso / 2 + head, 0.0, head)),
            *(
                Part(
                    "capsule", (limb_r, leg / 2 - limb_r), (-torso / 2 - leg / 2 + limb_r, s * 0.5 * r, limb_r), along_x
                )
                for s in (-1, 1)
            ),
            *(
                Part("capsule", (limb_r, arm / 2 - limb_r), (0.05 * torso, s * (r + limb_r + 0.002), limb_r), along_x)
                for s in (-1, 1)
            ),
        ]
    )


FAMILY = register(
    Family(
        "doll",
        "other",
        {"height": (0.16, 0.24), "girth": (0.03, 0.042)},
        build,
        (500, 900),
        (0.7, 1.0),
        _PALETTE,
        "doll-like figure, lying on its back",
    )
)
