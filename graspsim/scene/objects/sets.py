"""Object sets: TOML files in scenes/ listing objects by stable id, validated on load.

An object set is data: an id names the same shape forever (change a set by adding ids, and bump its
version).  Each entry names a family and its parameters; colour, density (or the real mass, `mass_kg`, which
overrides it) and friction may be fixed or given as ranges, and otherwise come from the family's defaults,
drawn per attempt from the attempt's seed.  `contents` makes a hollow object a shell with a fill.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from graspsim.errors import SpecError, validation_spec_error
from graspsim.paths import OBJECT_SETS_DIR
from graspsim.scene.objects.families import get_family
from graspsim.scene.objects.spec import Contents, ObjectSpec, finish_geometry

Range = float | tuple[float, float]


class ContentsEntry(BaseModel):
    """A hollow object's wall and what fills it (graspsim.scene.objects.spec.Contents)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    wall_m: float = Field(gt=0.0, le=0.02)
    fill_density: float = Field(default=0.0, ge=0.0, le=20000.0)
    fill_fraction: float = Field(default=0.0, ge=0.0, le=1.0)


class ObjectEntry(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str = Field(pattern=r"^[a-z0-9_]+$")
    family: str
    params: dict[str, float]
    rgba: tuple[float, float, float, float] | None = None
    density: Range | None = None
    mass_kg: Range | None = None  # the object's real mass; overrides density
    contents: ContentsEntry | None = None
    friction: Range | None = None


class ObjectSetFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str = ""
    version: int = 1
    objects: tuple[ObjectEntry, ...] = Field(min_length=1)


def set_path(name: str) -> Path:
    return OBJECT_SETS_DIR / f"{name}.toml"


def available_sets() -> list[str]:
    return sorted(p.stem for p in OBJECT_SETS_DIR.glob("*.toml"))


def _range(
    value: Range | None, default: tuple[float, float], source: str, field: str, limits: tuple[float, float]
) -> tuple[float, float]:
    if value is None:
        return default
    lo, hi = (value, value) if isinstance(value, (int, float)) else value
    if lo > hi:
        raise SpecError(source, field, [lo, hi], "range low is above high")
    if lo < limits[0] or hi > limits[1]:
        raise SpecError(source, field, [lo, hi], f"must lie in [{limits[0]}, {limits[1]}]")
    return float(lo), float(hi)


_CACHE: dict[tuple[str, float], tuple[ObjectSpec, ...]] = {}


def load_object_set(name_or_path: str) -> tuple[ObjectSpec, ...]:
    """Load, validate and build an object set by name (graspsim/assets/object_sets/NAME.toml) or path.

    Errors name the file, the field and the value; CoACD runs here for meshes not yet in the cache.
    """
    path = Path(name_or_path) if name_or_path.endswith(".toml") else set_path(name_or_path)
    if not path.is_file():
        raise SpecError(
            "--objects", "objects", name_or_path, f"no such object set (known: {', '.join(available_sets())})"
        )
    key = (str(path.resolve()), path.stat().st_mtime)
    if key in _CACHE:
        return _CACHE[key]
    source = str(path)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(source, "<file>", None, f"not valid TOML: {exc}") from exc
    try:
        parsed = ObjectSetFile.model_validate(raw)
    except ValidationError as exc:
        raise _validation_error(exc, source) from None
    ids = [o.id for o in parsed.objects]
    duplicates = sorted({i for i in ids if ids.count(i) > 1})
    if duplicates:
        raise SpecError(source, "objects.id", duplicates[0], "object ids must be unique")
    result = tuple(_build_entry(entry, f"objects.{k}", source) for k, entry in enumerate(parsed.objects))
    _CACHE[key] = result
    return result


def _build_entry(entry: ObjectEntry, where: str, source: str) -> ObjectSpec:
    """One validated entry built into an ObjectSpec (CoACD parts, ranges, contents checked)."""
    family = get_family(entry.family, f"{source}: {where}.family")
    params = family.validate(dict(entry.params), f"{source}: {where} ({entry.id})")
    try:
        geometry = finish_geometry(family.build(params))
    except Exception as exc:  # a family that cannot build these parameters: say which object
        raise SpecError(
            source, f"{where}.params", params, f"{entry.family} {entry.id!r} failed to build: {exc}"
        ) from exc
    _check_size(geometry, source, where, entry.id)
    mass_kg = None
    if entry.mass_kg is not None:
        mass_kg = _range(entry.mass_kg, (0.0, 0.0), source, f"{where}.mass_kg", (0.001, 20.0))
    spec = ObjectSpec(
        id=entry.id,
        family=entry.family,
        params=params,
        geometry=geometry,
        density=_range(entry.density, family.density, source, f"{where}.density", (10.0, 20000.0)),
        friction=_range(entry.friction, family.friction, source, f"{where}.friction", (0.05, 3.0)),
        rgba=entry.rgba,
        palette=family.palette,
        category=family.category,
        mass_kg=mass_kg,
        contents=None if entry.contents is None else Contents(**entry.contents.model_dump()),
    )
    return _checked_contents(spec, source, where)


def _validation_error(exc: ValidationError, source: str) -> SpecError:
    """The first problem pydantic found, named by file, dotted key and value (graspsim.errors)."""

    def model_at(loc: tuple[Any, ...]) -> type[BaseModel]:
        return ObjectEntry if len(loc) == 3 and loc[0] == "objects" else ObjectSetFile

    return validation_spec_error(exc, source, model_at)


def _checked_contents(spec: ObjectSpec, source: str, where: str) -> ObjectSpec:
    """A shell must fit inside the object and weigh something once its contents are counted."""
    if spec.contents is None:
        return spec
    wall = spec.contents.wall_m
    if 4.0 * wall >= min(spec.extents):  # a wall over a quarter of the smallest size leaves no inside
        raise SpecError(source, f"{where}.contents.wall_m", wall, f"too thick for {spec.id!r}, {spec.extents} m")
    props = spec.mass_properties()
    shell_share = 1.0 - spec.fill_mass() / spec.mass
    if not (shell_share > 0.0 and np.isfinite(props.tensor).all() and np.linalg.eigvalsh(props.tensor).min() > 0):
        raise SpecError(
            source, f"{where}.contents", spec.contents, f"the contents alone weigh more than {spec.id!r}'s mass"
        )
    return spec


def _check_size(geometry: Any, source: str, where: str, object_id: str) -> None:
    lo, hi = geometry.solid.bounds
    size = hi - lo
    if not (size.min() > 0.001 and size.max() < 0.5):
        raise SpecError(source, where, object_id, f"implausible size {size.round(4).tolist()} m")
    if not geometry.solid.is_volume and geometry.decompose is None and len(geometry.parts) == 0:
        raise SpecError(source, where, object_id, "has no collision geometry")
