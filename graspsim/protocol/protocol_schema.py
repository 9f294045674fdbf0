"""A protocol file's schema and its values as config fields: what the TOML may hold (the top level, the paper and
its figures; the four sections are the config dataclasses' own fields) and how a value becomes a field, refused
with the file, the dotted field and the value.  Apart from protocol_file.py, which loads, resolves and overrides
protocols, so that each reads at a glance; protocol_file re-exports what importers use.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from graspsim.config import SECTIONS, AttemptConfig, validate_scene
from graspsim.errors import SpecError, validation_spec_error
from graspsim.scene.lights import LIGHT_LEVELS
from graspsim.scene.objects.sets import MAX_OBJECTS
from graspsim.sensors.perturb import parse_perturbation

_SECTION_OF_CLASS = {cls.__name__: section for section, cls in SECTIONS.items()}
Perturbations = tuple[tuple[str, float], ...]
StrictCount = Annotated[int, Field(strict=True, ge=1)]
MAX_SETS = 100  # a sweep's interference sets (HMISR's has 6): each is a run of every light level


# ---- the file's schema: the top level and the paper's figures; the sections are the dataclasses' own -------------


class PaperEntry(BaseModel):
    """The paper a protocol reproduces, cited as its own text gives it (graspsim.registry.Paper)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    title: str = Field(min_length=1, max_length=500)
    authors: tuple[Annotated[str, Field(max_length=200)], ...] = Field(default=(), max_length=100)
    venue: str = Field(default="", max_length=200)
    year: Annotated[int, Field(strict=True, ge=1900, le=2100)] | None = None


