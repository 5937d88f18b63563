"""Jerk-limited foot references: Ruckig retargeted every segment towards the nominal arch.

The community Ruckig has no tracking interface and no intermediate waypoints (those are
Ruckig Pro/cloud features and are never used here). Each foot gets one online
``Ruckig(3, control_period_s)`` (DoF x, y, z in the leg frame, time-synchronised) and is
driven by **per-segment retargeting with a minimum duration**:

* every ``ruckig_period_s`` (m control ticks), the current input state is set to the last
  produced reference, the target to the nominal state at
  the end of the segment and ``minimum_duration`` to ``ruckig_period_s``; ``update`` computes
  the jerk-limited segment and returns its state one control period in;
* on the other m - 1 ticks the same segment is sampled ``control_period_s`` further
  (``Trajectory.at_time``): an exact interpolation when Ruckig runs coarser than the control.

The segment that starts at tick k - 1 ends ``(m - 1) control_period_s`` after tick k, so the
caller hands :meth:`FootSmoother.update` the nominal **``lookahead_s = (m - 1) *
control_period_s`` ahead** of the tick (zero at m = 1; run the planner that much ahead).
Extrapolating the nominal instead is not good enough: over a 2 ms segment a position
inconsistency of 1e-9 m already needs several m/s^3 of jerk to absorb.

When the nominal is within the limits the segment reaches it exactly in ``ruckig_period_s``,
so the reference *is* the nominal (1e-11 m for the paper's arch). When it is not (limits set
below the arch's peaks, a step in the nominal) the segment is ``limited``, and Ruckig's
time-optimal way to the target *state* would treat a moving target as if it stopped there:
retargeted every cycle it falls far behind (140 mm with a jerk limit 3 % below the arch's
peak). So a limited segment towards a moving nominal aims instead at a **recovery state**:
the end of one constant-jerk segment chosen by a saturated cascade (position, velocity,
acceleration loops at ``recovery_rate_per_s`` x 1, 3, 9) and clipped so the end state is a
valid Ruckig target (:func:`recovery_jerk`); Ruckig still produces the segment, so every
limit holds. Measured on the paper's arch: 0.22 mm with the jerk limit at 1.8 m/s^3 (peak
1.86), 8.0 mm at 1.5 m/s^3, 1.5 mm with the acceleration limit at 0.45 m/s^2 (peak 0.49),
5.9 mm with the velocity limit at 0.30 m/s (peak 0.32), and back on the arch within 1e-9 m
after it (``docs/gait.md``). Towards a nominal at rest, Ruckig's time-optimal segment is
kept. Feasibility is still checked up front (:func:`gait.validation.validate_plan` refuses a
plan whose nominal exceeds the limits) and the planner's nominal is C^2 by construction.

The produced references join with continuous position, velocity and acceleration (each
segment starts from the state the previous one produced), so the reference is a C^2
piecewise polynomial whose jerk never exceeds ``max_jerk_mps3``: finite differences of the
samples are averages of the true derivatives and obey the same bounds up to rounding.

A one-period segment (m = 1, the default) whose outcome is certain is not handed to Ruckig
(:func:`gait.kernels.segment_shortcuts`): when three constant-jerk pieces reach the target
within every limit with a margin, Ruckig's segment lasts exactly one period and ends on the
target, so the state becomes the target; when the target is provably out of reach for every
duration Ruckig would still count as one period, the segment is limited and a moving
nominal's foot becomes its recovery target (itself surely reachable). Everything else goes to
Ruckig. Ruckig's own end states miss their targets by up to about 2e-11 m (its precision),
so the references differ from always asking Ruckig by that much (tests/test_gait_shortcuts.py).

Target states are kept strictly inside what Ruckig accepts (|a| < a_max and
|v| + a^2 / (2 j_b) < v_max with j_b = 0.99 j_max, 1e-9 relative margin); a target that had
to be clipped is counted. Ruckig's ``Result`` is checked every segment: ``Working`` and ``Finished`` are fine; an
error result or a ``RuckigError`` (the Python binding raises calculation errors such as
"error in step 2" as exceptions too) is retried without the minimum duration, then without
time synchronisation (counted as fallbacks), and finally raised as :class:`SmoothingError`
naming the foot, the time, the state and the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization, Trajectory

from gait import kernels
from gait.config import SmoothingConfig
from gait.errors import GaitStateError, GaitTimeError, SmoothingError
from legs.errors import ConfigError, require_finite

_OK_RESULTS = (Result.Working, Result.Finished)


@dataclass
class SmootherStats:
    """Counters of a :class:`FootSmoother` since its last reset (mutable, updated in place).

    Attributes:
        ticks: control ticks produced.
        segments: segments computed (all feet), by Ruckig or by a shortcut.
        ruckig_segments: of them, the segments Ruckig computed (a recovery retry counts once);
            the rest were one-period segments whose outcome was certain
            (:func:`gait.kernels.segment_shortcuts`).
        limited_segments: segments that could not reach the nominal within ``ruckig_period_s``
            (the limits were active), over all feet.
        clipped_targets: targets whose velocity or acceleration had to be clipped to the limits.
        recovery_segments: limited segments that aimed at the recovery state instead.
        fallbacks: Ruckig errors recovered by retrying without the minimum duration or
            without synchronisation.
        max_deviation_m: largest |reference - nominal| at the same time (Euclidean, per foot) (m).
        max_deviation_leg: the foot where it happened (-1 if none).
        max_deviation_t_s: and when (s).
    """

    ticks: int = 0
    segments: int = 0
    ruckig_segments: int = 0
    limited_segments: int = 0
    clipped_targets: int = 0
    recovery_segments: int = 0
    fallbacks: int = 0
    max_deviation_m: float = 0.0
    max_deviation_leg: int = -1
    max_deviation_t_s: float = math.nan


@dataclass(slots=True)
class SmoothedFeet:
    """Jerk-limited foot references at one control tick (arrays owned by the smoother).

    A plain record, built every tick (a frozen dataclass costs several times more to build);
    nothing assigns to its fields.

    The arrays are updated in place by the next :meth:`FootSmoother.update`; call
    :meth:`copy` to keep a sample.

    Attributes:
        t_s: time of the sample (s).
        positions_m: foot positions in each leg frame ``(n_legs, 3)`` (m).
        velocities_mps: foot velocities ``(n_legs, 3)`` (m/s).
        accelerations_mps2: foot accelerations ``(n_legs, 3)`` (m/s^2).
        jerks_mps3: mean foot jerks over the last control tick ``(n_legs, 3)`` (m/s^3).
        limited: ``(n_legs,)`` bool, True where the current segment could not reach the
            nominal within one ``ruckig_period_s`` (a limit was active).
    """

    t_s: float
    positions_m: np.ndarray
    velocities_mps: np.ndarray
    accelerations_mps2: np.ndarray
    jerks_mps3: np.ndarray
    limited: np.ndarray

    def copy(self) -> "SmoothedFeet":
        """A snapshot that later updates do not change."""
        return SmoothedFeet(self.t_s, self.positions_m.copy(), self.velocities_mps.copy(),
                            self.accelerations_mps2.copy(), self.jerks_mps3.copy(), self.limited.copy())


clip_target_state = kernels.clip_target_state
recovery_jerk = kernels.recovery_jerk
"""The smoother's scalar maths, compiled (:mod:`gait.kernels` documents them)."""


