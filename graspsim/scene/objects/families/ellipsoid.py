"""Ellipsoid: resting on its shortest axis (rz = flatness x the smaller of rx, ry), so it lies still."""

from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import Geometry, Part, compound

_PALETTE = ((0.6, 0.8, 0.3), (0.8, 0.6, 0.3))


def build(rx: float, ry: float, flatness: float) -> Geometry:
    rz = flatness * min(rx, ry)
    return compound([Part("ellipsoid", (rx, ry, rz), (0.0, 0.0, rz))])


FAMILY = register(
    Family(
        "ellipsoid", "primitive", {"rx": (0.015, 0.06), "ry": (0.015, 0.06), "flatness": (0.3, 0.9)}, build,
        (300, 800), (0.6, 1.0), _PALETTE, "ellipsoid with semi-axes rx, ry and a shorter vertical one",
    )
)
