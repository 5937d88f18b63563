"""Exceptions raised by the gait package.

Every error subclasses a built-in (through :mod:`legs.errors` where one fits) so callers can
catch broadly (``ValueError``, ``RuntimeError``) or precisely. Messages quote the value, the
leg, the time and the limit. Configuration errors reuse :class:`legs.errors.ConfigError`.
"""

from __future__ import annotations

import re

from legs.errors import ConfigError, WorkspaceError

_LIMIT_NAME = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)=")


class GaitWorkspaceError(WorkspaceError):
    """A planned or live foot reference leaves a leg's workspace; the gait is refused.

    Attributes:
        leg_index: index of the offending leg (0 .. n_legs - 1).
        leg_name: its name as quoted in the message (for example ``"leg 2"``).
        t_s: gait time of the offending sample (s).
        limit: name of the violated limit (a :class:`legs.config.LegConfig` field such as
            ``"base_cone_limit_deg"``), or ``""`` if it cannot be told.
    """

    def __init__(self, message: str, *, leg_index: int, leg_name: str, t_s: float, limit: str) -> None:
        super().__init__(message)
        self.leg_index = leg_index
        self.leg_name = leg_name
        self.t_s = t_s
        self.limit = limit

    @classmethod
    def from_workspace_error(cls, error: WorkspaceError, *, leg_index: int, leg_name: str, t_s: float,
                             context: str = "") -> "GaitWorkspaceError":
        """Wrap a leg's :class:`WorkspaceError` with the gait time and leg index.

        Args:
            error: the error raised by :meth:`legs.kinematics.Kinematics.inverse_checked`.
            leg_index: index of the leg.
            leg_name: its name.
            t_s: gait time of the sample (s).
            context: optional words on what was being checked (quoted in the message).
        """
        text = str(error)
        found = _LIMIT_NAME.findall(text)
        limit = found[-1] if found else ""
        where = f" ({context})" if context else ""
        message = f"gait refused: {leg_name} leaves its workspace at t={t_s:.4f} s{where}: {text}"
        return cls(message, leg_index=leg_index, leg_name=leg_name, t_s=t_s, limit=limit)


class GaitLimitError(ValueError):
    """A planned foot reference exceeds the smoothing limits (velocity, acceleration or jerk).

    Attributes:
        leg_index: index of the offending leg.
        t_s: gait time of the offending sample (s).
        limit: name of the violated :class:`gait.config.SmoothingConfig` field.
    """

    def __init__(self, message: str, *, leg_index: int, t_s: float, limit: str) -> None:
        super().__init__(message)
        self.leg_index = leg_index
        self.t_s = t_s
        self.limit = limit


class SmoothingError(RuntimeError):
    """Ruckig could not produce a jerk-limited foot reference; the message names the limits."""


class GaitStateError(RuntimeError):
    """A lifecycle call in the wrong state (update before reset, start while walking, ...)."""


class GaitTimeError(ValueError):
    """Gait time went backwards or does not match the configured control period."""


__all__ = ["ConfigError", "GaitLimitError", "GaitStateError", "GaitTimeError", "GaitWorkspaceError", "SmoothingError"]
