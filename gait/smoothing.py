"""Jerk-limited foot references: Ruckig retargeted every segment towards the nominal arch.

The community Ruckig has no tracking interface and no intermediate waypoints (those are
Ruckig Pro/cloud features and are never used here). Each foot gets one online
``Ruckig(3, control_period_s)`` (DoF x, y, z in the leg frame, time-synchronised) and is
driven by **per-segment retargeting with a minimum duration**:

* every ``ruckig_period_s`` (m control ticks), the current input state is set to the last
  produced reference (``OutputParameter.pass_to_input``), the target to the nominal state
  extrapolated to the end of the segment (``p + v dt + a dt^2 / 2, v + a dt, a`` with
  ``dt = (m - 1) control_period_s``, exact for m = 1) and ``minimum_duration`` to
  ``ruckig_period_s``;
* every control tick calls ``update``: on a new segment Ruckig computes the jerk-limited
  trajectory, on the other ticks it samples the same trajectory ``control_period_s`` further
  (an exact interpolation when the segment is coarser than the control rate).

When the nominal is within the limits the segment reaches it exactly in ``ruckig_period_s``,
so the reference *is* the nominal (deviation at the level of Ruckig's 1e-8 m tolerance);
when it is not (a gait start, a twist step, limits set below the arch's peaks), Ruckig takes
the time-optimal way towards it and the reference lags behind, every segment within the
limits. The produced references join with continuous position, velocity and acceleration
(each segment starts from the state the previous one produced), so the reference is a C^2
piecewise polynomial whose jerk never exceeds ``max_jerk_mps3``: finite differences of the
samples are averages of the true derivatives and obey the same bounds up to rounding.

Target states are kept strictly inside what Ruckig accepts (|a| < a_max and
|v| + a^2 / (2 j_max) < v_max, 1e-9 relative margin); a target that had to be clipped is
counted. Ruckig's ``Result`` is checked every tick: ``Working`` and ``Finished`` are fine, an
error result is retried once without the minimum duration (counted as a fallback) and then
raised as :class:`SmoothingError` naming the limits; a ``RuckigError`` exception (invalid
input) is raised the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError

from gait.config import SmoothingConfig
from gait.errors import GaitStateError, GaitTimeError, SmoothingError
from legs.errors import ConfigError, require_finite

_MARGIN: float = 1e-9
"""Relative margin that keeps Ruckig target states strictly inside the limits."""
_OK_RESULTS = (Result.Working, Result.Finished)


@dataclass
class SmootherStats:
    """Counters of a :class:`FootSmoother` since its last reset (mutable, updated in place).

    Attributes:
        ticks: control ticks produced.
        segments: Ruckig segments computed (all feet).
        limited_segments: segments that could not reach the nominal within ``ruckig_period_s``
            (the limits were active), over all feet.
        clipped_targets: targets whose velocity or acceleration had to be clipped to the limits.
        fallbacks: error results recovered by retrying without the minimum duration.
        max_deviation_m: largest |reference - nominal| seen (Euclidean, per foot) (m).
        max_deviation_leg: the foot where it happened (-1 if none).
        max_deviation_t_s: and when (s).
    """

    ticks: int = 0
    segments: int = 0
    limited_segments: int = 0
    clipped_targets: int = 0
    fallbacks: int = 0
    max_deviation_m: float = 0.0
    max_deviation_leg: int = -1
    max_deviation_t_s: float = math.nan


@dataclass(frozen=True)
class SmoothedFeet:
    """Jerk-limited foot references at one control tick (arrays owned by the smoother).

    The arrays are updated in place by the next :meth:`FootSmoother.update`; call
    :meth:`copy` to keep a sample.

    Attributes:
        t_s: time of the sample (s).
        positions_m: foot positions in each leg frame ``(n_legs, 3)`` (m).
        velocities_mps: foot velocities ``(n_legs, 3)`` (m/s).
        accelerations_mps2: foot accelerations ``(n_legs, 3)`` (m/s^2).
        jerks_mps3: foot jerks of the current segment ``(n_legs, 3)`` (m/s^3).
    """

    t_s: float
    positions_m: np.ndarray
    velocities_mps: np.ndarray
    accelerations_mps2: np.ndarray
    jerks_mps3: np.ndarray

    def copy(self) -> "SmoothedFeet":
        """A snapshot that later updates do not change."""
        return SmoothedFeet(self.t_s, self.positions_m.copy(), self.velocities_mps.copy(),
                            self.accelerations_mps2.copy(), self.jerks_mps3.copy())


def clip_target_state(velocity_mps: float, acceleration_mps2: float, max_velocity_mps: float,
                      max_acceleration_mps2: float, max_jerk_mps3: float) -> tuple[float, float, bool]:
    """Clip one DoF's target (v, a) so that Ruckig accepts it.

    Ruckig refuses |a| > a_max, |v| > v_max and a target from which the velocity limit would
    inevitably be crossed; |v| + a^2 / (2 j_max) <= v_max (1 - 1e-9) covers both directions.

    Returns:
        The clipped velocity (m/s), acceleration (m/s^2) and whether anything changed.
    """
    a_lim = max_acceleration_mps2 * (1.0 - _MARGIN)
    a = min(max(acceleration_mps2, -a_lim), a_lim)
    v_lim = max_velocity_mps * (1.0 - _MARGIN) - a * a / (2.0 * max_jerk_mps3)
    v = min(max(velocity_mps, -v_lim), v_lim)
    return v, a, (v != velocity_mps or a != acceleration_mps2)


class FootSmoother:
    """Jerk-limits the references of ``n_legs`` feet (3 DoF each) at the control rate.

    Lifecycle: :meth:`reset` once with the initial references, then :meth:`update` every
    ``control_period_s`` with the nominal state at that tick.

    Args:
        n_legs: number of feet (from the robot model).
        config: limits and periods.
        leg_names: names quoted in errors; ``"leg i"`` when omitted.
    """

    def __init__(self, n_legs: int, config: SmoothingConfig | None = None,
                 leg_names: Sequence[str] | None = None) -> None:
        if not isinstance(n_legs, int) or isinstance(n_legs, bool) or n_legs < 1:
            raise ConfigError(f"n_legs must be an integer >= 1, got {n_legs!r}")
        self.n_legs = n_legs
        self.config = config if config is not None else SmoothingConfig()
        names = [f"leg {i}" for i in range(n_legs)] if leg_names is None else list(leg_names)
        if len(names) != n_legs:
            raise ConfigError(f"leg_names must hold {n_legs} names, got {len(names)}")
        self.leg_names = names
        cfg = self.config
        self._v_max = [float(v) for v in cfg.max_velocity_mps]
        self._a_max = [float(a) for a in cfg.max_acceleration_mps2]
        self._j_max = [float(j) for j in cfg.max_jerk_mps3]
        self._m = cfg.ticks_per_segment
        self._dt = cfg.control_period_s
        self._lookahead_s = (self._m - 1) * self._dt
        self._segment_s = self._m * self._dt
        self._otg = [Ruckig(3, self._dt) for _ in range(n_legs)]
        self._inp = [InputParameter(3) for _ in range(n_legs)]
        self._out = [OutputParameter(3) for _ in range(n_legs)]
        for inp in self._inp:
            inp.max_velocity = self._v_max
            inp.max_acceleration = self._a_max
            inp.max_jerk = self._j_max
        self._pos = np.zeros((n_legs, 3))
        self._vel = np.zeros((n_legs, 3))
        self._acc = np.zeros((n_legs, 3))
        self._jerk = np.zeros((n_legs, 3))
        self._target = [0.0, 0.0, 0.0]
        self._target_v = [0.0, 0.0, 0.0]
        self._target_a = [0.0, 0.0, 0.0]
        self.stats = SmootherStats()
        self._t_prev_s = math.nan
        self._tick = 0
        self._ready = False
        self._fresh = True

    # Lifecycle ------------------------------------------------------------------------
    def reset(self, t_s: float, positions_m: np.ndarray, velocities_mps: np.ndarray | None = None,
              accelerations_mps2: np.ndarray | None = None) -> SmoothedFeet:
        """Start from given references (at rest when velocities/accelerations are omitted).

        Args:
            t_s: time of the initial sample (s).
            positions_m: initial foot positions ``(n_legs, 3)`` (m).
            velocities_mps: initial velocities ``(n_legs, 3)`` (m/s), zeros when omitted.
            accelerations_mps2: initial accelerations ``(n_legs, 3)`` (m/s^2), zeros when omitted.

        Returns:
            The initial sample (equal to the inputs).
        """
        shape = (self.n_legs, 3)
        pos = np.asarray(positions_m, dtype=float)
        vel = np.zeros(shape) if velocities_mps is None else np.asarray(velocities_mps, dtype=float)
        acc = np.zeros(shape) if accelerations_mps2 is None else np.asarray(accelerations_mps2, dtype=float)
        for name, arr in (("positions_m", pos), ("velocities_mps", vel), ("accelerations_mps2", acc)):
            if arr.shape != shape:
                raise ConfigError(f"{name} must have shape {shape}, got {arr.shape}")
            require_finite(f"smoother reset {name}", arr)
        self._pos[:] = pos
        self._vel[:] = vel
        self._acc[:] = acc
        self._jerk[:] = 0.0
        for i in range(self.n_legs):
            otg, inp, out = self._otg[i], self._inp[i], self._out[i]
            otg.reset()
            inp.current_position = pos[i].tolist()
            inp.current_velocity = vel[i].tolist()
            inp.current_acceleration = acc[i].tolist()
            inp.target_position = pos[i].tolist()
            inp.target_velocity = [0.0, 0.0, 0.0]
            inp.target_acceleration = [0.0, 0.0, 0.0]
        self.stats = SmootherStats()
        self._t_prev_s = float(t_s)
        self._tick = 0
        self._ready = True
        self._fresh = True
        return self._sample(float(t_s))

    def update(self, t_s: float, positions_m: np.ndarray, velocities_mps: np.ndarray,
               accelerations_mps2: np.ndarray) -> SmoothedFeet:
        """One control tick: the jerk-limited references at ``t_s`` given the nominal there.

        Args:
            t_s: time of this tick (s); exactly one ``control_period_s`` after the previous one
                (1e-6 relative tolerance).
            positions_m: nominal foot positions at ``t_s`` ``(n_legs, 3)`` (m).
            velocities_mps: nominal velocities ``(n_legs, 3)`` (m/s).
            accelerations_mps2: nominal accelerations ``(n_legs, 3)`` (m/s^2).

        Returns:
            The references (arrays updated in place).

        Raises:
            GaitStateError: called before :meth:`reset`.
            GaitTimeError: ``t_s`` is not one control period after the previous tick.
            SmoothingError: Ruckig failed; the message names the foot, the time and the limits.
        """
        if not self._ready:
            raise GaitStateError("FootSmoother.update called before reset")
        step = t_s - self._t_prev_s
        if abs(step - self._dt) > 1e-6 * self._dt + 1e-12:
            raise GaitTimeError(
                f"smoother tick at t={t_s!r} s is {step!r} s after the previous one; expected "
                f"control_period_s={self._dt}"
            )
        if not (np.all(np.isfinite(positions_m)) and np.all(np.isfinite(velocities_mps))
                and np.all(np.isfinite(accelerations_mps2))):
            require_finite("nominal foot positions_m", positions_m)
            require_finite("nominal foot velocities_mps", velocities_mps)
            require_finite("nominal foot accelerations_mps2", accelerations_mps2)
        new_segment = self._tick % self._m == 0
        look = self._lookahead_s
        stats = self.stats
        for i in range(self.n_legs):
            otg, inp, out = self._otg[i], self._inp[i], self._out[i]
            if new_segment:
                if not self._fresh:
                    out.pass_to_input(inp)
                p, v, a = positions_m[i], velocities_mps[i], accelerations_mps2[i]
                clipped = False
                for k in range(3):
                    pk, vk, ak = float(p[k]), float(v[k]), float(a[k])
                    if look > 0.0:
                        pk += (vk + 0.5 * ak * look) * look
                        vk += ak * look
                    vk, ak, changed = clip_target_state(vk, ak, self._v_max[k], self._a_max[k], self._j_max[k])
                    clipped = clipped or changed
                    self._target[k] = pk
                    self._target_v[k] = vk
                    self._target_a[k] = ak
                if clipped:
                    stats.clipped_targets += 1
                inp.target_position = self._target
                inp.target_velocity = self._target_v
                inp.target_acceleration = self._target_a
                inp.minimum_duration = self._segment_s
                self._run(i, t_s)
                stats.segments += 1
                if out.trajectory.duration > self._segment_s * (1.0 + 1e-9):
                    stats.limited_segments += 1
            else:
                self._run(i, t_s)
            self._pos[i] = out.new_position
            self._vel[i] = out.new_velocity
            self._acc[i] = out.new_acceleration
            self._jerk[i] = out.new_jerk
        dev = np.sqrt(np.einsum("ij,ij->i", self._pos - positions_m, self._pos - positions_m))
        worst = int(np.argmax(dev))
        if dev[worst] > stats.max_deviation_m:
            stats.max_deviation_m = float(dev[worst])
            stats.max_deviation_leg = worst
            stats.max_deviation_t_s = float(t_s)
        stats.ticks += 1
        self._fresh = False
        self._tick += 1
        self._t_prev_s = float(t_s)
        return self._sample(float(t_s))

    # Internals ------------------------------------------------------------------------
    def _limits_text(self) -> str:
        cfg = self.config
        return (f"max_velocity_mps={cfg.max_velocity_mps}, max_acceleration_mps2={cfg.max_acceleration_mps2}, "
                f"max_jerk_mps3={cfg.max_jerk_mps3}")

    def _run(self, i: int, t_s: float) -> Result:
        otg, inp, out = self._otg[i], self._inp[i], self._out[i]
        try:
            result = otg.update(inp, out)
            if result not in _OK_RESULTS and inp.minimum_duration is not None:
                inp.minimum_duration = None
                result = otg.update(inp, out)
                if result in _OK_RESULTS:
                    self.stats.fallbacks += 1
        except RuckigError as exc:
            raise SmoothingError(
                f"ruckig refused the reference of {self.leg_names[i]} at t={t_s:.4f} s "
                f"({self._limits_text()}): {str(exc).strip()}"
            ) from exc
        if result not in _OK_RESULTS:
            raise SmoothingError(
                f"ruckig failed with {result} for {self.leg_names[i]} at t={t_s:.4f} s, target "
                f"{list(inp.target_position)} m, {list(inp.target_velocity)} m/s, "
                f"{list(inp.target_acceleration)} m/s^2 within {self._limits_text()}"
            )
        return result

    def _sample(self, t_s: float) -> SmoothedFeet:
        return SmoothedFeet(t_s, self._pos, self._vel, self._acc, self._jerk)


__all__ = ["FootSmoother", "SmoothedFeet", "SmootherStats", "clip_target_state"]
