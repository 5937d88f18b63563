"""Exceptions raised by the leg package.

Every error subclasses a built-in so callers can catch broadly (``ValueError``) or
precisely (``WorkspaceError``). Messages quote the value, the leg and the limit.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


class WorkspaceError(ValueError):
    """A pose lies outside a leg's workspace (stroke, joint cone or conditioning)."""


class SingularJacobianError(ValueError):
    """The leg Jacobian J_p is singular or too badly conditioned to invert."""


class NonFiniteInputError(ValueError):
    """An input array holds NaN or infinity."""


def require_finite(name: str, values: object) -> None:
    """Raise :class:`NonFiniteInputError` if ``values`` holds NaN or inf.

    Args:
        name: what the values are, quoted in the message.
        values: array-like to check.
    """
    import numpy as np

    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr.ravel()))
        raise NonFiniteInputError(
            f"{name} holds non-finite values at flat index {bad.tolist()}: {arr.ravel()[bad].tolist()}"
        )


def check_number(name: str, value: object) -> float:
    """Return ``value`` as a float; raise :class:`ConfigError` unless it is a finite number.

    Args:
        name: the field, quoted in the message.
        value: the value to check (a ``bool`` is refused: it is not a number here).
    """
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def check_positive(name: str, value: object) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number > 0."""
    if check_number(name, value) <= 0.0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")


def check_non_negative(name: str, value: object) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number >= 0."""
    if check_number(name, value) < 0.0:
        raise ConfigError(f"{name} must be >= 0, got {value!r}")


def reject_unknown_keys(data: Mapping[str, object], known: Iterable[str], what: str) -> None:
    """Raise :class:`ConfigError` naming every key of ``data`` outside ``known``.

    Args:
        data: the mapping (a TOML table) to check.
        known: the accepted keys.
        what: what the table configures, quoted as ``unknown {what} keys [...]``.
    """
    known = set(known)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown {what} keys {unknown}; known keys: {sorted(known)}")
