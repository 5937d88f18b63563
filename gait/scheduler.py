"""Gait scheduling and foot planning for N legs: tripod, ripple and wave, start/stop/switch.

Three parts, each with the ``reset(t_s)`` / ``update(t_s)`` lifecycle:

* :class:`GaitScheduler` decides, from the clock alone, which legs are in swing and how far
  (phase offsets and duty factors in ``docs/gait.md``).
* :class:`FootPlanner` turns a commanded body twist (vx_mps, vy_mps, yaw_rate_radps) and the
  schedule into foot positions, velocities and accelerations in each leg's frame: stance
  feet stay put on the ground while the body moves, swing feet follow the cycloid arch
  (:mod:`gait.cycloid`) over the ground from lift-off to a Raibert-like neutral foothold.
* :class:`WorkspaceGuard` and :func:`validate_plan` check references against each leg's
  workspace (:meth:`legs.kinematics.Kinematics.inverse_checked`) and the smoothing limits,
  and refuse a gait with :class:`gait.errors.GaitWorkspaceError` / :class:`GaitLimitError`.

Conventions (``docs/gait.md``): legs are numbered 0 .. n_legs - 1 counter-clockwise around
the body seen from above, starting front-left: for six legs 0 front-left, 1 middle-left,
2 rear-left, 3 rear-right, 4 middle-right, 5 front-right (the left side front to rear, then
the right side rear to front). Body frame: x forward, y left, z up. Each leg frame N is
yawed by ``leg_yaw_rad[i]`` (zero by default: parallel) from the body frame, with its origin
at the leg base (``leg_bases_m``, ``(n_legs, 3)`` in the body frame; both from the robot
model). Per-leg arrays are ``(n_legs, ...)``; a foot position is ``(3,)`` [x_m, y_m, z_m]
in its leg frame, a pose reference ``(6,)`` adds zero roll, pitch, yaw. The world
(odometry) frame is the body frame at :meth:`FootPlanner.reset`; the body pose in it is
``(3,)`` [x_m, y_m, yaw_rad].
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gait.config import GAIT_NAMES, CycloidConfig, GaitConfig, PlannerConfig
from gait.cycloid import arch_profile
from gait.errors import GaitLimitError, GaitStateError, GaitTimeError, GaitWorkspaceError
from legs.config import DEFAULT_LEG, LegConfig
from legs.errors import ConfigError, WorkspaceError, require_finite
from legs.kinematics import Kinematics

_EVENT_TOL_S: float = 1e-9
"""Events closer than this are simultaneous (s)."""


# ------------------------------------------------------------------------------------------
# Gait patterns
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
        return rel < self.swing_fraction - _EVENT_TOL_S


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


class GaitMode(enum.Enum):
    """What the scheduler is doing."""

    STANDING = "standing"
    WALKING = "walking"
    SWITCHING = "switching"
    STOPPING = "stopping"


@dataclass(frozen=True)
class GaitPhase:
    """Per-leg gait state at one instant (arrays owned by the scheduler, updated in place).

    Attributes:
        t_s: time (s).
        mode: standing, walking, switching or stopping.
        gait: name of the active pattern.
        in_swing: ``(n_legs,)`` bool.
        swing_phase: ``(n_legs,)`` progress of the current swing, 0 at lift-off to 1 at
            touchdown; 0 for stance legs.
        stance_phase: ``(n_legs,)`` time since touchdown over the nominal stance duration,
            clipped to [0, 1] (a leg held longer, at start or during a switch, stays at 1);
            0 for swing legs.
        lift_off_time_s: ``(n_legs,)`` time of the current or last lift-off (NaN if none).
        touchdown_time_s: ``(n_legs,)`` planned touchdown (swing) or last touchdown (stance).
        swing_duration_s: ``(n_legs,)`` duration of the current or last swing (s).
        lifted_off: ``(n_legs,)`` bool, a lift-off happened during this update.
        touched_down: ``(n_legs,)`` bool, a touchdown happened during this update (before any
            lift-off of the same leg in the same update).
    """

    t_s: float
    mode: GaitMode
    gait: str
    in_swing: np.ndarray
    swing_phase: np.ndarray
    stance_phase: np.ndarray
    lift_off_time_s: np.ndarray
    touchdown_time_s: np.ndarray
    swing_duration_s: np.ndarray
    lifted_off: np.ndarray
    touched_down: np.ndarray

    @property
    def n_stance(self) -> int:
        """Number of legs on the ground."""
        return int(self.in_swing.size - np.count_nonzero(self.in_swing))

    def copy(self) -> "GaitPhase":
        """A snapshot that later updates do not change."""
        return GaitPhase(self.t_s, self.mode, self.gait, self.in_swing.copy(), self.swing_phase.copy(),
                         self.stance_phase.copy(), self.lift_off_time_s.copy(), self.touchdown_time_s.copy(),
                         self.swing_duration_s.copy(), self.lifted_off.copy(), self.touched_down.copy())


# ------------------------------------------------------------------------------------------
class GaitScheduler:
    """Clock-driven gait scheduler for ``n_legs`` legs.

    Starting, switching and stopping never interrupt a swing and never start one out of
    phase: a pattern begins at an instant when every leg is on the ground, aligned so that
    the legs that have stood longest lift first, and legs the new pattern would have
    mid-swing wait on the ground for their next lift-off. Switching therefore first lets the
    current swings land (no new lift-off after the request) and begins the new pattern at the
    last touchdown. Stopping keeps the pattern but lets a leg lift off only if the caller's
    ``lift_off_mask`` asks for it (the foot planner asks while a foot is away from its final
    standing foothold); the scheduler is standing again when no leg swings and none asks.

    Args:
        gait: a name of ``GAIT_NAMES`` or a :class:`GaitPattern` for ``n_legs`` legs.
        n_legs: number of legs (from the robot model).
        cycle_s: gait cycle duration (s); swing lasts ``(1 - beta) cycle_s``.

    Raises:
        ConfigError: inconsistent arguments.
    """

    def __init__(self, gait: str | GaitPattern, n_legs: int, cycle_s: float) -> None:
        if not isinstance(n_legs, int) or isinstance(n_legs, bool) or n_legs < 1:
            raise ConfigError(f"n_legs must be an integer >= 1, got {n_legs!r}")
        self.n_legs = n_legs
        self._pattern, self._cycle_s = self._check_pattern(gait, cycle_s)
        n = n_legs
        self._in_swing = np.zeros(n, dtype=bool)
        self._swing_phase = np.zeros(n)
        self._stance_phase = np.zeros(n)
        self._lift_off_t = np.full(n, math.nan)
        self._touchdown_t = np.zeros(n)
        self._swing_dur = np.full(n, self.swing_duration_s)
        self._lifted = np.zeros(n, dtype=bool)
        self._touched = np.zeros(n, dtype=bool)
        self._next_lift_t = np.full(n, math.inf)
        self._stance_dur = np.full(n, self.stance_duration_s)
        self._mode = GaitMode.STANDING
        self._pending: tuple[GaitPattern, float] | None = None
        self._t_ref_s = 0.0
        self._next_event_s = -math.inf
        self._t_s = math.nan
        self._ready = False

    @classmethod
    def from_swing_duration(cls, gait: str | GaitPattern, n_legs: int, swing_duration_s: float) -> "GaitScheduler":
        """A scheduler whose cycle is ``swing_duration_s / (1 - beta)`` (the arch sets the swing)."""
        pattern = make_gait(gait, n_legs) if isinstance(gait, str) else gait
        if not (isinstance(swing_duration_s, (int, float)) and math.isfinite(swing_duration_s)
                and swing_duration_s > 0):
            raise ConfigError(f"swing_duration_s must be a finite number > 0, got {swing_duration_s!r}")
        return cls(pattern, n_legs, swing_duration_s / pattern.swing_fraction)

    def _check_pattern(self, gait: str | GaitPattern, cycle_s: float) -> tuple[GaitPattern, float]:
        pattern = make_gait(gait, self.n_legs) if isinstance(gait, str) else gait
        if not isinstance(pattern, GaitPattern):
            raise ConfigError(f"gait must be a gait name or a GaitPattern, got {gait!r}")
        if pattern.n_legs != self.n_legs:
            raise ConfigError(f"gait {pattern.name!r} has {pattern.n_legs} legs, the robot {self.n_legs}")
        if not (isinstance(cycle_s, (int, float)) and math.isfinite(cycle_s) and cycle_s > 0):
            raise ConfigError(f"cycle_s must be a finite number > 0, got {cycle_s!r}")
        return pattern, float(cycle_s)

    # Properties -----------------------------------------------------------------------
    @property
    def pattern(self) -> GaitPattern:
        """The active gait pattern."""
        return self._pattern

    @property
    def cycle_s(self) -> float:
        """Duration of one gait cycle (s)."""
        return self._cycle_s

    @property
    def swing_duration_s(self) -> float:
        """Swing duration of the active pattern, (1 - beta) cycle_s (s)."""
        return self._pattern.swing_fraction * self._cycle_s

    @property
    def stance_duration_s(self) -> float:
        """Nominal stance duration of the active pattern, beta cycle_s (s)."""
        return self._pattern.duty_factor * self._cycle_s

    @property
    def mode(self) -> GaitMode:
        """Current mode."""
        return self._mode

    @property
    def max_step_s(self) -> float:
        """Longest accepted time between two updates: a quarter of the shorter of swing and stance."""
        return 0.25 * min(self.swing_duration_s, self.stance_duration_s)

    # Lifecycle ------------------------------------------------------------------------
    def reset(self, t_s: float) -> GaitPhase:
        """Stand on all legs at ``t_s`` (every leg touched down at ``t_s``)."""
        require_finite("scheduler reset t_s", t_s)
        self._in_swing[:] = False
        self._lift_off_t[:] = math.nan
        self._touchdown_t[:] = t_s
        self._swing_dur[:] = self.swing_duration_s
        self._stance_dur[:] = self.stance_duration_s
        self._next_lift_t[:] = math.inf
        self._mode = GaitMode.STANDING
        self._pending = None
        self._t_s = float(t_s)
        self._ready = True
        self._lifted[:] = False
        self._touched[:] = False
        self._next_event_s = -math.inf
        return self._phase()

    def start(self, t_s: float) -> None:
        """Begin walking at ``t_s`` (the first lift-off happens at ``t_s``).

        Raises:
            GaitStateError: not standing, or before :meth:`reset`.
        """
        self._require_ready("start")
        self._check_command_time(t_s, "start")
        if self._mode is not GaitMode.STANDING:
            raise GaitStateError(f"start at t={t_s:.4f} s: the scheduler is {self._mode.value}, not standing")
        self._begin_pattern(float(t_s))
        self._mode = GaitMode.WALKING
        self._next_event_s = -math.inf

    def stop(self, t_s: float) -> None:
        """Stop walking: no lift-off unless asked by ``lift_off_mask``; standing when all landed.

        A pending gait switch is dropped. A no-op when already standing or stopping.
        """
        self._require_ready("stop")
        self._check_command_time(t_s, "stop")
        if self._mode in (GaitMode.STANDING, GaitMode.STOPPING):
            return
        if self._mode is GaitMode.SWITCHING:
            self._pending = None
            self._advance_lift_times(float(t_s))
        self._mode = GaitMode.STOPPING
        self._next_event_s = -math.inf

    def switch_gait(self, t_s: float, gait: str | GaitPattern, cycle_s: float | None = None) -> None:
        """Switch to another gait at the next instant all legs are on the ground.

        Args:
            t_s: time of the request (s); no lift-off happens after it until the switch.
            gait: the new gait (name or pattern).
            cycle_s: its cycle (s); when omitted the swing duration is kept, so the arch
                keeps its timing: cycle_s = swing_duration_s / (1 - beta_new).

        Raises:
            GaitStateError: while stopping.
        """
        self._require_ready("switch_gait")
        self._check_command_time(t_s, "switch_gait")
        probe = make_gait(gait, self.n_legs) if isinstance(gait, str) else gait
        cycle = self.swing_duration_s / probe.swing_fraction if cycle_s is None else cycle_s
        pattern, cycle = self._check_pattern(probe, cycle)
        if self._mode is GaitMode.STOPPING:
            raise GaitStateError(f"switch_gait at t={t_s:.4f} s: the scheduler is stopping")
        if self._mode is GaitMode.STANDING:
            self._pattern, self._cycle_s = pattern, cycle
            return
        self._pending = (pattern, cycle)
        self._mode = GaitMode.SWITCHING
        self._next_event_s = -math.inf
        if not np.any(self._in_swing):
            self._switch_now(float(t_s))

    def pattern_phase(self, t_s: float) -> float:
        """Pattern phase in [0, 1) at ``t_s`` of the active pattern (walking or stopping)."""
        return math.fmod((t_s - self._t_ref_s) / self._cycle_s, 1.0) % 1.0

    def update(self, t_s: float, lift_off_mask: np.ndarray | None = None) -> GaitPhase:
        """Advance to ``t_s`` and return the per-leg phase.

        Args:
            t_s: time (s), not before the previous update and at most :attr:`max_step_s` after.
            lift_off_mask: ``(n_legs,)`` bool, used only while stopping: True lets a leg take
                its scheduled lift-off. None while stopping means no more lift-offs.

        Returns:
            The phase (arrays updated in place; ``copy()`` to keep one).

        Raises:
            GaitStateError: before :meth:`reset`.
            GaitTimeError: time went backwards or jumped more than :attr:`max_step_s`.
        """
        self._require_ready("update")
        t = float(t_s)
        step = t - self._t_s
        if step < -_EVENT_TOL_S:
            raise GaitTimeError(f"scheduler time went backwards: t={t!r} s after t={self._t_s!r} s")
        if step > self.max_step_s + _EVENT_TOL_S:
            raise GaitTimeError(
                f"scheduler step {step:.6g} s exceeds max_step_s={self.max_step_s:.6g} s "
                "(a quarter of the shorter of swing and stance)"
            )
        if lift_off_mask is not None:
            lift_off_mask = np.asarray(lift_off_mask, dtype=bool)
            if lift_off_mask.shape != (self.n_legs,):
                raise ConfigError(f"lift_off_mask must have shape ({self.n_legs},), got {lift_off_mask.shape}")
        self._lifted[:] = False
        self._touched[:] = False
        self._process_events(t, lift_off_mask)
        if (self._mode is GaitMode.STOPPING and not np.any(self._in_swing)
                and (lift_off_mask is None or not np.any(lift_off_mask))):
            self._mode = GaitMode.STANDING
            self._next_lift_t[:] = math.inf
            self._next_event_s = math.inf
        self._t_s = max(t, self._t_s)
        return self._phase()

    # Internals ------------------------------------------------------------------------
    def _require_ready(self, what: str) -> None:
        if not self._ready:
            raise GaitStateError(f"GaitScheduler.{what} called before reset")

    def _check_command_time(self, t_s: float, what: str) -> None:
        require_finite(f"{what} t_s", t_s)
        if t_s < self._t_s - _EVENT_TOL_S:
            raise GaitTimeError(f"{what} at t={t_s!r} s is before the last update at t={self._t_s!r} s")

    def _process_events(self, t: float, mask: np.ndarray | None) -> None:
        active = self._mode in (GaitMode.WALKING, GaitMode.STOPPING)
        if t < self._next_event_s - _EVENT_TOL_S:  # cached: nothing happens before the next event
            return
        try:
            self._process_events_loop(t, mask, active)
        finally:
            self._refresh_next_event()

    def _refresh_next_event(self) -> None:
        swing = self._in_swing
        t_td = float(np.min(self._touchdown_t[swing])) if np.any(swing) else math.inf
        active = self._mode in (GaitMode.WALKING, GaitMode.STOPPING)
        t_lo = float(np.min(self._next_lift_t)) if active else math.inf
        self._next_event_s = min(t_td, t_lo)

    def _process_events_loop(self, t: float, mask: np.ndarray | None, active: bool) -> None:
        for _ in range(8 * self.n_legs + 8):
            swing = self._in_swing
            t_td = float(np.min(self._touchdown_t[swing])) if np.any(swing) else math.inf
            t_lo = float(np.min(self._next_lift_t)) if active else math.inf
            t_ev = min(t_td, t_lo)
            if t_ev > t + _EVENT_TOL_S:
                return
            if t_td <= t_lo + _EVENT_TOL_S:
                legs = np.flatnonzero(swing & (self._touchdown_t <= t_td + _EVENT_TOL_S))
                self._in_swing[legs] = False
                self._touched[legs] = True
                if self._mode is GaitMode.SWITCHING and not np.any(self._in_swing):
                    self._switch_now(t_td)
                    active = True
            else:
                legs = np.flatnonzero(self._next_lift_t <= t_lo + _EVENT_TOL_S)
                for i in legs:
                    go = not self._in_swing[i] and (
                        self._mode is GaitMode.WALKING or (mask is not None and bool(mask[i])))
                    if go:
                        lift = float(self._next_lift_t[i])
                        self._in_swing[i] = True
                        self._lifted[i] = True
                        self._lift_off_t[i] = lift
                        self._swing_dur[i] = self.swing_duration_s
                        self._touchdown_t[i] = lift + self.swing_duration_s
                        self._stance_dur[i] = self.stance_duration_s
                    self._next_lift_t[i] += self._cycle_s
        raise GaitStateError(f"scheduler event loop did not settle at t={t:.4f} s")  # pragma: no cover

    def _switch_now(self, t0: float) -> None:
        if self._pending is None:  # pragma: no cover - guarded by the mode
            return
        self._pattern, self._cycle_s = self._pending
        self._pending = None
        self._begin_pattern(t0)
        self._mode = GaitMode.WALKING

    def _first_lifts(self, t0: float, t_ref: float) -> np.ndarray:
        phases = np.asarray(self._pattern.lift_off_phases)
        # lift times t_ref + (phase + m) cycle, first one not before t0
        m = np.ceil((t0 - _EVENT_TOL_S - t_ref) / self._cycle_s - phases)
        return t_ref + (phases + m) * self._cycle_s

    def _begin_pattern(self, t0: float) -> None:
        """Align the pattern at t0 so the legs standing longest lift first (min-max stance)."""
        phases = np.asarray(self._pattern.lift_off_phases)
        age = t0 - self._touchdown_t
        best_cost, best_ref = math.inf, t0
        for k in range(self.n_legs):
            t_ref = t0 - phases[k] * self._cycle_s
            lifts = self._first_lifts(t0, t_ref)
            cost = float(np.max(age + (lifts - t0)))
            if cost < best_cost - 1e-9:
                best_cost, best_ref = cost, t_ref
        self._t_ref_s = best_ref
        self._next_lift_t[:] = self._first_lifts(t0, best_ref)

    def _advance_lift_times(self, t0: float) -> None:
        self._next_lift_t[:] = self._first_lifts(t0, self._t_ref_s)

    def _phase(self) -> GaitPhase:
        t = self._t_s
        swing = self._in_swing
        np.clip((t - self._lift_off_t) / self._swing_dur, 0.0, 1.0, out=self._swing_phase)
        self._swing_phase[~swing] = 0.0
        np.clip((t - self._touchdown_t) / self._stance_dur, 0.0, 1.0, out=self._stance_phase)
        self._stance_phase[swing] = 0.0
        return GaitPhase(t, self._mode, self._pattern.name, self._in_swing, self._swing_phase, self._stance_phase,
                         self._lift_off_t, self._touchdown_t, self._swing_dur, self._lifted, self._touched)



# ------------------------------------------------------------------------------------------
# Body twist filter and SE(2) integration
def _quintic_coefficients(q0: np.ndarray, dq0: np.ndarray, ddq0: np.ndarray, q1: np.ndarray,
                          duration_s: float) -> np.ndarray:
    """Coefficients ``(6, k)`` in tau of q(tau) from (q0, q0', q0'') to (q1, 0, 0) over tau in [0, 1]."""
    d = duration_s
    a0, a1, a2 = q0, dq0 * d, 0.5 * ddq0 * d * d
    dq = q1 - q0
    a3 = 10.0 * dq - 6.0 * a1 - 3.0 * a2
    a4 = -15.0 * dq + 8.0 * a1 + 3.0 * a2
    a5 = 6.0 * dq - 3.0 * a1 - a2
    return np.array([a0, a1, a2, a3, a4, a5])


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
        self._coef = _quintic_coefficients(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), self.ramp_s)
        self.command = np.zeros(3)

    def reset(self, t_s: float, twist: np.ndarray | None = None) -> None:
        """Hold a constant twist ``(3,)`` (zeros when omitted) from ``t_s``."""
        w = np.zeros(3) if twist is None else np.asarray(twist, dtype=float)
        self._t0 = float(t_s)
        self._coef = _quintic_coefficients(w, np.zeros(3), np.zeros(3), w, self.ramp_s)
        self.command = w.copy()

    def command_at(self, t_s: float, twist: np.ndarray) -> None:
        """Blend to ``twist`` ``(3,)`` starting at ``t_s``."""
        w, dw, ddw = self.evaluate(t_s)
        self._t0 = float(t_s)
        self.command = np.asarray(twist, dtype=float).copy()
        self._coef = _quintic_coefficients(w, dw, ddw, self.command, self.ramp_s)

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
        tau = max(tau, 0.0)
        w = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        dw = (c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))) / d
        ddw = (2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))) / (d * d)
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


# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FootTargets:
    """Nominal foot references of all legs at one instant (arrays owned by the planner).

    Attributes:
        t_s: time (s).
        positions_m: foot positions in each leg frame ``(n_legs, 3)`` (m); z is
            ``-joint_plane_height_m`` on the ground plus the arch height in swing.
        velocities_mps: their time derivatives ``(n_legs, 3)`` (m/s).
        accelerations_mps2: second derivatives ``(n_legs, 3)`` (m/s^2).
        phase: the scheduler's phase at ``t_s``.
        body_pose: body pose in the world (odometry) frame ``(3,)`` [x_m, y_m, yaw_rad].
        body_twist: body twist ``(3,)`` [vx_mps, vy_mps, yaw_rate_radps] in the body frame.
    """

    t_s: float
    positions_m: np.ndarray
    velocities_mps: np.ndarray
    accelerations_mps2: np.ndarray
    phase: GaitPhase
    body_pose: np.ndarray
    body_twist: np.ndarray

    def copy(self) -> "FootTargets":
        """A snapshot that later updates do not change."""
        return FootTargets(self.t_s, self.positions_m.copy(), self.velocities_mps.copy(),
                           self.accelerations_mps2.copy(), self.phase.copy(), self.body_pose.copy(),
                           self.body_twist.copy())

    def poses(self) -> np.ndarray:
        """Per-leg pose references ``(n_legs, 6)``: [x, y, z, 0, 0, 0] in each leg frame."""
        return foot_poses(self.positions_m)


