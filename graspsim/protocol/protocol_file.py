"""Protocol files: an experiment written down once (TOML), so a paper's test is one file and not a dozen flags.

A protocol names itself, cites the paper it reproduces (and the paper's own figures, for reports to put beside
graspsim's), fixes the seed and the number of attempts, may list light levels and interference sets for a sweep,
and holds four sections, `[scene]`, `[sensor]`, `[execution]` and `[scoring]`, whose keys are the fields of the
config dataclasses (graspsim/config.py) under their own names: a field left out keeps the dataclass's default,
so every default lives once, there.  The format, every field and an example: docs/protocols.md.

Every mistake is a SpecError naming the file, the dotted field (`scene.light`) and the value: an unknown key, a
value the dataclasses refuse (their reason restated), an object id the set lacks, a file that is missing or is
not TOML.  An object set given as a path (`objects = "my_set.toml"`) is read relative to the protocol's folder;
a bare name is a set in scenes/.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from graspsim.config import SECTIONS, AttemptConfig
from graspsim.errors import SpecError
from graspsim.paths import PROTOCOLS_DIR, shipped_path
from graspsim.protocol.protocol_schema import (
    Blame,
    PaperEntry,
    PaperFigure,
    Perturbations,
    ProtocolFile,
    build_config,
    canonical,
    checked_lights,
    checked_perturbations,
    paper_figures,
    pydantic_error,
)
from graspsim.protocol.request import check_protocol_text
from graspsim.registry import Paper
from graspsim.scene.objects.sets import parse_toml, tidy_errors
from graspsim.validate import Check, whole_number

if TYPE_CHECKING:
    from graspsim.policy import PolicyRef
    from graspsim.protocol.request import RunRequest

TOP_LEVEL_OVERRIDES = ("seed", "attempts", "lights", "perturbation_sets")  # besides SECTION.FIELD


def _whole_number(least: int, wording: str) -> Check:
    """validate.whole_number, refusing in the words protocol files have always used ("a whole number, at least 1")."""
    check = whole_number(least)
    return lambda value: None if check(value) is None else f"must be a whole number, {wording}"


# the top-level overrides' checks (the file's own seed and attempts are the schema's: ProtocolFile)
TOP_LEVEL_CHECKS: tuple[tuple[str, Check], ...] = (
    ("seed", _whole_number(0, "zero or more")),
    ("attempts", _whole_number(1, "at least 1")),
)


class ProtocolFileError(SpecError):
    """The protocol file itself is missing or unreadable (the command line names its flag for it)."""


# ---- the protocol ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Protocol:
    """A loaded protocol file (or one built from it with overrides).  `base` is the attempt config the file
    describes: its sections over the dataclasses' defaults, with scene.light the file's, else the first of
    `lights`."""

    name: str
    description: str
    paper: Paper | None
    paper_result_table: dict[str, Any] | None = field(compare=False, hash=False, repr=False)
    seed: int
    attempts: int
    base: AttemptConfig
    given_lights: tuple[str, ...] | None = None
    given_perturbation_sets: tuple[Perturbations, ...] | None = None
    scene_light_given: bool = False
    path: Path | None = None
    overrides: tuple[tuple[str, Any], ...] = ()  # (dotted field, value) laid over the file, in order

    @property
    def source(self) -> str:
        return str(self.path) if self.path else f"protocol {self.name!r}"

    @property
    def paper_result(self) -> dict[str, Any] | None:
        """The paper's own figures (each with successes, attempts, rate, light, note), for reports."""
        return copy.deepcopy(self.paper_result_table)

    @property
    def lights(self) -> tuple[str, ...]:
        """A sweep's light levels: the file's `lights`, else the one level the run uses."""
        return self.given_lights or (self.base.scene.light,)

    @property
    def perturbation_sets(self) -> tuple[Perturbations, ...]:
        """A sweep's interference sets: the file's `perturbation_sets`, else the one set of [sensor]."""
        return self.given_perturbation_sets or (self.base.sensor.perturbations,)

    def config(
        self, light: str | None = None, perturbations: Sequence[str | Sequence[Any]] | None = None
    ) -> AttemptConfig:
        """The attempt config of one cell: the protocol's, at `light` and with `perturbations` ("name=value"
        texts or (name, value) pairs) in place of [sensor]'s when given."""
        scene, sensor = self.base.scene, self.base.sensor
        try:
            if light is not None:
                scene = dataclasses.replace(scene, light=light)
            if perturbations is not None:
                sensor = dataclasses.replace(
                    sensor, perturbations=checked_perturbations(perturbations, "perturbations", self.source)
                )
        except SpecError as exc:
            raise Blame(self.source).restate(exc) from None
        return dataclasses.replace(self.base, scene=scene, sensor=sensor)

    def resolved(self) -> dict[str, Any]:
        """Every field, defaults included, as JSON holds it: what run.json and summary.json record."""
        paper = None if self.paper is None else {**dataclasses.asdict(self.paper), "citation": self.paper.citation()}
        return canonical(
            {
                "name": self.name,
                "description": self.description,
                "paper": paper,
                "paper_result": self.paper_result_table,
                "seed": self.seed,
                "attempts": self.attempts,
                "lights": self.lights,
                "perturbation_sets": self.perturbation_sets,
                **self.config().to_dict(),
            }
        )

    @cached_property
    def sha256(self) -> str:
        """The resolved form's hash: two runs with equal hashes ran the same protocol.  Config fields graspsim
        gained after protocol files existed count only away from their defaults (request.config_identity), so a
        new field does not change the hash of every protocol, nor break every committed baseline."""
        from graspsim.protocol.request import config_identity

        form = self.resolved()
        for section in ("scene", "sensor", "execution", "scoring"):
            form.pop(section)
        form.update(canonical(config_identity(self.config())))
        text = json.dumps(form, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def identity(self) -> dict[str, Any]:
        """The protocol as RunRequest.protocol records it: name, file, sha256, the overrides, every field."""
        resolved = self.resolved()
        return {
            "name": resolved.pop("name"),
            "file": None if self.path is None else shipped_path(self.path),
            "sha256": self.sha256,
            "overrides": canonical(dict(self.overrides)),
            **resolved,
        }

    def request(
        self,
        policy: PolicyRef,
        attempts: int | None = None,
        light: str | None = None,
        perturbations: Sequence[str | Sequence[Any]] | None = None,
    ) -> RunRequest:
        """A run of this protocol.  attempts: how many of them (default: the protocol's); a run's count is not a
        protocol override, so a run may grow on resume under the same protocol identity."""
        from graspsim.protocol.request import RunRequest

        config = self.config(light, perturbations)
        return RunRequest(config, policy, attempts or self.attempts, self.seed, protocol=self.identity())

    def with_overrides(self, overrides: Mapping[str, Any], source: str = "overrides") -> Protocol:
        """This protocol with fields replaced: "SECTION.FIELD" (any config field: "scene.light") or one of
        seed, attempts, lights, perturbation_sets.  Checked as the file is; a refused value names `source` (and
        the file, where the refusal is about a field the overrides did not touch)."""
        with tidy_errors():
            return self._overridden(overrides, source)

    def _overridden(self, overrides: Mapping[str, Any], source: str) -> Protocol:
        blame = Blame(self.source, source, frozenset(overrides))
        sections: dict[str, dict[str, Any]] = {name: {} for name in SECTIONS}
        top = {key: overrides[key] for key in TOP_LEVEL_OVERRIDES if key in overrides}
        for key, value in overrides.items():
            section, dot, name = key.partition(".")
            if key in top:
                continue
            if not dot or section not in SECTIONS:
                known = ", ".join([*TOP_LEVEL_OVERRIDES, *(f"{s}.FIELD" for s in SECTIONS)])
                raise SpecError(source, key, value, f"not a protocol field to override; known: {known}")
            sections[section][name] = value
        return _assemble(self, sections, top, blame)


def _assemble(protocol: Protocol, changed: dict[str, dict[str, Any]], top: dict[str, Any], blame: Blame) -> Protocol:
    """A protocol with `changed` config fields and `top` top-level fields laid over `protocol`."""
    given_lights = protocol.given_lights
    if "lights" in top:
        given_lights = checked_lights(_listed(top["lights"], "lights", blame), "lights", blame.override_source)
    sets = protocol.given_perturbation_sets
    if "perturbation_sets" in top:
        listed = _listed(top["perturbation_sets"], "perturbation_sets", blame)
        sets = tuple(
            checked_perturbations(s, f"perturbation_sets.{k}", blame.override_source) for k, s in enumerate(listed)
        )
    light_given = protocol.scene_light_given or "light" in changed["scene"]
    sections = {
        name: {**canonical(dataclasses.asdict(getattr(protocol.base, name))), **changed[name]} for name in SECTIONS
    }
    if not light_given and given_lights:
        sections["scene"]["light"] = given_lights[0]
    for key, check in TOP_LEVEL_CHECKS:
        if key in top and (reason := check(top[key])):
            raise blame.error(key, top[key], reason)
    return dataclasses.replace(
        protocol,
        base=build_config(sections, blame),
        seed=int(top.get("seed", protocol.seed)),
        attempts=int(top.get("attempts", protocol.attempts)),
        given_lights=given_lights,
        given_perturbation_sets=sets,
        scene_light_given=light_given,
        overrides=(*protocol.overrides, *((k, v) for k, v in {**top, **_dotted(changed)}.items())),
    )


def _dotted(sections: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return {f"{section}.{name}": value for section, values in sections.items() for name, value in values.items()}


def _listed(value: Any, where: str, blame: Blame) -> Sequence[Any]:
    if not isinstance(value, (list, tuple)) or not value:
        raise blame.error(where, value, "must be a non-empty list")
    return value


# ---- loading ---------------------------------------------------------------------------------------------------------


def shipped_protocols() -> list[str]:
    """The names of the protocol files graspsim ships (`--protocol NAME`)."""
    return [path.stem for path in protocol_files()]


def resolve_protocol_path(path: str | Path) -> Path:
    """A protocol given as a path is that file; a bare name that is no file here (`ci-gate`, `bcmfn-ec66`) is the
    shipped protocol of that name, so the papers' experiments run from any directory and from an installed
    package."""
    path = Path(path)
    if path.exists() or len(path.parts) != 1:
        return path
    shipped = PROTOCOLS_DIR / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    return shipped if shipped.exists() else path


def _read(path: Path) -> dict[str, Any]:
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        names = shipped_protocols()
        close = difflib.get_close_matches(path.stem, names, n=1, cutoff=0.75) if len(path.parts) == 1 else []
        hint = f"did you mean {close[0]!r}? " if close else ""
        reason = f"no such protocol file ({hint}shipped protocols: {', '.join(names)})"
        raise ProtocolFileError(source, "<file>", source, reason) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolFileError(source, "<file>", source, f"cannot be read: {exc}") from None
    return parse_toml(text, source)


def _objects_beside(scene: dict[str, Any], folder: Path) -> dict[str, Any]:
    """An object set given as a path is read relative to the protocol's folder (a name: a shipped set)."""
    objects = scene.get("objects")
    if isinstance(objects, str) and objects.endswith(".toml") and not Path(objects).is_absolute():
        try:
            return {**scene, "objects": str((folder / objects).resolve())}
        except (OSError, ValueError):  # a name no file can have (too long, a NUL in it): no such set, on load
            return {**scene, "objects": str(folder / objects)}
    return scene


def load_protocol(path: str | Path, flag: str | None = None) -> Protocol:
    """Read, validate and resolve a protocol file; every mistake is a SpecError naming the file, the dotted
    field and the value, in one line (ProtocolFileError where the file itself is missing or unreadable: with
    `flag`, the command line's flag that gave the path, "--protocol", is named instead)."""
    with tidy_errors():
        return _load_protocol(path, flag)


def _load_protocol(path: str | Path, flag: str | None) -> Protocol:
    path = resolve_protocol_path(path)
    source = str(path)
    try:
        raw = _read(path)
    except ProtocolFileError as exc:
        if flag is None:
            raise
        raise ProtocolFileError("command line", flag, source, exc.reason) from None
    try:
        parsed = ProtocolFile.model_validate(raw)
    except ValidationError as exc:
        raise pydantic_error(exc, source) from None
    check_protocol_text({"name": parsed.name, "description": parsed.description, "file": source})
    lights = None if parsed.lights is None else checked_lights(parsed.lights, "lights", source)
    sets = None
    if parsed.perturbation_sets is not None:
        sets = tuple(
            checked_perturbations(s, f"perturbation_sets.{k}", source) for k, s in enumerate(parsed.perturbation_sets)
        )
    sections = {name: dict(getattr(parsed, name)) for name in SECTIONS}
    sections["scene"] = _objects_beside(sections["scene"], path.parent)
    light_given = "light" in sections["scene"]
    if not light_given and lights:
        sections["scene"]["light"] = lights[0]
    paper = None if parsed.paper is None else Paper(**parsed.paper.model_dump())
    return Protocol(
        name=parsed.name,
        description=parsed.description,
        paper=paper,
        paper_result_table=paper_figures(parsed.paper_result, source),
        seed=parsed.seed,
        attempts=parsed.attempts,
        base=build_config(sections, Blame(source)),
        given_lights=lights,
        given_perturbation_sets=sets,
        scene_light_given=light_given,
        path=path,
    )


def protocol_files(folder: str | Path = PROTOCOLS_DIR) -> list[Path]:
    """The protocol files of a folder (default: the shipped ones, the papers' experiments and the CI gate), sorted."""
    return sorted(Path(folder).glob("*.toml"))


__all__ = [
    "TOP_LEVEL_OVERRIDES",
    "PaperEntry",
    "PaperFigure",
    "Protocol",
    "ProtocolFileError",
    "load_protocol",
    "protocol_files",
    "resolve_protocol_path",
    "shipped_protocols",
]
