"""Comb: a spine with a row of teeth, lying flat: thinner than the pads can pinch (hard on purpose)."""

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound

_PALETTE = ((0.1, 0.1, 0.1), (0.8, 0.5, 0.6), (0.4, 0.3, 0.2))


def build(length: float, width: float, thickness: float) -> object:
    spine_w = 0.35 * width
    parts = [Part("box", (length / 2, spine_w / 2, thickness / 2), (0.0, width / 2 - spine_w / 2, thickness / 2))]
    teeth = int(length / 0.004)
    tooth_l = width - spine_w
    for i in range(teeth):
        x = -length / 2 + (i + 0.5) * length / teeth
        parts.append(
            Part("box", (0.0009, tooth_l / 2, thickness / 2 * 0.8), (x, -width / 2 + tooth_l / 2, thickness / 2 * 0.8))
        )
    return compound(parts)


FAMILY = register(
    Family(
        "comb",
        "daily",
        {"length": (0.12, 0.18), "width": (0.03, 0.045), "thickness": (0.003, 0.005)},
        build,
        (1000, 1300),
        (0.5, 0.8),
        _PALETTE,
        "hair comb, lying flat",
    )
)
