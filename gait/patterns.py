"""Gait patterns: phase offsets and duty factors of tripod, ripple and wave for N legs.

:class:`GaitPattern` says which legs swing when over one cycle; :func:`make_gait` builds the
named gaits; :func:`speed_for_stride` and :func:`stride_for_speed` convert between body speed
and stride over the ground (``docs/gait.md``).

Leg numbering (``docs/gait.md``): legs are numbered 0 .. n_legs - 1 counter-clockwise around
the body seen from above, starting front-left: for six legs 0 front-left, 1 middle-left,
2 rear-left, 3 rear-right, 4 middle-right, 5 front-right (the left side front to rear, then
the right side rear to front). Per-leg arrays are ``(n_legs, ...)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gait.config import GAIT_NAMES
from legs.errors import ConfigError

EVENT_TOL_S: float = 1e-9
"""Gait events (lift-off, touchdown) closer than this are simultaneous (s)."""


@dataclass(frozen=True)
class GaitPattern:
    """Phase offsets and duty factor of a periodic gait.

    Over one cycle the pattern phase runs from 0 to 1; leg i lifts off when the pattern
    phase equals ``lift_off_phases[i]``, swings for ``(1 - duty_factor)`` of the cycle, then
    stands for ``duty_factor`` of it.

    Attributes:
        name: label quoted in reports.
        lift_off_phases: pattern phase of each leg's lift-off, each in [0, 1), ``(n_legs,)``.
        duty_factor: stance fraction beta of the cycle, in (0, 1).
    """

    name: str
    lift_off_phases: tuple[float, ...]
    duty_factor: float

    def __post_init__(self) -> None:
        if not isinstance(self.lift_off_phases, tuple) or len(self.lift_off_phases) < 1:
            raise ConfigError(f"lift_off_phases must be a non-empty tuple, got {self.lift_off_phases!r}")
        for i, ph in enumerate(self.lift_off_phases):
            if not (isinstance(ph, (int, float)) and math.isfinite(ph) and 0.0 <= ph < 1.0):
                raise ConfigError(f"lift_off_phases[{i}] must be a number in [0, 1), got {ph!r}")
        b = self.duty_factor
        if not (isinstance(b, (int, float)) and math.isfinite(b) and 0.0 < b < 1.0):
            raise ConfigError(f"duty_factor must be a number in (0, 1), got {b!r}")

    @property
    def n_legs(self) -> int:
        """Number of legs of the pattern."""
        return len(self.lift_off_phases)

    @property
    def swing_fraction(self) -> float:
        """Fraction of the cycle each leg spends in swing (1 - duty factor)."""
        return 1.0 - self.duty_factor

    def in_swing_at(self, pattern_phase: float) -> np.ndarray:
        """Which legs the steady pattern has in swing at a pattern phase, ``(n_legs,)`` bool."""
        rel = np.mod(pattern_phase - np.asarray(self.lift_off_phases), 1.0)
        return rel < self.swing_fraction - EVENT_TOL_S


def make_gait(name: str, n_legs: int) -> GaitPattern:
    """A named gait for an even number of legs numbered as in the module docstring.

    With h = n_legs / 2 legs per side (left: 0 .. h-1 front to rear; right: h .. n-1 rear to
    front):

    * tripod: beta = 1/2; even legs lift at 0, odd legs at 1/2 (alternating around the body,
      so each group is front-left, rear-left, middle-right and its mirror for six legs);
    * ripple: beta = 1 - 2/n; each side a back-to-front wave with 1/h between neighbours,
      the right side half a cycle behind the left (two legs swing at a time, never on the
      same side);
    * wave: beta = 1 - 1/n; one leg at a time, left side rear to front then right side rear
      to front, 1/n apart.

    Raises:
        ConfigError: unknown name, or n_legs odd or < 4.
    """
    if name not in GAIT_NAMES:
        raise ConfigError(f"gait must be one of {GAIT_NAMES}, got {name!r}")
    if not isinstance(n_legs, int) or isinstance(n_legs, bool) or n_legs < 4 or n_legs % 2:
        raise ConfigError(f"named gaits need an even n_legs >= 4, got {n_legs!r}")
    half = n_legs // 2
    phases = [0.0] * n_legs
    if name == "tripod":
        for i in range(n_legs):
            phases[i] = 0.0 if i % 2 == 0 else 0.5
        beta = 0.5
    elif name == "ripple":
        for k in range(half):
            phases[half - 1 - k] = k / half
            phases[half + k] = math.fmod(k / half + 0.5, 1.0)
        beta = 1.0 - 2.0 / n_legs
    else:
        for k in range(half):
            phases[half - 1 - k] = k / n_legs
            phases[half + k] = (half + k) / n_legs
        beta = 1.0 - 1.0 / n_legs
    return GaitPattern(name, tuple(phases), beta)


def speed_for_stride(stride_m: float, swing_duration_s: float, duty_factor: float) -> float:
    """Body speed (m/s) at which a foot covers ``stride_m`` over the ground per cycle.

    v = stride / cycle = stride (1 - beta) / T_swing; the stance foot sweeps beta * stride
    relative to the hip.
    """
    return stride_m * (1.0 - duty_factor) / swing_duration_s


def stride_for_speed(speed_mps: float, swing_duration_s: float, duty_factor: float) -> float:
    """Stride over the ground (m) at body speed ``speed_mps``: v T_swing / (1 - beta)."""
    return speed_mps * swing_duration_s / (1.0 - duty_factor)


__all__ = ["EVENT_TOL_S", "GaitPattern", "make_gait", "speed_for_stride", "stride_for_speed"]
