"""The family registry: what a family is (parameters with ranges, category, build function, materials) and
the table every family module registers itself into.  Apart from the package's __init__, which imports the
family modules, so that a family imports only this module and nothing imports back.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspsim.errors import SpecError
from graspsim.scene.objects.geometry import Geometry


@dataclass(frozen=True)
class Family:
    name: str
    category: str  # primitive | daily | fruit | tool | other | blob
    params: dict[str, tuple[float, float]]
    build_fn: Callable[..., Geometry]
    density: tuple[float, float]  # kg/m^3 range
    friction: tuple[float, float]
    palette: tuple[tuple[float, float, float], ...]  # base colours; a draw perturbs one
    description: str = ""

    def validate(self, params: dict[str, Any], source: str) -> dict[str, float]:
        out = {}
        for key, value in params.items():
            if key not in self.params:
                raise SpecError(source, f"params.{key}", value, f"{self.name} takes {', '.join(self.params)}")
            lo, hi = self.params[key]
            if not isinstance(value, (int, float)) or not (lo <= float(value) <= hi):
                raise SpecError(source, f"params.{key}", value, f"{self.name}.{key} must lie in [{lo}, {hi}]")
            out[key] = float(value)
        missing = [k for k in self.params if k not in out]
        if missing:
            raise SpecError(source, "params", params, f"{self.name} needs {', '.join(missing)}")
        return out

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        return {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in self.params.items()}

    def build(self, params: dict[str, float]) -> Geometry:
        return self.build_fn(**params).settled()


FAMILIES: dict[str, Family] = {}


def register(family: Family) -> Family:
    if family.name in FAMILIES:
        raise ValueError(f"family {family.name!r} registered twice")
    FAMILIES[family.name] = family
    return family


def get_family(name: str, source: str = "object set") -> Family:
    if name not in FAMILIES:
        raise SpecError(source, "family", name, f"unknown family; known: {', '.join(sorted(FAMILIES))}")
    return FAMILIES[name]