class FootSmoother:
    """Jerk-limits the references of ``n_legs`` feet (3 DoF each) at the control rate.

    Lifecycle: :meth:`reset` once with the initial references, then :meth:`update` every
    ``control_period_s`` with the nominal state :attr:`lookahead_s` ahead of the tick (only
    when :attr:`needs_nominal`). Everything is allocated here; a tick allocates only a few
    small lists for Ruckig.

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
        self._limits = tuple(np.array(x, dtype=float) for x in (self._v_max, self._a_max, self._j_max))
        self._m = cfg.ticks_per_segment
        self._dt = cfg.control_period_s
        self.lookahead_s: float = (self._m - 1) * self._dt
        """How far ahead of the tick the nominal handed to :meth:`update` must be (s)."""
        self._history = np.full((self._m, n_legs, 3), np.nan)
        self._segment_s = self._m * self._dt
        self._otg = [Ruckig(3, self._dt) for _ in range(n_legs)]
        self._inp = [InputParameter(3) for _ in range(n_legs)]
        self._out = [OutputParameter(3) for _ in range(n_legs)]
        self._traj: list[Trajectory | None] = [None] * n_legs
        for inp in self._inp:
            inp.max_velocity = self._v_max
            inp.max_acceleration = self._a_max
            inp.max_jerk = self._j_max
        # the state in one block (a compiled call per tick takes the blocks, not a dozen arrays):
        # position, velocity, acceleration, mean jerk, the previous acceleration, the last nominal's
        self._state = np.zeros((6, n_legs, 3))
        self._pos, self._vel, self._acc, self._jerk, self._acc_prev, self._nominal_acc = self._state
        self._have_nominal = False
        self._lim = np.array(self._limits)                                 # (3, 3): v, a, j per axis
        self._target_block = np.zeros((5, n_legs, 3))
        self._targets = tuple(self._target_block)                          # tv, ta, recovery p, v, a
        self._flags = np.zeros((3, n_legs), dtype=bool)                    # clipped, moving, limited
        self._counts = np.zeros((2, n_legs), dtype=np.int64)               # recovery clips, shortcut codes
        self._target_flags = (self._flags[0], self._flags[1], self._counts[0])
        self._limited = self._flags[2]
        self._codes = self._counts[1]                                      # gait.kernels.segment_shortcuts
        self.stats = SmootherStats()
        self._t_prev_s = math.nan
        self._tick = 0
        self._ready = False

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
        for i in range(self.n_legs):
            for k in range(3):
                if abs(vel[i, k]) > self._v_max[k] or abs(acc[i, k]) > self._a_max[k]:
                    raise ConfigError(
                        f"{self.leg_names[i]}: initial state v={vel[i, k]!r} m/s, a={acc[i, k]!r} m/s^2 on "
                        f"axis {'xyz'[k]} exceeds max_velocity_mps={self._v_max[k]} or "
                        f"max_acceleration_mps2={self._a_max[k]}"
                    )
        self._pos[:] = pos
        self._vel[:] = vel
        self._acc[:] = acc
        self._jerk[:] = 0.0
        self._limited[:] = False
        self._history[:] = np.nan
        self._have_nominal = False
        for otg in self._otg:
            otg.reset()
        self._traj = [None] * self.n_legs
        self.stats = SmootherStats()
        self._t_prev_s = float(t_s)
        self._tick = 0
        self._ready = True
        return self._sample(float(t_s))

    @property
    def needs_nominal(self) -> bool:
        """True if the next :meth:`update` starts a Ruckig segment and so needs the nominal.

        On the other ticks the nominal may be omitted (``None``): the planner then only has
        to run once per ``ruckig_period_s``.
        """
        return self._tick % self._m == 0

    def update(self, t_s: float, positions_m: np.ndarray | None, velocities_mps: np.ndarray | None = None,
               accelerations_mps2: np.ndarray | None = None) -> SmoothedFeet:
        """One control tick: the jerk-limited references at ``t_s``.

        Args:
            t_s: time of this tick (s); one ``control_period_s`` after the previous one
                (1e-6 relative tolerance).
            positions_m: nominal foot positions at ``t_s + lookahead_s`` ``(n_legs, 3)`` (m);
                may be None when :attr:`needs_nominal` is False (no deviation is recorded then).
            velocities_mps: nominal velocities there ``(n_legs, 3)`` (m/s).
            accelerations_mps2: nominal accelerations there ``(n_legs, 3)`` (m/s^2).

        Returns:
            The references (arrays updated in place; ``limited`` marks feet whose current
            segment could not reach the nominal in one ``ruckig_period_s``).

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
        phase = self._tick % self._m
        stats = self.stats
        if self._m == 1:
            # every tick starts a one-period segment: targets, shortcuts and the end of the tick in one
            # compiled call (gait.kernels.one_period_tick); Ruckig for the feet it leaves, then finish_tick
            if positions_m is None or velocities_mps is None or accelerations_mps2 is None:
                raise GaitStateError(f"FootSmoother.update at t={t_s!r} s starts a segment and needs the nominal")
            positions_m = np.asarray(positions_m, dtype=float)
            velocities_mps = np.asarray(velocities_mps, dtype=float)
            accelerations_mps2 = np.asarray(accelerations_mps2, dtype=float)
            finite, n_ask, n_recovery, n_clipped, n_recovery_clips, dev, worst = kernels.one_period_tick(
                self._state, positions_m, velocities_mps, accelerations_mps2, self._have_nominal, self._segment_s,
                self._lim, self.config.recovery_rate_per_s, self._target_block, self._flags, self._counts, self._dt,
                self._history, 0, 0)
            if not finite:
                require_finite("nominal foot positions_m", positions_m)
                require_finite("nominal foot velocities_mps", velocities_mps)
                require_finite("nominal foot accelerations_mps2", accelerations_mps2)
            stats.segments += self.n_legs
            stats.clipped_targets += n_clipped + n_recovery_clips
            stats.recovery_segments += n_recovery
            stats.limited_segments += n_recovery
            stats.ruckig_segments += n_ask
            self._have_nominal = True
            if n_ask:
                self._ask_ruckig(float(t_s), positions_m, True)
                dev, worst = kernels.finish_tick(self._state, self._dt, self._history, 0, positions_m, True, 0)
        else:
            self._acc_prev[:] = self._acc
            if phase == 0:
                if positions_m is None or velocities_mps is None or accelerations_mps2 is None:
                    raise GaitStateError(f"FootSmoother.update at t={t_s!r} s starts a segment and needs the nominal")
                positions_m = np.asarray(positions_m, dtype=float)
                velocities_mps = np.asarray(velocities_mps, dtype=float)
                accelerations_mps2 = np.asarray(accelerations_mps2, dtype=float)
                if not kernels.all_finite(positions_m, velocities_mps, accelerations_mps2):
                    require_finite("nominal foot positions_m", positions_m)
                    require_finite("nominal foot velocities_mps", velocities_mps)
                    require_finite("nominal foot accelerations_mps2", accelerations_mps2)
                self._new_segments(float(t_s), positions_m, velocities_mps, accelerations_mps2)
            else:
                offset_s = (phase + 1) * self._dt
                for i in range(self.n_legs):
                    traj = self._traj[i]
                    if traj is None:  # defensive for a failed segment
                        continue
                    p, v, a = traj.at_time(offset_s)
                    self._pos[i] = p
                    self._vel[i] = v
                    self._acc[i] = a
            # mean jerks, this tick's nominal into the history, the deviation from the nominal of this
            # instant (handed over lookahead_s ago; none recorded: NaN): gait.kernels.finish_tick
            have = positions_m is not None
            read = (self._tick - (self._m - 1)) % self._m if self._tick >= self._m - 1 else -1
            dev, worst = kernels.finish_tick(self._state, self._dt, self._history, self._tick % self._m,
                                             positions_m if have else self._pos, have, read)
        if dev > stats.max_deviation_m:
            stats.max_deviation_m = dev
            stats.max_deviation_leg = worst
            stats.max_deviation_t_s = float(t_s)
        stats.ticks += 1
        self._tick += 1
        self._t_prev_s = float(t_s)
        return self._sample(float(t_s))

    # Internals ------------------------------------------------------------------------
    def _new_segments(self, t_s: float, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> None:
        """Segments of ``ruckig_period_s`` > one control period: every foot's targets, then Ruckig."""
        stats = self.stats
        v_max, a_max, j_max = self._limits
        tv, ta, rp, rv, ra = self._targets
        clipped, moving, recovery_clips = self._target_flags
        stats.segments += self.n_legs
        kernels.segment_targets(self._pos, self._vel, self._acc, pos, vel, acc, self._nominal_acc,
                                self._have_nominal, self._segment_s, v_max, a_max, j_max,
                                self.config.recovery_rate_per_s, tv, ta, rp, rv, ra, clipped, moving, recovery_clips)
        self._codes[:] = kernels.ASK_RUCKIG
        stats.clipped_targets += int(np.count_nonzero(clipped))
        stats.ruckig_segments += self.n_legs
        self._ask_ruckig(t_s, pos, False)
        self._nominal_acc[:] = acc
        self._have_nominal = True

    def _ask_ruckig(self, t_s: float, pos: np.ndarray, single: bool) -> None:
        """Ruckig's segment for every foot whose code is ``ASK_RUCKIG`` (the recovery retry if limited)."""
        stats = self.stats
        seg = self._segment_s
        tv, ta, rp, rv, ra = self._targets
        _, moving, recovery_clips = self._target_flags
        codes = self._codes
        p_l, tv_l, ta_l, rp_l, rv_l, ra_l = (x.tolist() for x in (pos, tv, ta, rp, rv, ra))
        for i in range(self.n_legs):
            if codes[i] != kernels.ASK_RUCKIG:
                continue
            inp, out = self._inp[i], self._out[i]
            # the state the last segment ended on (Ruckig's own output, or a shortcut's target)
            inp.current_position = self._pos[i].tolist()
            inp.current_velocity = self._vel[i].tolist()
            inp.current_acceleration = self._acc[i].tolist()
            inp.target_position = p_l[i]
            inp.target_velocity = tv_l[i]
            inp.target_acceleration = ta_l[i]
            inp.minimum_duration = seg
            self._run(i, t_s)
            limited = self._is_limited(out)
            if limited and moving[i]:
                # a moving nominal cannot be reached in one segment: aim at the recovery state
                # (towards a nominal at rest, Ruckig's time-optimal segment is the answer)
                stats.clipped_targets += int(recovery_clips[i])
                inp.target_position = rp_l[i]
                inp.target_velocity = rv_l[i]
                inp.target_acceleration = ra_l[i]
                inp.minimum_duration = seg
                self._run(i, t_s)
                stats.recovery_segments += 1
            if limited:
                stats.limited_segments += 1
            self._limited[i] = limited
            if not single:
                self._traj[i] = out.trajectory
            self._pos[i] = out.new_position
            self._vel[i] = out.new_velocity
            self._acc[i] = out.new_acceleration

    def _is_limited(self, out: OutputParameter) -> bool:
        """True if the trajectory just computed lasts longer than one segment.

        Measured as the time left after this first sample: Ruckig keeps the previous
        trajectory and advances ``out.time`` when the input did not change.
        """
        return bool(out.trajectory.duration - out.time > self.lookahead_s + 1e-6 * self._segment_s)

    def _limits_text(self) -> str:
        cfg = self.config
        return (f"max_velocity_mps={cfg.max_velocity_mps}, max_acceleration_mps2={cfg.max_acceleration_mps2}, "
                f"max_jerk_mps3={cfg.max_jerk_mps3}")

    def _run(self, i: int, t_s: float) -> None:
        """One Ruckig update for foot i, with fallbacks; raise :class:`SmoothingError` if all fail.

        Attempts: the segment as set (time-synchronised, minimum duration); then without the
        minimum duration; then without synchronisation (each axis time-optimal on its own,
        which skips Ruckig's step 2, the part known to fail on rare inputs, ruckig issue #160).
        Every success after the first attempt counts as a fallback.
        """
        otg, inp, out = self._otg[i], self._inp[i], self._out[i]
        failures: list[str] = []
        for attempt in range(3):
            if attempt == 1:
                inp.minimum_duration = None
            elif attempt == 2:
                inp.synchronization = Synchronization.No
            try:
                result = otg.update(inp, out)
            except RuckigError as exc:  # invalid input, or a calculation error raised as exception
                failures.append(str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__)
                continue
            finally:
                if attempt == 2:
                    inp.synchronization = Synchronization.Time
            if result in _OK_RESULTS:
                if attempt:
                    self.stats.fallbacks += 1
                return
            failures.append(str(result))
        raise SmoothingError(
            f"ruckig failed for {self.leg_names[i]} at t={t_s:.4f} s ({'; '.join(failures)}), current "
            f"{list(inp.current_position)} m, {list(inp.current_velocity)} m/s, "
            f"{list(inp.current_acceleration)} m/s^2, target {list(inp.target_position)} m, "
            f"{list(inp.target_velocity)} m/s, {list(inp.target_acceleration)} m/s^2 within {self._limits_text()}"
        )

    def _sample(self, t_s: float) -> SmoothedFeet:
        return SmoothedFeet(t_s, self._pos, self._vel, self._acc, self._jerk, self._limited)


__all__ = ["FootSmoother", "SmoothedFeet", "SmootherStats", "clip_target_state", "recovery_jerk"]