def foot_poses(positions_m: np.ndarray) -> np.ndarray:
    """Pose references ``(n_legs, 6)`` [x_m, y_m, z_m, 0, 0, 0] from foot positions ``(n_legs, 3)``."""
    pos = np.asarray(positions_m, dtype=float)
    out = np.zeros((pos.shape[0], 6))
    out[:, :3] = pos
    return out


def _check_bases(leg_bases_m: np.ndarray) -> np.ndarray:
    bases = np.array(leg_bases_m, dtype=float)
    if bases.ndim != 2 or bases.shape[1] != 3 or bases.shape[0] < 1:
        raise ConfigError(f"leg_bases_m must have shape (n_legs, 3), got {bases.shape}")
    require_finite("leg_bases_m", bases)
    return bases


class FootPlanner:
    """Foot references of all legs from a commanded body twist and a :class:`GaitScheduler`.

    Stance feet stay fixed on the ground (world frame) and so move backwards in the leg
    frame as the body advances or turns. At lift-off a swing foot gets its next foothold:
    the point under its hip (leg-frame x = y = 0) at the middle of the coming stance,
    predicted with the commanded twist (Raibert-like neutral point), so the stance
    trajectory is centred under the hip. The swing follows the cubic-phase cycloid
    (:mod:`gait.cycloid`) over the ground from the lift-off point to that foothold, so its
    velocity, acceleration and jerk over the ground vanish at both ends and the leg-frame
    reference is C^2 through every lift-off and touchdown. The twist is blended (quintic,
    ``twist_ramp_s``) so start, stop and speed changes are C^2 too.

    Args:
        scheduler: the gait scheduler (owned by the planner from now on).
        leg_bases_m: leg base positions in the body frame ``(n_legs, 3)`` (m); the robot model
            owns them.
        arch: arch options (``height_m`` is used; the swing duration comes from the scheduler).
        config: planner options.
        leg: leg geometry (the foot's neutral height is ``-joint_plane_height_m``).
        leg_yaw_rad: yaw of each leg frame about z relative to the body frame ``(n_legs,)``
            (rad; ``RobotConfig.hip_yaw_rad``); zeros (frames parallel to the body) when omitted.
    """

    def __init__(self, scheduler: GaitScheduler, leg_bases_m: np.ndarray, arch: CycloidConfig | None = None,
                 config: PlannerConfig | None = None, leg: LegConfig = DEFAULT_LEG,
                 leg_yaw_rad: Sequence[float] | np.ndarray | None = None) -> None:
        bases = _check_bases(leg_bases_m)
        if bases.shape[0] != scheduler.n_legs:
            raise ConfigError(f"leg_bases_m has {bases.shape[0]} legs, the scheduler {scheduler.n_legs}")
        yaw = np.zeros(bases.shape[0]) if leg_yaw_rad is None else np.asarray(leg_yaw_rad, dtype=float).reshape(-1)
        if yaw.shape != (bases.shape[0],) or not np.all(np.isfinite(yaw)):
            raise ConfigError(f"leg_yaw_rad must hold {bases.shape[0]} finite angles, got {leg_yaw_rad!r}")
        self._leg_cos = np.cos(yaw)
        self._leg_sin = np.sin(yaw)
        self.leg_yaw_rad = yaw
        self.scheduler = scheduler
        self.n_legs = scheduler.n_legs
        self.arch = arch if arch is not None else CycloidConfig()
        self.config = config if config is not None else PlannerConfig()
        self.leg = leg
        self.leg_bases_m = bases
        self._hip_xy = bases[:, :2].copy()
        self._z0 = -leg.joint_plane_height_m
        n = self.n_legs
        self._twist = TwistFilter(self.config.twist_ramp_s)
        self._pending_twist = np.zeros(3)
        self._pose = np.zeros(3)
        self._foot_w = np.zeros((n, 2))          # stance foothold / swing lift-off point (world)
        self._disp_w = np.zeros((n, 2))          # swing displacement (world)
        self._final_w = np.zeros((n, 2))         # final standing footholds when stopping
        self._pos = np.zeros((n, 3))
        self._vel = np.zeros((n, 3))
        self._acc = np.zeros((n, 3))
        self._body_twist = np.zeros(3)
        self._tau = np.zeros(n)
        self._t_s = math.nan
        self._ready = False
        self._phase: GaitPhase | None = None

    # Lifecycle ------------------------------------------------------------------------
    def reset(self, t_s: float) -> FootTargets:
        """Stand at ``t_s``: body at the world origin, every foot under its hip, at rest."""
        require_finite("planner reset t_s", t_s)
        self._t_s = float(t_s)
        self._pose[:] = 0.0
        self._twist.reset(t_s)
        self._pending_twist[:] = 0.0
        self._phase = self.scheduler.reset(t_s)
        self._foot_w[:] = self._hip_xy
        self._disp_w[:] = 0.0
        self._ready = True
        self._compute(self._t_s)
        return self._targets()

    def start(self, t_s: float, twist: Sequence[float] | np.ndarray | None = None) -> None:
        """Start walking at ``t_s`` and blend to ``twist`` ``(3,)`` (or the last one set)."""
        self._require_ready("start")
        w = self._pending_twist.copy() if twist is None else self._check_twist(twist)
        self.scheduler.start(t_s)  # raises unless standing
        self._pending_twist[:] = w
        self._advance_body(t_s)
        self._twist.command_at(t_s, w)

    def set_twist(self, t_s: float, twist: Sequence[float] | np.ndarray) -> None:
        """Command a body twist ``(3,)`` [vx_mps, vy_mps, yaw_rate_radps] from ``t_s`` on.

        While standing it is kept for the next :meth:`start`.

        Raises:
            GaitStateError: while stopping.
            ConfigError: a non-finite twist or one above ``max_speed_mps`` / ``max_yaw_rate_radps``.
        """
        self._require_ready("set_twist")
        w = self._check_twist(twist)
        mode = self.scheduler.mode
        if mode is GaitMode.STOPPING:
            raise GaitStateError(f"set_twist at t={t_s:.4f} s: stopping; start again once standing")
        self._pending_twist[:] = w
        if mode is not GaitMode.STANDING:
            self._advance_body(t_s)  # with the old twist up to the command: the nominal stays smooth
            self._twist.command_at(t_s, w)

    def stop(self, t_s: float) -> None:
        """Blend the twist to zero from ``t_s`` and step until every foot is at its standing foothold."""
        self._require_ready("stop")
        if self.scheduler.mode in (GaitMode.STANDING, GaitMode.STOPPING):
            return
        self._advance_body(t_s)  # with the old twist up to the command: the nominal stays smooth
        self.scheduler.stop(t_s)
        self._twist.command_at(t_s, np.zeros(3))
        # the body pose once the blend is over: the final standing footholds
        final = self.predict_body_pose(self._twist.ramp_end_s)
        self._final_w[:] = self._hold_points(final)

    def switch_gait(self, t_s: float, gait: str | GaitPattern, cycle_s: float | None = None) -> None:
        """Switch gait at the next all-feet-down instant (see :meth:`GaitScheduler.switch_gait`).

        Command the matching speed with it (:func:`speed_for_stride`): the same body speed
        in a gait with a larger duty factor needs a longer stride.
        """
        self._require_ready("switch_gait")
        self.scheduler.switch_gait(t_s, gait, cycle_s)

    def update(self, t_s: float) -> FootTargets:
        """Advance to ``t_s``: body motion, schedule, footholds; the nominal foot references.

        Raises:
            GaitStateError: before :meth:`reset`.
            GaitTimeError: time went backwards or jumped too far (see :class:`GaitScheduler`).
        """
        self._require_ready("update")
        t = float(t_s)
        if t < self._t_s - _EVENT_TOL_S:
            raise GaitTimeError(f"planner time went backwards: t={t!r} s after t={self._t_s!r} s")
        self._advance_body(t)
        sched = self.scheduler
        mask = None
        if sched.mode is GaitMode.STOPPING:
            err = np.hypot(*(self._foot_w - self._final_w).T)
            mask = err > self.config.stop_tolerance_m
        phase = sched.update(t, mask)
        self._phase = phase
        for i in np.flatnonzero(phase.touched_down):
            self._foot_w[i] += self._disp_w[i]
            self._disp_w[i] = 0.0
        predicted: dict[float, np.ndarray] = {}
        for i in np.flatnonzero(phase.lifted_off):
            t_mid = round(float(phase.touchdown_time_s[i]) + 0.5 * sched.stance_duration_s, 9)
            if t_mid not in predicted:  # legs lifting together share one prediction
                predicted[t_mid] = self._hold_points(self.predict_body_pose(t_mid))
            self._disp_w[i] = predicted[t_mid][i] - self._foot_w[i]
        self._compute(t)
        return self._targets()

    @property
    def body_pose(self) -> np.ndarray:
        """Body pose in the world (odometry) frame ``(3,)`` [x_m, y_m, yaw_rad] (a view)."""
        return self._pose

    # Prediction -----------------------------------------------------------------------
    def predict_body_pose(self, t_s: float) -> np.ndarray:
        """Body pose ``(3,)`` [x_m, y_m, yaw_rad] at a time not before the last update.

        Integrates the blended twist (midpoint rule, ``prediction_step_s``; exact once the
        blend is over, where the twist is constant).
        """
        pose = self._pose.copy()
        t = self._t_s
        if t_s <= t:
            return pose
        ramp_end = self._twist.ramp_end_s
        if t < ramp_end:
            t1 = min(t_s, ramp_end)
            n = max(1, int(math.ceil((t1 - t) / self.config.prediction_step_s)))
            h = (t1 - t) / n
            pose = se2_compose(pose, self._twist.values(t + (np.arange(n) + 0.5) * h), h)
            t = t1
        if t_s > t:
            pose = se2_step(pose, self._twist.command, t_s - t)
        return pose

    # Internals ------------------------------------------------------------------------
    def _require_ready(self, what: str) -> None:
        if not self._ready:
            raise GaitStateError(f"FootPlanner.{what} called before reset")

    def _check_twist(self, twist: Sequence[float] | np.ndarray) -> np.ndarray:
        w = np.asarray(twist, dtype=float).reshape(-1)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise ConfigError(f"twist must be 3 finite numbers [vx_mps, vy_mps, yaw_rate_radps], got {twist!r}")
        speed = math.hypot(w[0], w[1])
        if speed > self.config.max_speed_mps:
            raise ConfigError(f"commanded speed {speed:.4f} m/s exceeds max_speed_mps={self.config.max_speed_mps}")
        if abs(w[2]) > self.config.max_yaw_rate_radps:
            raise ConfigError(
                f"commanded yaw rate {w[2]:.4f} rad/s exceeds max_yaw_rate_radps={self.config.max_yaw_rate_radps}"
            )
        return w

    def _hold_points(self, pose: np.ndarray) -> np.ndarray:
        """World xy ``(n_legs, 2)`` of the points under the hips for a body pose ``(3,)``."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        h = self._hip_xy
        return np.column_stack([pose[0] + c * h[:, 0] - s * h[:, 1], pose[1] + s * h[:, 0] + c * h[:, 1]])

    def _advance_body(self, t: float) -> None:
        if t <= self._t_s:
            return
        w, _, _ = self._twist.evaluate(0.5 * (self._t_s + t))
        self._pose[:] = se2_step(self._pose, w, t - self._t_s)
        self._t_s = t

    def _compute(self, t: float) -> None:
        phase = self._phase
        if phase is None:  # pragma: no cover - reset sets it before any computation
            raise GaitStateError("FootPlanner used before reset")
        swing = phase.in_swing
        # arch progress of every leg (stance legs at tau = 0, where c = b = 0 and so are their rates)
        tau = self._tau
        np.subtract(t, phase.lift_off_time_s, out=tau, where=swing)
        tau[~swing] = 0.0
        tau /= phase.swing_duration_s
        prof = arch_profile(tau, phase.swing_duration_s, jerk=False)
        dx, dy = self._disp_w[:, 0], self._disp_w[:, 1]
        height = self.arch.height_m
        w, dw, _ = self._twist.evaluate(t)
        self._body_twist[:] = w
        x0, y0, yaw = self._pose
        c, s = math.cos(yaw), math.sin(yaw)
        # world foot position, velocity, acceleration relative to the body origin
        rx = self._foot_w[:, 0] + dx * prof.c - x0
        ry = self._foot_w[:, 1] + dy * prof.c - y0
        qdx, qdy = dx * prof.c_d, dy * prof.c_d
        qddx, qddy = dx * prof.c_dd, dy * prof.c_dd
        # into the body frame: p_b = R^T r, g = R^T qd, h = R^T qdd
        pbx, pby = c * rx + s * ry, c * ry - s * rx
        gx, gy = c * qdx + s * qdy, c * qdy - s * qdx
        hx, hy = c * qddx + s * qddy, c * qddy - s * qddx
        om, al = w[2], dw[2]
        # pdot = g - v - w x p ;  pddot = h - alpha x p - w x pdot - w x g - vdot
        vbx = gx - w[0] + om * pby
        vby = gy - w[1] - om * pbx
        abx = hx + al * pby + om * vby + om * gy - dw[0]
        aby = hy - al * pbx - om * vbx - om * gx - dw[1]
        # into each leg frame N_i, yawed by leg_yaw_rad[i] about z from the body frame
        lc, ls = self._leg_cos, self._leg_sin
        dxb, dyb = pbx - self._hip_xy[:, 0], pby - self._hip_xy[:, 1]
        self._pos[:, 0] = lc * dxb + ls * dyb
        self._pos[:, 1] = lc * dyb - ls * dxb
        self._pos[:, 2] = self._z0 + height * prof.b
        self._vel[:, 0] = lc * vbx + ls * vby
        self._vel[:, 1] = lc * vby - ls * vbx
        self._vel[:, 2] = height * prof.b_d
        self._acc[:, 0] = lc * abx + ls * aby
        self._acc[:, 1] = lc * aby - ls * abx
        self._acc[:, 2] = height * prof.b_dd

    def _targets(self) -> FootTargets:
        if self._phase is None:  # pragma: no cover - reset sets it before any computation
            raise GaitStateError("FootPlanner used before reset")
        return FootTargets(self._t_s, self._pos, self._vel, self._acc, self._phase, self._pose, self._body_twist)


def make_planner(config: GaitConfig, leg_bases_m: np.ndarray, leg: LegConfig = DEFAULT_LEG,
                 leg_yaw_rad: Sequence[float] | np.ndarray | None = None) -> FootPlanner:
    """Scheduler plus planner from a :class:`GaitConfig` (swing duration = ``arch.duration_s``).

    Args:
        config: gait configuration.
        leg_bases_m: leg base positions in the body frame ``(n_legs, 3)`` (m).
        leg: leg configuration.
        leg_yaw_rad: yaw of each leg frame relative to the body ``(n_legs,)`` (rad), zeros if omitted.
    """
    bases = _check_bases(leg_bases_m)
    scheduler = GaitScheduler.from_swing_duration(config.gait, bases.shape[0], config.arch.duration_s)
    return FootPlanner(scheduler, bases, config.arch, config.planner, leg, leg_yaw_rad)


# ------------------------------------------------------------------------------------------
# Workspace and limits
class WorkspaceGuard:
    """Checks foot references against every leg's workspace before they are sent.

    Args:
        n_legs: number of legs.
        leg: leg configuration (the same for all legs).
        leg_names: names quoted in errors; ``"leg i"`` when omitted.
    """

    def __init__(self, n_legs: int, leg: LegConfig = DEFAULT_LEG, leg_names: Sequence[str] | None = None) -> None:
        if not isinstance(n_legs, int) or isinstance(n_legs, bool) or n_legs < 1:
            raise ConfigError(f"n_legs must be an integer >= 1, got {n_legs!r}")
        names = [f"leg {i}" for i in range(n_legs)] if leg_names is None else list(leg_names)
        if len(names) != n_legs:
            raise ConfigError(f"leg_names must hold {n_legs} names, got {len(names)}")
        self.n_legs = n_legs
        self.leg_names = names
        self._kin = [Kinematics(leg, name) for name in names]
        self._pose = np.zeros(6)

    def check(self, t_s: float, positions_m: np.ndarray, context: str = "") -> None:
        """Raise :class:`GaitWorkspaceError` if any foot position ``(n_legs, 3)`` is outside.

        The pose checked is [x, y, z, 0, 0, 0] in the leg frame (stroke, joint cones and
        conditioning, as :meth:`Kinematics.inverse_checked`).
        """
        pos = np.asarray(positions_m, dtype=float)
        if pos.shape != (self.n_legs, 3):
            raise ConfigError(f"positions_m must have shape ({self.n_legs}, 3), got {pos.shape}")
        for i, kin in enumerate(self._kin):
            self._pose[:3] = pos[i]
            try:
                kin.inverse_checked(self._pose)
            except WorkspaceError as exc:
                raise GaitWorkspaceError.from_workspace_error(
                    exc, leg_index=i, leg_name=self.leg_names[i], t_s=t_s, context=context) from exc


@dataclass(frozen=True)
class WalkCommand:
    """One command of a planned walk.

    Attributes:
        t_s: when (s, from the plan's reset at 0).
        action: ``"start"`` (with ``twist``), ``"twist"`` (new ``twist``), ``"switch"`` (to
            ``gait``) or ``"stop"``.
        twist: [vx_mps, vy_mps, yaw_rate_radps] for start and twist.
        gait: gait name for switch.
    """

    t_s: float
    action: str
    twist: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gait: str = ""

    def __post_init__(self) -> None:
        if not (isinstance(self.t_s, (int, float)) and math.isfinite(self.t_s) and self.t_s >= 0.0):
            raise ConfigError(f"t_s must be a finite number >= 0, got {self.t_s!r}")
        if self.action not in ("start", "twist", "switch", "stop"):
            raise ConfigError(f"action must be start, twist, switch or stop, got {self.action!r}")
        if self.action == "switch" and self.gait not in GAIT_NAMES:
            raise ConfigError(f"switch needs a gait of {GAIT_NAMES}, got {self.gait!r}")


@dataclass(frozen=True)
class PlanReport:
    """What :func:`validate_plan` saw.

    Attributes:
        duration_s: simulated plan time (s).
        samples: samples checked.
        min_stance_legs: fewest legs on the ground at any sample.
        max_reach_m: largest horizontal foot offset from its hip (m).
        peak_velocity_mps: largest |velocity| per axis x, y, z over all legs ``(3,)``.
        peak_acceleration_mps2: largest |acceleration| per axis ``(3,)``.
        peak_jerk_mps3: largest |mean jerk over a sample| per axis ``(3,)``.
        ended_standing: the plan ended standing (after a stop).
        final_body_pose: body pose at the end ``(3,)`` [x_m, y_m, yaw_rad].
    """

    duration_s: float
    samples: int
    min_stance_legs: int
    max_reach_m: float
    peak_velocity_mps: np.ndarray
    peak_acceleration_mps2: np.ndarray
    peak_jerk_mps3: np.ndarray
    ended_standing: bool
    final_body_pose: np.ndarray


def apply_command(planner: FootPlanner, command: WalkCommand) -> None:
    """Apply one :class:`WalkCommand` to a planner at its time."""
    if command.action == "start":
        planner.start(command.t_s, command.twist)
    elif command.action == "twist":
        planner.set_twist(command.t_s, command.twist)
    elif command.action == "switch":
        planner.switch_gait(command.t_s, command.gait)
    else:
        planner.stop(command.t_s)


def validate_plan(commands: Sequence[WalkCommand], leg_bases_m: np.ndarray, config: GaitConfig | None = None,
                  leg: LegConfig = DEFAULT_LEG, sample_period_s: float = 0.01, end_t_s: float | None = None,
                  settle_limit_s: float = 120.0, check_limits: bool = True,
                  leg_yaw_rad: Sequence[float] | np.ndarray | None = None) -> PlanReport:
    """Sample a whole planned walk up front and refuse it if any reference would be unsafe.

    A fresh scheduler and planner (from ``config``) run the commands from a reset at t = 0,
    sampled every ``sample_period_s``; every sample's foot references are checked against
    every leg's workspace and, with ``check_limits``, against the smoothing limits of
    ``config.smoothing`` (|velocity|, |acceleration| and the mean jerk over a sample, per
    axis). The run ends at ``end_t_s``, or when omitted once standing after the last command
    (at most ``settle_limit_s`` after it).

    Args:
        commands: the walk, in time order.
        leg_bases_m: leg base positions in the body frame ``(n_legs, 3)`` (m).
        config: gait configuration; defaults when omitted.
        leg: leg configuration for the workspace.
        sample_period_s: sample period (s).
        end_t_s: end of the check (s); see above when omitted.
        settle_limit_s: longest run after the last command when ``end_t_s`` is omitted (s).
        check_limits: also check the smoothing limits.
        leg_yaw_rad: yaw of each leg frame relative to the body ``(n_legs,)`` (rad), zeros if omitted.

    Returns:
        A :class:`PlanReport`.

    Raises:
        GaitWorkspaceError: a foot would leave its workspace (names leg, time and limit).
        GaitLimitError: a foot reference would exceed a smoothing limit.
    """
    cfg = config if config is not None else GaitConfig()
    cmds = sorted(commands, key=lambda c: c.t_s)
    if not (isinstance(sample_period_s, (int, float)) and math.isfinite(sample_period_s) and sample_period_s > 0):
        raise ConfigError(f"sample_period_s must be a finite number > 0, got {sample_period_s!r}")
    planner = make_planner(cfg, leg_bases_m, leg, leg_yaw_rad)
    guard = WorkspaceGuard(planner.n_legs, leg)
    limits = cfg.smoothing
    v_lim = np.asarray(limits.max_velocity_mps)
    a_lim = np.asarray(limits.max_acceleration_mps2)
    j_lim = np.asarray(limits.max_jerk_mps3)
    last_cmd = cmds[-1].t_s if cmds else 0.0
    t_end = end_t_s if end_t_s is not None else last_cmd + settle_limit_s
    targets = planner.reset(0.0)
    peak_v, peak_a, peak_j = np.zeros(3), np.zeros(3), np.zeros(3)
    prev_acc = targets.accelerations_mps2.copy()
    min_stance = planner.n_legs
    max_reach = 0.0
    k, samples, next_cmd = 0, 0, 0
    t = 0.0
    ended_standing = False
    while True:
        guard.check(t, targets.positions_m, context="validate_plan")
        samples += 1
        reach = float(np.max(np.hypot(targets.positions_m[:, 0], targets.positions_m[:, 1])))
        max_reach = max(max_reach, reach)
        min_stance = min(min_stance, targets.phase.n_stance)
        if k > 0:
            jerk = (targets.accelerations_mps2 - prev_acc) / sample_period_s
            for name, values, lim, peak in (("max_velocity_mps", targets.velocities_mps, v_lim, peak_v),
                                            ("max_acceleration_mps2", targets.accelerations_mps2, a_lim, peak_a),
                                            ("max_jerk_mps3", jerk, j_lim, peak_j)):
                mag = np.abs(values)
                np.maximum(peak, mag.max(axis=0), out=peak)
                if check_limits and np.any(mag > lim):
                    i, ax = np.unravel_index(int(np.argmax(mag / lim)), mag.shape)
                    raise GaitLimitError(
                        f"gait refused: leg {i} at t={t:.4f} s needs |{'xyz'[ax]}| {mag[i, ax]:.4g} above "
                        f"{name}={tuple(lim.tolist())}", leg_index=int(i), t_s=t, limit=name)
        prev_acc[:] = targets.accelerations_mps2
        if end_t_s is None and next_cmd >= len(cmds) and t >= last_cmd and \
                planner.scheduler.mode is GaitMode.STANDING:
            ended_standing = True
            break
        if t >= t_end - 1e-12:
            break
        k += 1
        t_next = min(k * sample_period_s, t_end)
        while next_cmd < len(cmds) and cmds[next_cmd].t_s <= t_next + 1e-12:
            apply_command(planner, cmds[next_cmd])
            next_cmd += 1
        t = t_next
        targets = planner.update(t)
    ended_standing = ended_standing or planner.scheduler.mode is GaitMode.STANDING
    return PlanReport(t, samples, min_stance, max_reach, peak_v, peak_a, peak_j, ended_standing,
                      planner.body_pose.copy())


__all__ = [
    "FootPlanner", "FootTargets", "GaitMode", "GaitPattern", "GaitPhase", "GaitScheduler", "PlanReport",
    "TwistFilter", "WalkCommand", "WorkspaceGuard", "apply_command", "foot_poses", "make_gait", "make_planner",
    "se2_compose", "se2_step", "speed_for_stride", "stride_for_speed", "validate_plan",
]
