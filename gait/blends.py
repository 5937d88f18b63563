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


def quintic_coefficients(q0: np.ndarray, dq0: np.ndarray, ddq0: np.ndarray, q1: np.ndarray,
                         duration_s: float) -> np.ndarray:
    """Coefficients ``(6, k)`` in tau of q(tau) from (q0, q0', q0'') to (q1, 0, 0) over tau in [0, 1].

    Args:
        q0: start value ``(k,)``.
        dq0: start rate ``(k,)`` per second.
        ddq0: start second rate ``(k,)`` per second squared.
        q1: end value ``(k,)``, reached at rest (zero rate and second rate).
        duration_s: blend duration (s); tau = (t - t0) / duration_s.

    Returns:
        ``[a0, ..., a5]`` with q(tau) = sum a_j tau^j, shape ``(6, k)``.
    """
    d = duration_s
    a0, a1, a2 = q0, dq0 * d, 0.5 * ddq0 * d * d
    dq = q1 - q0
    a3 = 10.0 * dq - 6.0 * a1 - 3.0 * a2
    a4 = -15.0 * dq + 8.0 * a1 + 3.0 * a2
    a5 = 6.0 * dq - 3.0 * a1 - a2
    return np.array([a0, a1, a2, a3, a4, a5])


__all__ = ["quintic_coefficients", "quintic_step", "smoothstep"]
