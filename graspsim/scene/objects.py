"""Object sets: TOML files in scenes/ listing objects by stable id, validated on load.

An object set is data: the same id names the same shape forever.  The primitive families (box, cylinder,
sphere) map straight onto MuJoCo geoms; each object also knows whether the 85 mm jaw can span it in some
horizontal direction, and its footprint for the oracle and the scorer.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from graspsim.errors import SpecError
from graspsim.paths import SCENES_DIR
from graspsim.robots.gripper import MAX_OPENING_M

FAMILIES = ("box", "cylinder", "sphere")
_SIZE_LEN = {"box": 3, "cylinder": 2, "sphere": 1}


class ObjectEntry(BaseModel):
    """One object of a set file."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str = Field(pattern=r"^[a-z0-9_]+$")
    family: Literal["box", "cylinder", "sphere"]
    size: tuple[float, ...]
    density: float = Field(gt=0, le=20000)
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    friction: float = Field(default=0.9, gt=0, le=3)

    @field_validator("size")
    @classmethod
    def _positive(cls, size: tuple[float, ...]) -> tuple[float, ...]:
        if any(not (s > 0) for s in size):
            raise ValueError("sizes must be positive")
        return size

    @model_validator(mode="after")
    def _size_matches_family(self) -> ObjectEntry:
        if len(self.size) != _SIZE_LEN[self.family]:
            raise ValueError(f"a {self.family} takes {_SIZE_LEN[self.family]} size values")
        return self


class ObjectSetFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str = ""
    objects: tuple[ObjectEntry, ...] = Field(min_length=1)


@dataclass(frozen=True)
class ObjectSpec:
    """An object ready to build: its geom, mass and resting pose."""

    id: str
    family: str
    size: tuple[float, ...]
    density: float
    rgba: tuple[float, float, float, float]
    friction: float

    @property
    def volume(self) -> float:
        if self.family == "box":
            return 8.0 * math.prod(self.size)
        if self.family == "cylinder":
            return math.pi * self.size[0] ** 2 * 2.0 * self.size[1]
        return 4.0 / 3.0 * math.pi * self.size[0] ** 3

    @property
    def mass(self) -> float:
        return self.density * self.volume

    @property
    def rest_height(self) -> float:
        """Height of the centre of mass above the table when resting upright."""
        return self.size[2] if self.family == "box" else self.size[-1] if self.family == "cylinder" else self.size[0]

    @property
    def extents(self) -> tuple[float, float, float]:
        """Full extents (x, y, z) in the object's frame."""
        if self.family == "box":
            return (2 * self.size[0], 2 * self.size[1], 2 * self.size[2])
        if self.family == "cylinder":
            return (2 * self.size[0], 2 * self.size[0], 2 * self.size[1])
        return (2 * self.size[0],) * 3

    @property
    def graspable(self) -> bool:
        """Whether the jaw can span the object in some horizontal direction."""
        return min(self.extents[:2]) < MAX_OPENING_M - 0.005

    def footprint_xy(self, n: int = 32) -> np.ndarray:
        """Outline of the object seen from above, in its own frame (N x 2): for the oracle's widths."""
        if self.family == "box":
            hx, hy = self.size[0], self.size[1]
            return np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        return self.size[0] * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def set_path(name: str) -> Path:
    return SCENES_DIR / f"{name}.toml"


def available_sets() -> list[str]:
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_object_set(name_or_path: str) -> tuple[ObjectSpec, ...]:
    """Load and validate an object set by name (scenes/NAME.toml) or path; errors name file, field, value."""
    path = Path(name_or_path) if name_or_path.endswith(".toml") else set_path(name_or_path)
    if not path.is_file():
        raise SpecError(
            "--objects", "objects", name_or_path, f"no such object set (known: {', '.join(available_sets())})"
        )
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(str(path), "<file>", None, f"not valid TOML: {exc}") from exc
    try:
        parsed = ObjectSetFile.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"])
        raise SpecError(str(path), field, err.get("input"), err["msg"]) from None
    ids = [o.id for o in parsed.objects]
    duplicates = sorted({i for i in ids if ids.count(i) > 1})
    if duplicates:
        raise SpecError(str(path), "objects.id", duplicates[0], "object ids must be unique")
    return tuple(
        ObjectSpec(o.id, o.family, tuple(o.size), o.density, tuple(o.rgba), o.friction)  # type: ignore[arg-type]
        for o in parsed.objects
    )
