"""Checks of configuration numbers in comms/ (one wording for every config; ValueError).

comms/ never imports sim/, so it does not use :func:`sim.bullet_common.check_number`; the
messages here are the ones the comms configs have always given, quoting the value.
"""

from __future__ import annotations

import math


def is_finite_number(value: object) -> bool:
    """True for an int or float (not a bool) that is neither NaN nor infinite."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_finite(name: str, value: object) -> None:
    """Raise ValueError unless ``value`` is a finite number (a bool is not one)."""
    if not is_finite_number(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")


def check_positive(name: str, value: object, optional: bool = False) -> None:
    """Raise ValueError unless ``value`` is a finite number > 0 (or None, when ``optional``)."""
    if optional and value is None:
        return
    if not (is_finite_number(value) and value > 0):                           # type: ignore[operator]
        either = "None or " if optional else ""
        raise ValueError(f"{name} must be {either}a finite number > 0, got {value!r}")
