"""The foot arch: the paper's cycloid, traversed with a cubic time-scaling phase.

The paper's arch (stride S, height H, duration T) is the cycloid

    x = S (phi - sin phi) / (2 pi),    z = H (1 - cos phi) / 2,    phi = 2 pi t / T.

Its horizontal motion starts and ends at rest with zero acceleration, but its vertical
acceleration is z'' = 2 pi^2 H / T^2 (0.18 m/s^2 for the paper's arch) at lift-off and
touchdown, where the stance foot has none: an acceleration step, that is an infinite jerk,
twice per step.

**Form chosen here**: the same cycloid applied to a cubic phase,

    phi = 2 pi s(tau),    s(tau) = 3 tau^2 - 2 tau^3,    tau = t / T,

so the foot follows exactly the paper's geometric path (same width, same apex, same shape in
the x-z plane); only its timing changes. Because s'(0) = s'(1) = 0, every derivative of x and
z that the plain cycloid left non-zero at the ends now carries a factor s' and vanishes: near
lift-off z ~ 9 pi^2 H tau^4 and x ~ tau^6, so **velocity, acceleration and jerk are all zero
at both ends** and the jerk is continuous (the stance foot has zero velocity, acceleration
and jerk over the ground). Why cubic and not the quintic (or 7th-order) phase: the cubic is
the lowest-order polynomial with s' = 0 at both ends, which is all the cycloid needs, and it
keeps the peaks lowest. For the paper's arch (S = 0.32 m, H = 0.08 m, T = 3 s):

==================  ==========  ===========  ===========
phase               peak |v|    peak |a|     peak |j|
==================  ==========  ===========  ===========
plain (s = tau)     0.21 m/s    0.22 m/s^2   0.48 m/s^3  (a jumps by 0.18 m/s^2 at the ends)
cubic (this one)    0.32 m/s    0.49 m/s^2   1.90 m/s^3
quintic             0.40 m/s    0.76 m/s^2   3.86 m/s^3
==================  ==========  ===========  ===========

Peak horizontal speed is exactly 3 S / T (at mid-swing). The "modified cycloid" of cam
design (a sine-blended acceleration law) would also work but changes the path shape.

General form used by the foot planner: from a start point to an end point with a horizontal
displacement D (3,) (its z component lets a foot step onto a different height),

    p(t) = p0 + D c(tau) + H b(tau) e_z,    c = (phi - sin phi) / (2 pi),  b = (1 - cos phi) / 2.

Times outside [0, T] are clamped: before lift-off the arch rests at its start, after
touchdown at its end, with zero derivatives. All functions are vectorised over arrays of t.
Shapes: a scalar time gives ``(3,)``; times of shape ``(m,)`` give ``(m, 3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence, cast

import numpy as np

from gait.config import CycloidConfig
from legs.errors import ConfigError, require_finite

TWO_PI: float = 2.0 * math.pi


@dataclass(frozen=True)
class ArchProfile:
    """Unit arch profiles and their time derivatives, for any array shape of tau.

    ``c`` is the horizontal progress (0 to 1), ``b`` the vertical bump (0, 1 at the apex, 0);
    ``c_d`` = dc/dt (1/s), ``c_dd`` = d2c/dt2 (1/s^2), ``c_ddd`` = d3c/dt3 (1/s^3); same for b.

    Attributes:
        c: horizontal progress, shape of tau.
        c_d: its first time derivative (1/s).
        c_dd: its second time derivative (1/s^2).
        c_ddd: its third time derivative (1/s^3), None unless asked for.
        b: vertical bump, shape of tau.
        b_d: its first time derivative (1/s).
        b_dd: its second time derivative (1/s^2).
        b_ddd: its third time derivative (1/s^3), None unless asked for.
    """

    c: np.ndarray
    c_d: np.ndarray
    c_dd: np.ndarray
    c_ddd: np.ndarray | None
    b: np.ndarray
    b_d: np.ndarray
    b_dd: np.ndarray
    b_ddd: np.ndarray | None


def arch_profile(tau: np.ndarray | float, duration_s: np.ndarray | float, jerk: bool = True) -> ArchProfile:
    """Evaluate the unit arch at normalised times.

    Args:
        tau: normalised time t / T, any shape; values outside [0, 1] are clamped (the arch
            rests at an end with zero derivatives).
        duration_s: arch duration T (s), scalar or broadcastable to ``tau``; must be > 0.
        jerk: also compute the third derivatives (``c_ddd``, ``b_ddd`` are None otherwise).

    Returns:
        The profiles, each of the broadcast shape of ``tau`` and ``duration_s``.
    """
    u = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    dur = np.asarray(duration_s, dtype=float)
    s = u * u * (3.0 - 2.0 * u)
    s1 = 6.0 * u * (1.0 - u)          # ds/dtau
    s2 = 6.0 - 12.0 * u               # d2s/dtau2
    s3 = -12.0                        # d3s/dtau3
    phi = TWO_PI * s
    sin_phi = np.sin(phi)
    cos_phi = np.cos(phi)
    one_minus_cos = 1.0 - cos_phi
    # derivatives with respect to tau (see the module docstring for the closed forms)
    c = (phi - sin_phi) / TWO_PI
    c1 = one_minus_cos * s1
    c2 = TWO_PI * sin_phi * s1 * s1 + one_minus_cos * s2
    b = 0.5 * one_minus_cos
    b1 = math.pi * sin_phi * s1
    b2 = 2.0 * math.pi ** 2 * cos_phi * s1 * s1 + math.pi * sin_phi * s2
    inv = 1.0 / dur
    inv2 = inv * inv
    if not jerk:
        return ArchProfile(c, c1 * inv, c2 * inv2, None, b, b1 * inv, b2 * inv2, None)
    c3 = (TWO_PI * math.pi * 2.0 * cos_phi * s1 ** 3 + 3.0 * TWO_PI * sin_phi * s1 * s2
          + one_minus_cos * s3)
    b3 = (-4.0 * math.pi ** 3 * sin_phi * s1 ** 3 + 6.0 * math.pi ** 2 * cos_phi * s1 * s2
          + math.pi * sin_phi * s3)
    inv3 = inv2 * inv
    return ArchProfile(c, c1 * inv, c2 * inv2, c3 * inv3, b, b1 * inv, b2 * inv2, b3 * inv3)


class CycloidArch:
    """One foot arch from a start point, along a displacement, with a height and a duration.

    Positions are relative to the start (lift-off) point unless ``start_m`` is given.

    Args:
        displacement_m: lift-off to touchdown displacement D ``(3,)`` (m); usually horizontal.
        height_m: apex height H above the straight line lift-off to touchdown (m, > 0).
        duration_s: arch duration T (s, > 0).
        start_m: lift-off point ``(3,)`` (m) added to every position; zeros when omitted.

    Raises:
        ConfigError: a non-finite displacement, or a height or duration that is not > 0.
    """

    def __init__(self, displacement_m: Sequence[float] | np.ndarray, height_m: float, duration_s: float,
                 start_m: Sequence[float] | np.ndarray | None = None) -> None:
        disp = np.asarray(displacement_m, dtype=float).reshape(-1)
        if disp.shape != (3,) or not np.all(np.isfinite(disp)):
            raise ConfigError(f"displacement_m must be 3 finite numbers, got {displacement_m!r}")
        if not (isinstance(height_m, (int, float)) and math.isfinite(height_m) and height_m > 0.0):
            raise ConfigError(f"height_m must be a finite number > 0, got {height_m!r}")
        if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0.0):
            raise ConfigError(f"duration_s must be a finite number > 0, got {duration_s!r}")
        start = np.zeros(3) if start_m is None else np.asarray(start_m, dtype=float).reshape(-1)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ConfigError(f"start_m must be 3 finite numbers, got {start_m!r}")
        self.displacement_m = disp
        self.height_m = float(height_m)
        self.duration_s = float(duration_s)
        self.start_m = start
        self._up = np.array([0.0, 0.0, self.height_m])

    # Construction ---------------------------------------------------------------------
    @classmethod
    def from_config(cls, config: CycloidConfig) -> "CycloidArch":
        """The arch of a :class:`CycloidConfig`: stride along ``heading_rad``, from the origin."""
        direction = (math.cos(config.heading_rad), math.sin(config.heading_rad))
        return cls.along(direction, config.stride_m, config.height_m, config.duration_s)

    @classmethod
    def along(cls, direction_xy: Sequence[float] | np.ndarray, stride_m: float, height_m: float,
              duration_s: float) -> "CycloidArch":
        """An arch of width ``stride_m`` along a horizontal direction ``(2,)`` (normalised here).

        Raises:
            ConfigError: a zero or non-finite direction, or a negative stride.
        """
        d = np.asarray(direction_xy, dtype=float).reshape(-1)
        norm = float(np.hypot(d[0], d[1])) if d.shape == (2,) and np.all(np.isfinite(d)) else 0.0
        if norm <= 1e-12:
            raise ConfigError(f"direction_xy must be a finite non-zero 2-vector, got {direction_xy!r}")
        if not (isinstance(stride_m, (int, float)) and math.isfinite(stride_m) and stride_m >= 0.0):
            raise ConfigError(f"stride_m must be a finite number >= 0, got {stride_m!r}")
        return cls((stride_m * d[0] / norm, stride_m * d[1] / norm, 0.0), height_m, duration_s)

    # Evaluation -----------------------------------------------------------------------
    def _profile(self, t_s: np.ndarray | float, jerk: bool = False) -> ArchProfile:
        require_finite("arch time t_s", t_s)
        return arch_profile(np.asarray(t_s, dtype=float) / self.duration_s, self.duration_s, jerk)

    def _combine(self, c: np.ndarray, b: np.ndarray, offset: np.ndarray | None) -> np.ndarray:
        out = np.multiply.outer(c, self.displacement_m) + np.multiply.outer(b, self._up)
        return out if offset is None else out + offset

    def position(self, t_s: np.ndarray | float) -> np.ndarray:
        """Foot position at time(s) ``t_s`` since lift-off: ``(3,)`` or ``(m, 3)`` (m)."""
        p = self._profile(t_s)
        return self._combine(p.c, p.b, self.start_m)

    def velocity(self, t_s: np.ndarray | float) -> np.ndarray:
        """Foot velocity at ``t_s``: ``(3,)`` or ``(m, 3)`` (m/s)."""
        p = self._profile(t_s)
        return self._combine(p.c_d, p.b_d, None)

    def acceleration(self, t_s: np.ndarray | float) -> np.ndarray:
        """Foot acceleration at ``t_s``: ``(3,)`` or ``(m, 3)`` (m/s^2)."""
        p = self._profile(t_s)
        return self._combine(p.c_dd, p.b_dd, None)

    def jerk(self, t_s: np.ndarray | float) -> np.ndarray:
        """Foot jerk at ``t_s``: ``(3,)`` or ``(m, 3)`` (m/s^3)."""
        p = self._profile(t_s, jerk=True)
        return self._combine(cast(np.ndarray, p.c_ddd), cast(np.ndarray, p.b_ddd), None)

    def state(self, t_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``t_s`` in one evaluation (each as above)."""
        p = self._profile(t_s)
        return (self._combine(p.c, p.b, self.start_m), self._combine(p.c_d, p.b_d, None),
                self._combine(p.c_dd, p.b_dd, None))

    @property
    def peak_horizontal_speed_mps(self) -> float:
        """Peak horizontal foot speed, exactly 3 |D_xy| / T (reached at mid-swing)."""
        return 3.0 * float(np.hypot(self.displacement_m[0], self.displacement_m[1])) / self.duration_s


__all__ = ["ArchProfile", "CycloidArch", "arch_profile"]
