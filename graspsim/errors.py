"""graspsim's own exceptions: each names what was wrong, where, and with which value."""

from __future__ import annotations

import difflib
import unicodedata
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pydantic import BaseModel, ValidationError


class GraspsimError(Exception):
    """Base of every error graspsim raises on purpose."""


class SpecError(GraspsimError, ValueError):
    """A spec (command-line value, TOML file, config field) is invalid: names the source, field and value."""

    def __init__(self, source: str, field: str, value: object, reason: str) -> None:
        self.source, self.field, self.value, self.reason = source, field, value, reason
        shown = shown_value(value)
        named = f"{field} {shown}" if field.startswith("-") else f"field '{field}' = {shown}"  # a flag as typed
        super().__init__(f"{source}: {named}: {reason}")


MAX_SHOWN_CHARS = 200  # a value echoed in a message: a 50 MB description is not printed whole


def shown_value(value: object) -> str:
    """repr(value) (control characters escaped), cut to MAX_SHOWN_CHARS with its length said."""
    text = repr(value)
    if len(text) <= MAX_SHOWN_CHARS:
        return text
    size = len(value) if isinstance(value, (str, bytes)) else len(text)
    return f"{text[: MAX_SHOWN_CHARS - 40]}... ({size:,} characters)"


def is_control_character(char: str) -> bool:
    """C0/C1 controls (ESC, CR, BEL, ...) and format characters (bidi overrides), which can rewrite a terminal."""
    return unicodedata.category(char) in ("Cc", "Cf")


def escape_controls(text: str) -> str:
    """`text` with every character a terminal acts on or hides (controls, format characters such as bidi
    overrides, line and paragraph separators: whatever str.isprintable refuses) written as repr writes it
    (\\x1b, \\u202e, \\u2028): a hostile path or value echoed in a message cannot move the cursor, clear the
    screen, break the line or reorder what the user reads."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def shown_path(path: object) -> str:
    """A path as a message prints it: as it is, or quoted and escaped (repr) where it holds a control character."""
    text = str(path)
    return repr(text) if any(is_control_character(c) for c in text) else text


class PolicyError(GraspsimError):
    """A policy could not be loaded or constructed (raised before any attempt runs)."""


class InvalidPredictionError(GraspsimError):
    """A policy returned a grasp that cannot be executed (NaN, outside the image, no depth, bad width)."""


def validation_spec_error(
    exc: ValidationError, source: str, model_at: Callable[[tuple[Any, ...]], type[BaseModel]], prefix: str = ""
) -> SpecError:
    """The first problem pydantic found in a TOML file (object sets, protocols) as a SpecError naming the file,
    the dotted key and the value.  A misspelled key is reported as itself, with the key it probably meant (the
    keys of `model_at(location)`), not as the required key it leaves missing, which pydantic lists first."""
    err = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")[0]
    loc = tuple(err["loc"])
    where = prefix + ".".join(str(part) for part in loc)
    if err["type"] == "extra_forbidden":
        known = list(model_at(loc).model_fields)
        guess = difflib.get_close_matches(str(loc[-1]), known, n=1)
        hint = f" (did you mean {guess[0]!r}?)" if guess else ""
        return SpecError(source, where, err.get("input"), f"unknown key{hint}; known keys: {', '.join(known)}")
    if err["type"] == "missing":
        return SpecError(source, where, None, "required key is missing")
    return SpecError(source, where, err.get("input"), err["msg"])
