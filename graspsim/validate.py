"""The checks every value a user gives passes, written once: config fields, command-line flags and protocol files
all refuse a bad value with the same reason.  A check returns the reason a value is refused, or None; the caller
names where the value came from (SpecError's source and field, or argparse's flag)."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Iterable
from typing import Any

Check = Callable[[Any], "str | None"]  # the reason a value is refused, or None


# --- checks ------------------------------------------------------------------------------------------------


def real(value: Any) -> str | None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return "must be a number"
    try:
        return None if math.isfinite(value) else "must be finite"
    except OverflowError:  # an int past what a float holds (10**400)
        return "must be a number a float holds (at most about 1.8e308)"


def positive(value: Any) -> str | None:
    return real(value) or (None if value > 0 else "must be positive")


def non_negative(value: Any) -> str | None:
    return real(value) or (None if value >= 0 else "must be zero or more")


def finite(value: Any) -> str | None:
    return real(value)


def count(value: Any) -> str | None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        return "must be a whole number"
    return None if value >= 1 else "must be at least 1"


def at_most(high: float, why: str, low: Check = positive, unit: str = "") -> Check:
    """`low`'s check, then an upper bound that says why (physical plausibility, or what a larger value costs):
    a value past it is a typo or a probe (1e300 overflows float32 images), never a setting."""

    def check(value: Any) -> str | None:
        return low(value) or (None if value <= high else f"must be at most {high:,g}{unit} ({why})")

    return check


def boolean(value: Any) -> str | None:
    return None if isinstance(value, bool) else "must be true or false"


def non_empty(value: Any) -> str | None:
    return None if isinstance(value, str) and value.strip() else "must be a non-empty name"


def one_of(names: Callable[[], Iterable[str]], optional: bool = False) -> Check:
    """A check that the value is one of a registry's names (None too, if optional)."""

    def check(value: Any) -> str | None:
        known = tuple(names())
        if (optional and value is None) or value in known:
            return None
        return f"unknown; known: {', '.join(known)}"

    return check


def at_least(low: float) -> Check:
    """A number no smaller than low."""
    return lambda value: real(value) or (None if value >= low else f"must be at least {low:g}")


def or_none(check: Check) -> Check:
    """`check`, or None (a field's 'not set')."""
    return lambda value: None if value is None else check(value)


def whole_number(least: int) -> Check:
    """An int (never a bool) no smaller than least: seeds and indices (least 0), counts (least 1).  A Python int
    only, not any Integral (numpy's): what it passes is written to JSON as it is (a protocol's overrides)."""

    def check(value: Any) -> str | None:
        if isinstance(value, bool) or not isinstance(value, int):
            return "must be a whole number"
        return None if value >= least else f"must be at least {least}"

    return check
