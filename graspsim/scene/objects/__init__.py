"""Objects: families (parametric generators), their geometry and CoACD decomposition, and object sets."""

from graspsim.scene.objects.families import FAMILIES, Family, get_family
from graspsim.scene.objects.geometry import Geometry, Part
from graspsim.scene.objects.sets import available_sets, load_object_set, set_path
from graspsim.scene.objects.spec import ObjectSpec

__all__ = [
    "FAMILIES",
    "Family",
    "Geometry",
    "ObjectSpec",
    "Part",
    "available_sets",
    "get_family",
    "load_object_set",
    "set_path",
]
