"""Body motion: the C^2 body twist filter and SE(2) integration of the body pose.

The twist ``(3,)`` is [vx_mps, vy_mps, yaw_rate_radps] in the body frame; the body pose
``(3,)`` is [x_m, y_m, yaw_rad] in the world (odometry) frame (``docs/gait.md``).
"""

from __future__ import annotations

import math

import numpy as np

from gait import kernels
from gait.blends import quintic_coefficients


class TwistFilter:
    """Smooth body twist: a quintic blend from the current state to each new command.

    The twist ``(3,)`` is [vx_mps, vy_mps, yaw_rate_radps] in the body frame. A command at
    t0 blends from the filter's value, rate and second rate at t0 to the command (with zero
    rates) over ``ramp_s``, so the twist is C^2 in time and body acceleration peaks at
    1.875 * change / ramp_s.
    """

    def __init__(self, ramp_s: float) -> None:
        self.ramp_s = float(ramp_s)
        self._t0 = 0.0
        self._coef = quintic_coefficients(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), self.ramp_s)
        self.command = np.zeros(3)

    def reset(self, t_s: float, twist: np.ndarray | None = None) -> None:
        """Hold a constant twist ``(3,)`` (zeros when omitted) from ``t_s``."""
        w = np.zeros(3) if twist is None else np.asarray(twist, dtype=float)
        self._t0 = float(t_s)
        self._coef = quintic_coefficients(w, np.zeros(3), np.zeros(3), w, self.ramp_s)
        self.command = w.copy()

    def command_at(self, t_s: float, twist: np.ndarray) -> None:
        """Blend to ``twist`` ``(3,)`` starting at ``t_s``."""
        w, dw, ddw = self.evaluate(t_s)
        self._t0 = float(t_s)
        self.command = np.asarray(twist, dtype=float).copy()
        self._coef = quintic_coefficients(w, dw, ddw, self.command, self.ramp_s)

    @property
    def ramp_end_s(self) -> float:
        """Time at which the current blend ends (s)."""
        return self._t0 + self.ramp_s

    def values(self, t_s: np.ndarray) -> np.ndarray:
        """Twist at many times ``(m,)``: ``(m, 3)`` (vectorised :meth:`evaluate`, value only)."""
        tau = np.clip((np.asarray(t_s, dtype=float) - self._t0) / self.ramp_s, 0.0, 1.0)[:, None]
        c = self._coef
        out = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        out[tau[:, 0] >= 1.0] = self.command
        return out

    def evaluate(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Twist, its rate and its second rate at ``t_s``, each ``(3,)``."""
        d = self.ramp_s
        tau = (t_s - self._t0) / d
        c = self._coef
        if tau >= 1.0:
            return self.command.copy(), np.zeros(3), np.zeros(3)
        # the quintic and its two rates, compiled (gait.kernels.quintic_state):
        # w = c0 + tau (c1 + tau (c2 + tau (c3 + tau (c4 + tau c5)))), dw = dw/dtau / d, ddw = d2w/dtau2 / d^2
        k = c.shape[1]
        w, dw, ddw = np.empty(k), np.empty(k), np.empty(k)
        kernels.quintic_state(c, max(tau, 0.0), d, w, dw, ddw)
        return w, dw, ddw


def se2_step(pose: np.ndarray, twist: np.ndarray, h_s: float) -> np.ndarray:
    """Body pose ``(3,)`` [x, y, yaw] after moving with a constant body twist ``(3,)`` for ``h_s``."""
    vx, vy, w = twist
    dth = w * h_s
    if abs(dth) < 1e-9:
        s_over, c_over = 1.0 - dth * dth / 6.0, 0.5 * dth
    else:
        s_over, c_over = math.sin(dth) / dth, (1.0 - math.cos(dth)) / dth
    dx_b = (s_over * vx - c_over * vy) * h_s
    dy_b = (c_over * vx + s_over * vy) * h_s
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + c * dx_b - s * dy_b, pose[1] + s * dx_b + c * dy_b, pose[2] + dth])


def se2_compose(pose: np.ndarray, twists: np.ndarray, h_s: float) -> np.ndarray:
    """Pose ``(3,)`` after ``m`` successive constant-twist steps ``(m, 3)`` of ``h_s`` each.

    The same result as ``m`` calls of :func:`se2_step`, vectorised.
    """
    vx, vy, w = twists[:, 0], twists[:, 1], twists[:, 2]
    dth = w * h_s
    small = np.abs(dth) < 1e-9
    safe = np.where(small, 1.0, dth)
    s_over = np.where(small, 1.0 - dth * dth / 6.0, np.sin(safe) / safe)
    c_over = np.where(small, 0.5 * dth, (1.0 - np.cos(safe)) / safe)
    dx_b = (s_over * vx - c_over * vy) * h_s
    dy_b = (c_over * vx + s_over * vy) * h_s
    heading = pose[2] + np.concatenate(([0.0], np.cumsum(dth)[:-1]))
    c, s = np.cos(heading), np.sin(heading)
    return np.array([pose[0] + float(np.sum(c * dx_b - s * dy_b)), pose[1] + float(np.sum(s * dx_b + c * dy_b)),
                     pose[2] + float(np.sum(dth))])


__all__ = ["TwistFilter", "se2_compose", "se2_step"]
