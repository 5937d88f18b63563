"""Exceptions raised by the leg package.

Every error subclasses a built-in so callers can catch broadly (``ValueError``) or
precisely (``WorkspaceError``). Messages quote the value, the leg and the limit.
"""

from __future__ import annotations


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
