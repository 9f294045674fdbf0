"""The target rule: how a clutter attempt picks the object it is about (nearest the image centre, topmost, or
of a named family), parsed from its text form.  A leaf beside the layout, so the config can check and parse a
rule without importing the scene that builds from the config (graspsim/config.py, graspsim/scene/layout.py).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from graspsim.errors import SpecError

if TYPE_CHECKING:
    from graspsim.scene.objects import ObjectSpec

DEFAULT_TARGET_RULE = "nearest_centre"
TargetKind = Literal["nearest_centre", "topmost", "class"]
_FAMILY_NAME = re.compile(r"^[a-z0-9_]+$")


@dataclass(frozen=True)
class TargetRule:
    """How a clutter attempt picks its target, parsed once from its text form (`SceneConfig.target_rule`).

    `nearest_centre` and `topmost` pick among whatever settled; `class` (written `class:FAMILY`) asks for an
    object of one family, so the pile is drawn to hold one and the policy is told the family.
    """

    kind: TargetKind
    family: str | None = None

    def __str__(self) -> str:
        return f"class:{self.family}" if self.kind == "class" else self.kind

    def members(self, objects: Sequence[ObjectSpec], set_name: str) -> list[int]:
        """Indices of the set's objects this rule can pick: all, or those of the family (an error if none)."""
        if self.family is None:
            return list(range(len(objects)))
        found = [k for k, o in enumerate(objects) if o.family == self.family]
        if not found:
            families = ", ".join(sorted({o.family for o in objects}))
            raise SpecError(
                "SceneConfig",
                "target_rule",
                str(self),
                f"object set {set_name!r} has no object of family {self.family!r}; its families: {families}",
            )
        return found


def parse_target_rule(text: object, source: str = "SceneConfig", field: str = "target_rule") -> TargetRule:
    """`nearest_centre`, `topmost` or `class:FAMILY`; anything else is a SpecError naming the field and text."""
    if not isinstance(text, str):
        raise SpecError(source, field, text, "must be a string: nearest_centre, topmost or class:FAMILY")
    kind, colon, family = text.partition(":")
    if kind in ("nearest_centre", "topmost") and not colon:
        return TargetRule(kind)  # type: ignore[arg-type]
    if kind == "class" and colon:
        if not _FAMILY_NAME.match(family):
            raise SpecError(source, field, text, "class:FAMILY needs a family name (lower case), e.g. class:box")
        return TargetRule("class", family)
    raise SpecError(source, field, text, "unknown target rule; known: nearest_centre, topmost, class:FAMILY")


def as_target_rule(rule: TargetRule | str) -> TargetRule:
    """A rule as given, or parsed from its text form."""
    return rule if isinstance(rule, TargetRule) else parse_target_rule(rule)


def target_class(rule: TargetRule | str) -> str | None:
    """The family a `class:FAMILY` target rule asks for (None for the other rules)."""
    return as_target_rule(rule).family
