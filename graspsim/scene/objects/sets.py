"""Object sets: TOML files in scenes/ listing objects by stable id, validated on load.

An object set is data: an id names the same shape forever (change a set by adding ids, and bump its
version).  Each entry names a family and its parameters; colour, density (or the real mass, `mass_kg`, which
overrides it) and friction may be fixed or given as ranges, and otherwise come from the family's defaults,
drawn per attempt from the attempt's seed.  `contents` makes a hollow object a shell with a fill.

Every number is a finite int or float (`true`, `"1"`, `nan` and `inf` are refused), a colour's channels lie in
[0, 1], a set holds 1 to 1,000 objects.  A mistake is one line naming the file, the dotted field and the value
(tidied: the file's keys with control characters escaped); `parse_toml` and `tidy_errors` serve protocol files
(graspsim/protocol/protocol_file.py) too.
"""

from __future__ import annotations

import sys
import tomllib
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import AllowInfNan, BaseModel, BeforeValidator, ConfigDict, Field, Strict, ValidationError

from graspsim.errors import SpecError, escape_controls, validation_spec_error
from graspsim.paths import OBJECT_SETS_DIR
from graspsim.scene.objects.families import get_family
from graspsim.scene.objects.spec import Contents, ObjectSpec, finish_geometry


def _pair(value: Any) -> Any:
    """A fixed value as the range (value, value) it is; anything but a number or a pair, refused."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (value, value)
    if isinstance(value, (list, tuple)) and len(value) == 2:
        return tuple(value)
    raise ValueError("must be a number or a [low, high] range")


Number = Annotated[float, Strict(), AllowInfNan(False)]  # a finite int or float: no true, no "1", no nan
Range = Annotated[tuple[Number, Number], BeforeValidator(_pair)]  # a number or [low, high]
Unit = Annotated[Number, Field(ge=0.0, le=1.0)]
MAX_OBJECTS = 1000  # objects in a set (the largest shipped, rlgd70, has 70): each is built on load
MAX_FILE_CHARS = 1_000_000  # a user's TOML file (graspsim's largest is 9 KB): a file past it is no experiment
MAX_NESTING = 16  # tables and arrays inside one another in a user's TOML file; graspsim's own need 4
MAX_FIELD = 200  # characters of a dotted field a message shows (a key may be any text)


class ContentsEntry(BaseModel):
    """A hollow object's wall and what fills it (graspsim.scene.objects.spec.Contents)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    wall_m: Number = Field(gt=0.0, le=0.02)
    fill_density: Number = Field(default=0.0, ge=0.0, le=20000.0)
    fill_fraction: Number = Field(default=0.0, ge=0.0, le=1.0)


