"""The gait scheduler: from the clock alone, which legs are in swing and how far.

:class:`GaitScheduler` has the ``reset(t_s)`` / ``update(t_s)`` lifecycle and returns a
:class:`GaitPhase` per update; it starts, switches and stops a :class:`gait.patterns.GaitPattern`
without interrupting a swing (phase offsets and duty factors in ``docs/gait.md``). Per-leg
arrays are ``(n_legs,)``, legs numbered as in :mod:`gait.patterns`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from gait import kernels
from gait.errors import GaitStateError, GaitTimeError
from gait.patterns import EVENT_TOL_S, GaitPattern, make_gait
from legs.errors import ConfigError, require_finite


class GaitMode(enum.Enum):
    """What the scheduler is doing."""

    STANDING = "standing"
    WALKING = "walking"
    SWITCHING = "switching"
    STOPPING = "stopping"


@dataclass(slots=True)
class GaitPhase:
    """Per-leg gait state at one instant (arrays owned by the scheduler, updated in place).

    A plain record, built every tick (a frozen dataclass costs several times more to build);
    nothing assigns to its fields.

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
        self._max_step_s = self._longest_step_s()
        n = n_legs
        self._in_swing = np.zeros(n, dtype=bool)
        self._swing_phase = np.zeros(n)
        self._stance_phase = np.zeros(n)
        self._lift_off_t = np.full(n, math.nan)
        self._touchdown_t = np.zeros(n)
        self._swing_dur = np.full(n, self.swing_duration_s)
        self._lifted = np.zeros(n, dtype=bool)
        self._touched = np.zeros(n, dtype=bool)
        self._flagged = False
        """Some of ``_lifted`` / ``_touched`` are set (cleared at the next update)."""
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
    def had_events(self) -> bool:
        """True if a leg lifted off or touched down during the last :meth:`update` (its phase's flags)."""
        return self._flagged

    @property
    def max_step_s(self) -> float:
        """Longest accepted time between two updates: a quarter of the shorter of swing and stance."""
        return self._max_step_s

    def _longest_step_s(self) -> float:
        """:attr:`max_step_s` of the active pattern and cycle (kept from each change of them)."""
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
            self._max_step_s = self._longest_step_s()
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
        if step < -EVENT_TOL_S:
            raise GaitTimeError(f"scheduler time went backwards: t={t!r} s after t={self._t_s!r} s")
        if step > self._max_step_s + EVENT_TOL_S:
            raise GaitTimeError(
                f"scheduler step {step:.6g} s exceeds max_step_s={self.max_step_s:.6g} s "
                "(a quarter of the shorter of swing and stance)"
            )
        if lift_off_mask is not None:
            lift_off_mask = np.asarray(lift_off_mask, dtype=bool)
            if lift_off_mask.shape != (self.n_legs,):
                raise ConfigError(f"lift_off_mask must have shape ({self.n_legs},), got {lift_off_mask.shape}")
        if self._flagged:                  # last update's lift-off and touchdown flags
            self._lifted[:] = False
            self._touched[:] = False
            self._flagged = False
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
        if t_s < self._t_s - EVENT_TOL_S:
            raise GaitTimeError(f"{what} at t={t_s!r} s is before the last update at t={self._t_s!r} s")

    def _process_events(self, t: float, mask: np.ndarray | None) -> None:
        if t < self._next_event_s - EVENT_TOL_S:  # cached: nothing happens before the next event
            return
        active = self._mode in (GaitMode.WALKING, GaitMode.STOPPING)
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
            if t_ev > t + EVENT_TOL_S:
                return
            if t_td <= t_lo + EVENT_TOL_S:
                legs = np.flatnonzero(swing & (self._touchdown_t <= t_td + EVENT_TOL_S))
                self._in_swing[legs] = False
                self._touched[legs] = True
                self._flagged = True
                if self._mode is GaitMode.SWITCHING and not np.any(self._in_swing):
                    self._switch_now(t_td)
                    active = True
            else:
                legs = np.flatnonzero(self._next_lift_t <= t_lo + EVENT_TOL_S)
                for i in legs:
                    go = not self._in_swing[i] and (
                        self._mode is GaitMode.WALKING or (mask is not None and bool(mask[i])))
                    if go:
                        lift = float(self._next_lift_t[i])
                        self._in_swing[i] = True
                        self._lifted[i] = True
                        self._flagged = True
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
        self._max_step_s = self._longest_step_s()
        self._pending = None
        self._begin_pattern(t0)
        self._mode = GaitMode.WALKING

    def _first_lifts(self, t0: float, t_ref: float) -> np.ndarray:
        phases = np.asarray(self._pattern.lift_off_phases)
        # lift times t_ref + (phase + m) cycle, first one not before t0
        m = np.ceil((t0 - EVENT_TOL_S - t_ref) / self._cycle_s - phases)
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
        # swing legs: time since lift-off over the swing, stance legs: since touchdown over the
        # stance, clipped to [0, 1], 0 off phase (compiled: gait.kernels.phase_fractions)
        kernels.phase_fractions(t, swing, self._lift_off_t, self._swing_dur, self._touchdown_t, self._stance_dur,
                                self._swing_phase, self._stance_phase)
        return GaitPhase(t, self._mode, self._pattern.name, self._in_swing, self._swing_phase, self._stance_phase,
                         self._lift_off_t, self._touchdown_t, self._swing_dur, self._lifted, self._touched)


__all__ = ["GaitMode", "GaitPhase", "GaitScheduler"]
