"""Orange (replica): a sphere, a little flattened, bumpy skin; nearly convex."""

from graspsim.scene.objects.families.fruit_shape import lumpy_sphere
from graspsim.scene.objects.families.registry import Family, register
from graspsim.scene.objects.geometry import mesh_geometry

_PALETTE = ((0.98, 0.55, 0.08), (0.95, 0.65, 0.1))


def build(radius: float) -> object:
    return mesh_geometry(lumpy_sphere((radius, radius, 0.92 * radius), 0.02, 23), convex=True)


FAMILY = register(
    Family("orange", "fruit", {"radius": (0.032, 0.042)}, build, (700, 900), (0.6, 0.9), _PALETTE, "orange replica")
)