class ObjectEntry(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str = Field(pattern=r"^[a-z0-9_]+$", max_length=100)
    family: str
    params: dict[str, Number]
    rgba: tuple[Unit, Unit, Unit, Unit] | None = None
    density: Range | None = None
    mass_kg: Range | None = None  # the object's real mass; overrides density
    contents: ContentsEntry | None = None
    friction: Range | None = None


class ObjectSetFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(max_length=100)
    description: str = Field(default="", max_length=2000)
    version: Annotated[int, Field(strict=True, ge=1)] = 1
    objects: tuple[ObjectEntry, ...] = Field(min_length=1, max_length=MAX_OBJECTS)


def set_path(name: str) -> Path:
    return OBJECT_SETS_DIR / f"{name}.toml"


def available_sets() -> list[str]:
    return sorted(p.stem for p in OBJECT_SETS_DIR.glob("*.toml"))


def _range(
    value: Range | None, default: tuple[float, float], source: str, field: str, limits: tuple[float, float]
) -> tuple[float, float]:
    if value is None:
        return default
    lo, hi = value
    if lo > hi:
        raise SpecError(source, field, [lo, hi], "range low is above high")
    if lo < limits[0] or hi > limits[1]:
        raise SpecError(source, field, [lo, hi], f"must lie in [{limits[0]}, {limits[1]}]")
    return float(lo), float(hi)


_CACHE: dict[tuple[str, float], tuple[ObjectSpec, ...]] = {}


def load_object_set(name_or_path: str) -> tuple[ObjectSpec, ...]:
    """Load, validate and build an object set by name (graspsim/assets/object_sets/NAME.toml) or path.

    Errors name the file, the field and the value, in one line (tidied); CoACD runs here for meshes not yet in
    the cache.
    """
    with tidy_errors():
        return _load_object_set(name_or_path)


def _load_object_set(name_or_path: str) -> tuple[ObjectSpec, ...]:
    path = Path(name_or_path) if name_or_path.endswith(".toml") else set_path(name_or_path)
    if not _is_file(path):
        raise SpecError(
            "--objects", "objects", name_or_path, f"no such object set (known: {', '.join(available_sets())})"
        )
    key = (str(path.resolve()), path.stat().st_mtime)
    if key in _CACHE:
        return _CACHE[key]
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(source, "<file>", source, f"cannot be read: {exc}") from None
    try:
        parsed = ObjectSetFile.model_validate(parse_toml(text, source))
    except ValidationError as exc:
        raise _validation_error(exc, source) from None
    duplicates = sorted(i for i, n in Counter(o.id for o in parsed.objects).items() if n > 1)
    if duplicates:
        raise SpecError(source, "objects.id", duplicates[0], "object ids must be unique")
    result = tuple(_build_entry(entry, f"objects.{k}", source) for k, entry in enumerate(parsed.objects))
    _CACHE[key] = result
    return result


def _is_file(path: Path) -> bool:
    """Whether a file is there; a name the system cannot look up (too long, a NUL in it) is not."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


# ---- a user's TOML file, read and reported ----------------------------------------------------------------------


class Shown:
    """A value as a message shows it where its own repr is too long (or too deep) to print."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return self.text


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """A user's TOML file (an object set, a protocol) as tomllib reads it.  What tomllib or Python cannot read
    (arrays nested past the parser's recursion, an integer of over 4300 digits), a file of over MAX_FILE_CHARS
    characters and tables or arrays nested more than MAX_NESTING deep are a SpecError naming the file."""
    if len(text) > MAX_FILE_CHARS:
        reason = f"is {len(text):,} characters long: a graspsim TOML file holds at most {MAX_FILE_CHARS:,}"
        raise SpecError(source, "<file>", None, reason)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(source, "<file>", None, f"not valid TOML: {exc}") from None
    except RecursionError:
        reason = f"not valid TOML here: nested deeper than {MAX_NESTING} tables and arrays"
        raise SpecError(source, "<file>", None, reason) from None
    except ValueError as exc:  # int() refuses more digits than sys.get_int_max_str_digits()
        digits = sys.get_int_max_str_digits()
        reason = f"not readable: a number of more than {digits:,} digits" if "digits" in str(exc) else str(exc)
        raise SpecError(source, "<file>", None, reason) from None
    _check_nesting(raw, source)
    return raw


def _check_nesting(raw: dict[str, Any], source: str) -> None:
    stack: list[tuple[Any, str, int]] = [(raw, "", 0)]
    while stack:
        node, where, depth = stack.pop()
        for key, child in node.items() if isinstance(node, dict) else enumerate(node):
            if isinstance(child, (dict, list)):
                at = f"{where}.{key}" if where else str(key)
                if depth == MAX_NESTING:
                    shown = Shown("{...}" if isinstance(child, dict) else "[...]")
                    reason = f"nested deeper than {MAX_NESTING} tables and arrays (graspsim's files need 4)"
                    raise SpecError(source, at, shown, reason)
                stack.append((child, at, depth + 1))


def _cut(text: str) -> str:
    return text if len(text) <= MAX_FIELD else f"{text[:MAX_FIELD]}... ({len(text):,} characters)"


def tidied(exc: SpecError) -> SpecError:
    """`exc` as one line of text a terminal prints as it is: its source, field (the file's own keys, dotted) and
    reason with control characters escaped, a field of over MAX_FIELD characters cut (the value is repr'd,
    and so escaped, by SpecError).  `exc` itself where nothing needs it."""
    source, field, reason = escape_controls(exc.source), _cut(escape_controls(exc.field)), escape_controls(exc.reason)
    if (source, field, reason) == (exc.source, exc.field, exc.reason):
        return exc
    return type(exc)(source, field, exc.value, reason)


@contextmanager
def tidy_errors() -> Iterator[None]:
    """A SpecError raised inside, tidied (one short line, nothing raw a terminal would act on)."""
    try:
        yield
    except SpecError as exc:
        tidy = tidied(exc)
        if tidy is exc:
            raise
        raise tidy from exc.__cause__


def _build_entry(entry: ObjectEntry, where: str, source: str) -> ObjectSpec:
    """One validated entry built into an ObjectSpec (CoACD parts, ranges, contents checked)."""
    try:
        family = get_family(entry.family)
        params = family.validate(dict(entry.params), source)
    except SpecError as exc:  # the family's own refusal, named as the file's field
        raise SpecError(source, f"{where}.{exc.field}", exc.value, f"{exc.reason} (object {entry.id!r})") from None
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