class PaperFigure(BaseModel):
    """One figure of the paper: successes out of attempts, and where it was measured."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    successes: Annotated[int, Field(strict=True, ge=0)]
    attempts: StrictCount
    light: str | None = None  # the light level graspsim compares the figure with, where the paper names one
    note: str = Field(default="", max_length=2000)  # how and where the paper measured it


class ProtocolFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
    description: str = ""
    paper: PaperEntry | None = None
    paper_result: dict[str, Any] | None = None  # a PaperFigure, or tables of them per policy (and level)
    seed: Annotated[int, Field(strict=True, ge=0)]
    attempts: StrictCount
    lights: tuple[str, ...] | None = Field(default=None, min_length=1)
    perturbation_sets: tuple[tuple[str, ...], ...] | None = Field(default=None, min_length=1, max_length=MAX_SETS)
    scene: dict[str, Any] = Field(default_factory=dict)
    sensor: dict[str, Any] = Field(default_factory=dict)
    execution: dict[str, Any] = Field(default_factory=dict)
    scoring: dict[str, Any] = Field(default_factory=dict)


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel]:
    return PaperEntry if loc[:1] == ("paper",) and len(loc) > 1 else ProtocolFile


def pydantic_error(
    exc: ValidationError, source: str, prefix: str = "", model: type[BaseModel] | None = None
) -> SpecError:
    """The first problem pydantic found, named by file, dotted key and value (graspsim.errors)."""
    return validation_spec_error(exc, source, (lambda loc: model) if model else _model_at, prefix)


def paper_figures(raw: dict[str, Any] | None, source: str) -> dict[str, Any] | None:
    """One figure, or tables of figures per policy and per level, each completed with its rate."""
    return None if raw is None else _figures(raw, "paper_result", source, depth=0)


def _figures(raw: Any, where: str, source: str, depth: int) -> dict[str, Any]:
    shape = "a table: {successes, attempts}, or one such table per policy (and per level)"
    if not isinstance(raw, dict) or not raw:
        raise SpecError(source, where, raw, f"must be {shape}")
    if "successes" in raw or "attempts" in raw:
        return _figure(raw, where, source)
    if depth == 2:
        raise SpecError(source, where, raw, f"must be {shape}: two levels of tables at most")
    return {str(key): _figures(value, f"{where}.{key}", source, depth + 1) for key, value in raw.items()}


def _figure(raw: dict[str, Any], where: str, source: str) -> dict[str, Any]:
    try:
        figure = PaperFigure.model_validate(raw)
    except ValidationError as exc:
        raise pydantic_error(exc, source, f"{where}.", PaperFigure) from None
    if figure.successes > figure.attempts:
        raise SpecError(source, f"{where}.successes", figure.successes, f"exceeds attempts ({figure.attempts})")
    if figure.light is not None and figure.light not in LIGHT_LEVELS:
        raise SpecError(
            source, f"{where}.light", figure.light, f"unknown light level; known: {', '.join(LIGHT_LEVELS)}"
        )
    rate = round(figure.successes / figure.attempts, 4)
    return {**figure.model_dump(), "rate": rate}


# ---- values into config fields -------------------------------------------------------------------------------------


def checked_lights(levels: Sequence[str], where: str, source: str) -> tuple[str, ...]:
    for k, level in enumerate(levels):
        if level not in LIGHT_LEVELS:
            raise SpecError(source, f"{where}.{k}", level, f"unknown light level; known: {', '.join(LIGHT_LEVELS)}")
        if list(levels).index(level) != k:
            raise SpecError(source, f"{where}.{k}", level, "listed twice")
    return tuple(levels)


def _perturbation(item: Any, where: str, source: str) -> tuple[str, float]:
    """ "name=value", "name" (the paper's strength) or [name, value] (as run.json writes it)."""
    if isinstance(item, (list, tuple)) and len(item) == 2 and isinstance(item[0], str):
        text = f"{item[0]}={item[1]}"
    elif isinstance(item, str):
        text = item
    else:
        raise SpecError(source, where, item, 'must be "name=value" (or "name" for the paper\'s strength)')
    try:
        return parse_perturbation(text, source)
    except SpecError as exc:
        raise SpecError(source, where, item, exc.reason) from None


def checked_perturbations(items: Any, where: str, source: str) -> Perturbations:
    if not isinstance(items, (list, tuple)):
        raise SpecError(source, where, items, 'must be a list of "name=value" interferences')
    return tuple(_perturbation(item, f"{where}.{k}", source) for k, item in enumerate(items))


def _coerced(cls: type, name: str, value: Any, where: str, blame: Blame) -> Any:
    """A TOML value as the dataclass field holds it: lists to tuples, whole numbers to floats for float fields,
    optional ones too (so 40 and 40.0 resolve, and hash, alike)."""
    kind = next(f.type for f in dataclasses.fields(cls) if f.name == name)
    if name == "perturbations":
        return checked_perturbations(value, where, blame.source_of(where))
    if name == "object_ids" and isinstance(value, (list, tuple)):
        if len(value) > MAX_OBJECTS:
            reason = f"lists {len(value):,} ids: an object set holds at most {MAX_OBJECTS:,} objects"
            raise blame.error(where, value, reason)
        return tuple(value)
    if kind in ("float", "float | None") and isinstance(value, int) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:
            raise blame.error(where, value, "must be a number a float holds (at most about 1.8e308)") from None
    return value


@dataclass(frozen=True)
class Blame:
    """Which source a refused field is reported against: the overrides' (a flag the user typed) or the file's."""

    file_source: str
    override_source: str = "overrides"
    overridden: frozenset[str] = frozenset()

    def source_of(self, where: str) -> str:
        return self.override_source if where in self.overridden else self.file_source

    def error(self, where: str, value: Any, reason: str) -> SpecError:
        return SpecError(self.source_of(where), where, value, reason)

    def restate(self, exc: SpecError) -> SpecError:
        """A config dataclass's SpecError (source: its class name) with the dotted field; others unchanged."""
        section = _SECTION_OF_CLASS.get(exc.source)
        if section is not None:
            return self.error(f"{section}.{exc.field}", exc.value, exc.reason)
        if exc.source == "--objects":  # load_object_set's "no such set"
            return self.error("scene.objects", exc.value, exc.reason)
        return exc


def _section(name: str, values: Mapping[str, Any], blame: Blame) -> Any:
    cls = SECTIONS[name]
    known = [f.name for f in dataclasses.fields(cls)]
    coerced = {}
    for key, value in values.items():
        where = f"{name}.{key}"
        if key not in known:
            guess = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean {guess[0]!r}?)" if guess else ""
            raise blame.error(where, value, f"unknown field of {cls.__name__}{hint}; known: {', '.join(known)}")
        coerced[key] = _coerced(cls, key, value, where, blame)
    try:
        return cls(**coerced)
    except SpecError as exc:
        raise blame.restate(exc) from None


def build_config(sections: Mapping[str, Mapping[str, Any]], blame: Blame) -> AttemptConfig:
    """The sections built into a config, checked as a whole and against its object set."""
    try:
        config = AttemptConfig(**{name: _section(name, sections.get(name, {}), blame) for name in SECTIONS})
        validate_scene(config)
    except SpecError as exc:
        raise blame.restate(exc) from None
    return config


def canonical(value: Any) -> Any:
    """As JSON reads it back (tuples to lists), so resolved forms compare and hash as run.json holds them."""
    return json.loads(json.dumps(value))


__all__ = [
    "MAX_SETS",
    "Blame",
    "PaperEntry",
    "PaperFigure",
    "Perturbations",
    "ProtocolFile",
    "build_config",
    "canonical",
    "checked_lights",
    "checked_perturbations",
    "paper_figures",
    "pydantic_error",
]
