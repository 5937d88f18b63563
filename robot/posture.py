"""Smooth body-posture commands.

Quintic blends between body poses (zero velocity and acceleration at both ends), so every
leg follows a raise, lower or tilt together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gait.blends import quintic_step
from legs.errors import ConfigError, require_finite


@dataclass(frozen=True)
class PostureMove:
    """A blend from ``start`` to ``target`` body pose ``(6,)`` over ``duration_s`` from ``t0_s``."""

    t0_s: float
    duration_s: float
    start: np.ndarray
    target: np.ndarray

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f"posture duration_s must be a finite number > 0, got {self.duration_s!r}")
        require_finite("posture start", self.start)
        require_finite("posture target", self.target)
        # the pose and rate before and after the blend, computed once (a hold is asked for
        # them every tick): the same arithmetic as inside it
        object.__setattr__(self, "_ends", {})

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Body pose ``(6,)`` and its rate ``(6,)`` at time ``t_s``."""
        s = min(max((t_s - self.t0_s) / self.duration_s, 0.0), 1.0)
        if s == 0.0 or s == 1.0:
            ends = self._ends  # type: ignore[attr-defined]
            end = ends.get(s)
            if end is None:
                end = ends[s] = self._at(s)
            return end[0].copy(), end[1].copy()
        return self._at(s)

    def _at(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        blend, dblend_ds, _ = quintic_step(s)
        dblend = dblend_ds / self.duration_s
        delta = self.target - self.start
        return self.start + blend * delta, dblend * delta

    def done(self, t_s: float) -> bool:
        """True once the move has ended."""
        return t_s >= self.t0_s + self.duration_s
