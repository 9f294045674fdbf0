"""Apple (replica): a slightly lumpy sphere with dimples at stem and base; nearly convex."""

from graspsim.scene.objects.families.fruit_shape import lumpy_sphere
from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import mesh_geometry

_PALETTE = ((0.8, 0.12, 0.1), (0.55, 0.75, 0.2), (0.9, 0.6, 0.15))


def build(radius: float, height_ratio: float) -> object:
    return mesh_geometry(lumpy_sphere((radius, radius, radius * height_ratio), 0.04, 11, dimple=0.08), convex=True)


FAMILY = register(
    Family(
        "apple",
        "fruit",
        {"radius": (0.032, 0.039), "height_ratio": (0.85, 1.0)},
        build,
        (600, 850),
        (0.5, 0.8),
        _PALETTE,
        "apple replica",
    )
)
