"""Knife: a thin blade and a thicker handle, lying flat."""

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Part, compound

_PALETTE = ((0.15, 0.15, 0.15), (0.5, 0.3, 0.15), (0.85, 0.2, 0.2))


def build(blade_length: float, handle_length: float, width: float) -> object:
    handle_t = 0.016
    return compound(
        [
            Part("box", (handle_length / 2, width / 2, handle_t / 2), (-handle_length / 2, 0.0, handle_t / 2)),
            Part("box", (blade_length / 2, 0.8 * width / 2, 0.0015), (blade_length / 2, 0.0, 0.0015)),
        ]
    )


FAMILY = register(
    Family(
        "knife",
        "tool",
        {"blade_length": (0.09, 0.13), "handle_length": (0.09, 0.11), "width": (0.018, 0.025)},
        build,
        (1500, 3000),
        (0.5, 0.7),
        _PALETTE,
        "table knife, lying flat",
    )
)
