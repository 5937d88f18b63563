"""Footholds: foot references of all legs from a commanded body twist and the gait schedule.

:class:`FootPlanner` (``reset(t_s)`` / ``update(t_s)``) turns a commanded body twist
(vx_mps, vy_mps, yaw_rate_radps) and a :class:`gait.scheduler.GaitScheduler` into foot
positions, velocities and accelerations in each leg's frame: stance feet stay put on the
ground while the body moves, swing feet follow the cycloid arch (:mod:`gait.cycloid`) over the
ground from lift-off to a Raibert-like neutral foothold. :func:`make_planner` builds scheduler
and planner from a :class:`gait.config.GaitConfig`.

Conventions (``docs/gait.md``): legs are numbered as in :mod:`gait.patterns`. Body frame:
x forward, y left, z up. Each leg frame N is yawed by ``leg_yaw_rad[i]`` (zero by default:
parallel) from the body frame, with its origin at the leg base (``leg_bases_m``,
``(n_legs, 3)`` in the body frame; both from the robot model). Per-leg arrays are
``(n_legs, ...)``; a foot position is ``(3,)`` [x_m, y_m, z_m] in its leg frame, a pose
reference ``(6,)`` adds zero roll, pitch, yaw. The world (odometry) frame is the body frame
at :meth:`FootPlanner.reset`; the body pose in it is ``(3,)`` [x_m, y_m, yaw_rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gait import kernels
from gait.body_motion import TwistFilter, se2_compose, se2_step
from gait.config import CycloidConfig, GaitConfig, PlannerConfig
from gait.errors import GaitStateError, GaitTimeError
from gait.patterns import EVENT_TOL_S, GaitPattern
from gait.scheduler import GaitMode, GaitPhase, GaitScheduler
from legs.config import DEFAULT_LEG, LegConfig
from legs.errors import ConfigError, require_finite


def keep_out_bands(bands_x_m: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    """Keep-out bands ``(n, 2)`` [x0_m, x1_m], checked and in ascending order.

    Raises:
        ConfigError: a band that is not two finite real numbers (not bools, not text) with
            ``x0_m < x1_m``, or two bands that overlap (one band covers both: a foothold moved out
            of one must not land in the other).
    """
    def real(v: object) -> bool:
        return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))

    rows = [list(b) if isinstance(b, (list, tuple, np.ndarray)) else None for b in bands_x_m]
    if not all(r is not None and len(r) == 2 and all(real(v) and math.isfinite(float(v)) for v in r)
               and float(r[0]) < float(r[1]) for r in rows):
        raise ConfigError(f"keep-out bands must be [x0_m, x1_m] pairs of finite numbers with x0_m < x1_m, "
                          f"got {bands_x_m!r}")
    bands = np.array(sorted((float(a), float(b)) for a, b in rows), dtype=float).reshape(-1, 2)  # type: ignore[misc]
    if len(bands) > 1 and np.any(bands[1:, 0] <= bands[:-1, 1]):
        raise ConfigError(f"keep-out bands must not overlap or touch (make them one band), got {bands_x_m!r}")
    return bands


@dataclass(slots=True)
class FootTargets:
    """Nominal foot references of all legs at one instant (arrays owned by the planner).

    A plain record, built every update (a frozen dataclass costs several times more to build);
    nothing assigns to its fields.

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
        self._prof = np.zeros((6, n))       # scratch: arch profiles c, c_d, c_dd, b, b_d, b_dd per leg
        self._t_s = math.nan
        self._ready = False
        self._phase: GaitPhase | None = None
        self._keep_out = np.zeros((0, 2))       # bands of world x no foothold may fall in (m)
        self._keep_origin = np.zeros(3)          # the planner's world frame in the world the bands are in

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

    def set_keep_out(self, bands_x_m: Sequence[Sequence[float]] | np.ndarray,
                     origin: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0)) -> None:
        """Keep the footholds chosen from now on out of bands across the path (an obstacle marked ahead).

        Each band ``[x0_m, x1_m]`` is an interval of x in a world frame, across the whole width; the
        planner's own world frame sits at ``origin`` ``(3,)`` [x_m, y_m, yaw_rad] in it. A foothold that
        falls inside a band moves along the world's x to the band's nearer end: back to ``x0_m`` (a
        shorter step) while the foot stands before the band, else forward to ``x1_m`` (the step over
        it); a foot standing at ``x0_m`` steps to ``x1_m``. A band is the obstacle's footprint widened
        by the wheel's reach at the obstacle's height and a margin (the caller's: docs/walking.md,
        "Stepping over an obstacle").
        Only the next foothold of each step moves: the stride of the steps after is the plan's. The
        swings under way are aimed out of the bands at once: call it at a walk's start, before the
        first swing has advanced (their references would step by the move times the arch's progress).

        Raises:
            ConfigError: bands that :func:`keep_out_bands` refuses, or a bad origin.
        """
        bands = keep_out_bands(bands_x_m)
        o = np.asarray(origin, dtype=float).reshape(-1)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise ConfigError(f"keep-out origin must be 3 finite numbers [x_m, y_m, yaw_rad], got {origin!r}")
        self._keep_out = bands
        self._keep_origin = o
        if self._phase is not None and len(bands):
            # the swings under way aim out of the bands too (at a walk's start they have barely begun:
            # their arch progress and its rates are ~0, so their references do not step)
            for i in np.flatnonzero(self._phase.in_swing):
                self._disp_w[i] = self._keep_clear(i, self._foot_w[i] + self._disp_w[i]) - self._foot_w[i]

    def _keep_clear(self, i: int, target: np.ndarray) -> np.ndarray:
        """Leg i's next foothold ``(2,)`` (planner frame) moved out of the keep-out bands."""
        if not len(self._keep_out):
            return target
        ox, oy, oyaw = self._keep_origin
        c, s = math.cos(oyaw), math.sin(oyaw)
        out = target.copy()
        stand_x = ox + c * self._foot_w[i, 0] - s * self._foot_w[i, 1]
        for x0, x1 in self._keep_out:
            x = ox + c * out[0] - s * out[1]
            if not x0 < x < x1:
                continue
            back, forward = x - x0, x1 - x
            shift = -back if back <= forward and stand_x < x0 - self.config.stop_tolerance_m else forward
            out += shift * np.array([c, -s])              # along the world's x
        return out

    def switch_gait(self, t_s: float, gait: str | GaitPattern, cycle_s: float | None = None) -> None:
        """Switch gait at the next all-feet-down instant (see :meth:`GaitScheduler.switch_gait`).

        Command the matching speed with it (:func:`gait.patterns.speed_for_stride`): the same body speed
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
        if t < self._t_s - EVENT_TOL_S:
            raise GaitTimeError(f"planner time went backwards: t={t!r} s after t={self._t_s!r} s")
        self._advance_body(t)
        sched = self.scheduler
        mask = None
        if sched.mode is GaitMode.STOPPING:
            err = np.hypot(*(self._foot_w - self._final_w).T)
            mask = err > self.config.stop_tolerance_m
        phase = sched.update(t, mask)
        self._phase = phase
        events = sched.had_events            # any lift-off or touchdown flag set (most updates have none)
        if events and phase.touched_down.any():
            for i in np.flatnonzero(phase.touched_down):
                self._foot_w[i] += self._disp_w[i]
                self._disp_w[i] = 0.0
        predicted: dict[float, np.ndarray] = {}
        for i in (np.flatnonzero(phase.lifted_off) if events and phase.lifted_off.any() else ()):
            t_mid = round(float(phase.touchdown_time_s[i]) + 0.5 * sched.stance_duration_s, 9)
            if t_mid not in predicted:  # legs lifting together share one prediction
                predicted[t_mid] = self._hold_points(self.predict_body_pose(t_mid))
            self._disp_w[i] = self._keep_clear(i, predicted[t_mid][i]) - self._foot_w[i]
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
        kernels.se2_advance(self._pose, w, t - self._t_s)       # gait.body_motion.se2_step, in place
        self._t_s = t

    def _compute(self, t: float) -> None:
        phase = self._phase
        if phase is None:  # pragma: no cover - reset sets it before any computation
            raise GaitStateError("FootPlanner used before reset")
        w, dw, _ = self._twist.evaluate(t)
        self._body_twist[:] = w
        # every leg's arch progress (stance legs at tau = 0, where c = b = 0 and so are their
        # rates) and profile, the world foot positions relative to the body, into the body frame,
        # into each leg frame N_i (yawed by leg_yaw_rad[i] about z from the body frame): one
        # compiled call (gait/kernels.py; gait.cycloid.arch_profile is the same arch)
        kernels.planner_feet(t, phase.in_swing, phase.lift_off_time_s, phase.swing_duration_s, self._foot_w,
                             self._disp_w, self.arch.height_m, self._z0, w, dw, self._pose, self._hip_xy, self._leg_cos,
                             self._leg_sin, self._prof, self._pos, self._vel, self._acc)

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


__all__ = ["FootPlanner", "FootTargets", "foot_poses", "make_planner"]
