"""Object families: parametric generators, one module each, in one registry (registry.py).

A family declares its parameters with ranges (metres unless named otherwise), its RLGD category, and a
build function returning a Geometry resting on z = 0.  `draw(rng)` samples parameters uniformly in range;
`validate(params)` rejects unknown names and out-of-range values with the family, the field and the value.
"""

from __future__ import annotations

# every family registers itself on import, in this order (FAMILIES keeps it: object sets and ids depend on it)
from graspsim.scene.objects.families import (  # noqa: F401
    apple,
    banana,
    blob,
    bottle,
    bowl,
    box,
    capsule,
    comb,
    cylinder,
    doll,
    ellipsoid,
    knife,
    mango,
    mug,
    orange,
    peeler,
    pen,
    rubiks_cube,
    screwdriver,
    sphere,
    tape_measure,
    tape_roll,
    umbrella,
)
from graspsim.scene.objects.families.registry import FAMILIES, Family, get_family, register

__all__ = ["FAMILIES", "Family", "get_family", "register"]
