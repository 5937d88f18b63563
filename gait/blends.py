"""Blends: the smooth 0 -> 1 time scalings that host, posture and gait planner share.

Every function is pure and works on floats; the arithmetic is written once here so that a
change of blend is a change in one place.

- :func:`quintic_step`: ``10 x^3 - 15 x^4 + 6 x^5`` on ``[0, 1]`` (zero velocity and
  acceleration at both ends) with its first two derivatives in ``x``.
- :func:`smoothstep`: ``3 x^2 - 2 x^3`` of ``x`` clipped to ``[0, 1]`` (zero velocity at both
  ends).
- :func:`quintic_coefficients`: the quintic in ``tau`` in ``[0, 1]`` from a state (value, rate,
  acceleration) to a value at rest, for vectors.
"""

from __future__ import annotations

import numpy as np


def quintic_step(x: float) -> tuple[float, float, float]:
    """Quintic ``10x^3 - 15x^4 + 6x^5`` and its first two derivatives in ``x``; flat outside ``[0, 1]``."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    return (x**3 * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) ** 2, 60 * x * (1 - x) * (1 - 2 * x))


def smoothstep(x: float) -> float:
    """Smoothstep ``3x^2 - 2x^3`` of ``x`` clipped to ``[0, 1]``."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)
