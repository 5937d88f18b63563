"""Walking: the gait planner moves swing feet along arches and the body over the stance feet.

The planner (:mod:`gait.scheduler`) gives the nominal feet a smoother's lookahead ahead; a
swing foot gets a small clearance lift above its arch; the jerk-limited smoother
(:mod:`gait.smoothing`) gives the feet of this tick. Stance feet keep their world heading
while the body turns, swing feet straighten in the air, and the load moves between legs over
``load_transfer_s`` at every lift-off and touchdown.

The planner runs on the walk's gait clock: the host's time minus the time the gait was held
(:meth:`WalkingMode.hold`: a stage that adapts the gait to the ground holds the phase while a
landing foot still reaches for the ground). Unheld, the gait clock is the host's time exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gait import kernels
from gait.config import GaitConfig
from gait.scheduler import GaitMode
from legs.interfaces import LegReference
from robot import host_kernels
from robot.config import RobotConfig
from robot.frames import foot_world_from_leg
from robot.host_common import HostStateError, StanceStatics
from robot.host_config import HostConfig

_STILL_MPS = 1e-9
"""A foot reference slower than this is still (m/s): round-off of a smoother at rest."""


@dataclass
class FootYawState:
    """Foot yaw references in the leg frames, updated once per tick."""

    t_s: float
    """Time of the last update (s; -inf before the first)."""
    yaw_rad: np.ndarray
    """Every foot's yaw in its leg frame ``(n_legs,)`` (rad)."""
    rate_radps: np.ndarray
    """Its rate ``(n_legs,)`` (rad/s)."""
    touchdown_heading_rad: np.ndarray
    """World heading each foot landed with ``(n_legs,)`` (rad): kept while it is on the ground."""
    lift_off_yaw_rad: np.ndarray
    """Leg-frame yaw each foot left the ground with ``(n_legs,)`` (rad): straightened in the air."""
    in_air: np.ndarray
    """Which feet are in the air ``(n_legs,)`` bool."""


@dataclass(slots=True)
class PlanSnapshot:
    """What the walk keeps of the planner's latest targets: copies (the planner updates its arrays in place).

    A plain record, built every tick (a frozen dataclass costs several times more to build); nothing
    assigns to its fields.
    """

    gait: str
    """Name of the gait pattern of the targets."""
    in_swing: np.ndarray
    """Legs in swing ``(n_legs,)`` bool."""
    lift_off_time_s: np.ndarray
    """Every leg's current or last lift-off ``(n_legs,)`` (s, gait clock)."""
    touchdown_time_s: np.ndarray
    """Every leg's planned (swing) or last (stance) touchdown ``(n_legs,)`` (s, gait clock)."""
    body_pose: np.ndarray
    """Body pose in the odometry frame ``(3,)`` [x_m, y_m, yaw_rad]."""

    @classmethod
    def of(cls, targets: Any) -> "PlanSnapshot":
        """The snapshot of the planner's targets (:class:`gait.footholds.FootTargets`)."""
        phase = targets.phase
        return cls(str(phase.gait), phase.in_swing.copy(), phase.lift_off_time_s.copy(),
                   phase.touchdown_time_s.copy(), targets.body_pose.copy())


@dataclass
class WalkingState:
    """The walk under way."""

    planner: Any
    """The gait planner (:func:`gait.footholds.make_planner`)."""
    smoother: Any
    """The feet's jerk-limited smoother (:class:`gait.smoothing.FootSmoother`)."""
    targets: PlanSnapshot
    """The planner's latest targets: phase and body pose in the odometry frame (the feet are the smoother's)."""
    origin: np.ndarray
    """World pose of the odometry frame ``(6,)``: the body at the start."""
    feet: Any
    """The smoother's feet of the last update (None before the first)."""
    feet_t_s: float
    """Time of that update (s; -inf before the first)."""
    yaw: FootYawState
    """Foot yaw references."""


class WalkingMode:
    """A walk from the neutral stance to standing again.

    Args:
        robot: the robot model.
        config: the host's tuning.
        gait: the gait settings.
        twist: body twist ``(3,)`` [vx_mps, vy_mps, yaw_rate_radps].
        t_s: start time (s).
        legs: every foot's current reference in its leg frame ``(n_legs, 6)``.
        body: the body's current reference pose ``(6,)``.

    Raises:
        HostStateError: a foot is off the neutral stance, or the yaw rate would twist a stance
            foot beyond the steering limit over one stance.
    """

    def __init__(self, robot: RobotConfig, config: HostConfig, gait: GaitConfig, twist: np.ndarray, t_s: float,
                 legs: np.ndarray, body: np.ndarray) -> None:
        from gait.footholds import make_planner
        from gait.smoothing import FootSmoother

        self.robot = robot
        self.config = config
        planner = make_planner(gait, robot.hips_m(), robot.leg, robot.hip_yaw_rad)
        first = planner.reset(t_s)
        off = np.linalg.norm(legs[:, :3] - first.positions_m, axis=1)
        tol = config.neutral_tolerance_m
        if np.max(off) > tol:
            i = int(np.argmax(off))
            raise HostStateError(f"walk at t = {t_s:.4f} s: leg {i}'s foot is {off[i] * 1e3:.1f} mm off the neutral "
                                 f"stance the gait starts from (limit {tol * 1e3:g} mm); stand on the neutral "
                                 "stance first")
        self._check_turn(t_s, planner, float(np.asarray(twist, dtype=float)[2]))
        smoother = FootSmoother(robot.n_legs, gait.smoothing)
        # the smoother's clock: its first tick is this one. It starts where the feet are (their
        # current references, near the neutral stance, checked above) at rest, and reaches the
        # plan jerk-limited: a leftover sub-millimetre offset is no step for the legs
        smoother.reset(t_s - gait.smoothing.control_period_s, legs[:, :3], np.zeros_like(first.velocities_mps),
                       np.zeros_like(first.accelerations_mps2))
        planner.start(t_s, np.asarray(twist, dtype=float))
        n = robot.n_legs
        # foot yaw in the leg frames: a stance foot keeps its world heading while the body turns
        yaw = FootYawState(t_s=-math.inf, yaw_rad=legs[:, 5].copy(), rate_radps=np.zeros(n),
                           touchdown_heading_rad=body[5] + legs[:, 5], lift_off_yaw_rad=np.zeros(n),
                           in_air=np.zeros(n, dtype=bool))
        # odometry frame = the body frame at the start
        self.state = WalkingState(planner=planner, smoother=smoother, targets=PlanSnapshot.of(first),
                                  origin=body.copy(), feet=None, feet_t_s=-math.inf, yaw=yaw)
        # the last stance weights and body pose, with the targets and time they were computed
        # for: a tick asks for each several times (the host, its references, the tick record)
        self._mask_memo: tuple[float, Any, np.ndarray] | None = None
        # the odometry frame's pose as floats and its heading's cosine and sine (numpy's, as computed per tick before)
        self._origin = (body.tolist(), float(np.cos(body[5])), float(np.sin(body[5])))
        self._body_memo: tuple[Any, np.ndarray] | None = None
        # set up once for the tick: the hips in the body frame, their rotations, scratch arrays
        self._hips = np.ascontiguousarray(robot.hips_m(), dtype=float)
        self._hip_rotations = np.ascontiguousarray(np.array([robot.hip_rotation(i) for i in range(n)], dtype=float))
        self._foot_world = np.zeros((n, 6))
        self._nominal = (np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))   # with the clearance
        # the gait clock: host time minus the time held. The rate at which it runs ramps between 1 and 0
        # (a smoothstep over the hold's ramp), so the feet and the body slow down and start again without
        # a step in velocity; unheld, the rate is exactly 1 and nothing is added to the host's time
        self._held_s = 0.0
        self._hold_on = False
        self._hold_ramp_s = 0.1
        self._hold_u = 0.0                       # 0: running, 1: held (the ramp's progress)
        self._hold_dir = 0                       # +1 slowing, -1 starting again, 0 at an end of the ramp
        self._clock_t_s = t_s                    # host time of the last advance (s)
        self._planner_t_s = -math.inf            # the planner's last time (s)

    def _check_turn(self, t_s: float, planner: Any, yaw_rate: float) -> None:
        """Refuse a yaw rate that twists a stance foot past the steering limit within one stance."""
        stance_s = planner.scheduler.stance_duration_s + 2.0 * self.config.load_transfer_s
        twist = abs(yaw_rate) * stance_s
        limit = self.config.max_steer_rad
        if twist > limit:
            raise HostStateError(f"walk at t = {t_s:.4f} s: yaw rate {yaw_rate} rad/s over a {stance_s:.1f} s stance "
                                 f"({planner.scheduler.pattern.name}) twists a stance foot {math.degrees(twist):.1f} "
                                 f"deg, beyond the {math.degrees(limit):.0f} deg foot yaw limit")

    # Commands ------------------------------------------------------------------------
    @property
    def pattern_name(self) -> str:
        """Name of the gait pattern walked now."""
        return str(self.state.planner.scheduler.pattern.name)

    def running(self) -> bool:
        """Walking and not stopping (a new twist is accepted)."""
        return self.state.planner.scheduler.mode not in (GaitMode.STOPPING, GaitMode.STANDING)

    def stop(self, t_s: float) -> None:
        """Finish the current steps and come back to standing (the planner's stop)."""
        self.state.planner.stop(self._command_time(t_s))

    def set_twist(self, t_s: float, twist: np.ndarray) -> None:
        """Change the commanded body twist ``(3,)``."""
        self._check_turn(t_s, self.state.planner, float(np.asarray(twist, dtype=float)[2]))
        self.state.planner.set_twist(self._command_time(t_s), np.asarray(twist, dtype=float))

    def switch_gait(self, t_s: float, gait: str, cycle_s: float | None = None) -> None:
        """Switch gait (the planner picks the safe instant)."""
        self.state.planner.switch_gait(self._command_time(t_s), gait, cycle_s)

    def _command_time(self, t_s: float) -> float:
        """The planner time at which an operator's command at host time ``t_s`` takes effect.

        The gait time, but while the gait is held (or has been) no later than the planner's own clock: a
        command comes before this tick's clock advance, and the held clock then stands (or creeps) behind
        ``t_s`` minus the time held so far; a command ahead of the planner made its next update go back in
        time (a stop during a hold: ``GaitTimeError``). Never held, it is the host's time exactly.
        """
        t = self.gait_time(t_s)
        if self._held_s > 0.0 or self._hold_u > 0.0:
            t = min(t, self._planner_t_s)
        return t

    # The gait clock ------------------------------------------------------------------
    def hold(self, on: bool, ramp_s: float = 0.1) -> None:
        """Hold the gait's phase (``on``) or let it run again, from the next tick on.

        The gait clock's rate goes from 1 to 0 (or back) along a smoothstep over ``ramp_s`` (s) of
        host time: the plan slows to a stand and starts again with no step in any reference's
        position, velocity or acceleration. A ramp once begun runs to its end. While held, the
        planner, the smoother's nominal, the load transfers and the lift-offs stand still; the feet
        and the body hold where the plan has them.
        """
        if not (math.isfinite(ramp_s) and ramp_s > 0.0):
            raise HostStateError(f"gait hold ramp must be a finite time > 0 s, got {ramp_s!r}")
        self._hold_on = bool(on)
        self._hold_ramp_s = float(ramp_s)

    @property
    def held_s(self) -> float:
        """Host time the gait clock has stood still so far (s): host time minus gait time."""
        return self._held_s

    @property
    def gait_rate_change(self) -> float:
        """Time derivative of :attr:`gait_rate` (1/s): where the ramp is, with the way it goes."""
        u = self._hold_u
        return -self._hold_dir * 6.0 * u * (1.0 - u) / self._hold_ramp_s

    @property
    def gait_rate(self) -> float:
        """Rate of the gait clock over the host's (1 running, 0 held)."""
        u = self._hold_u
        return 1.0 - u * u * (3.0 - 2.0 * u)

    def until_touchdown_s(self, t_s: float) -> np.ndarray:
        """Gait time from ``t_s`` to each swing leg's planned touchdown ``(n_legs,)`` (s; inf on the ground)."""
        plan = self.state.targets
        return np.where(plan.in_swing, plan.touchdown_time_s - self.gait_time(t_s), math.inf)

    def gait_time(self, t_s: float) -> float:
        """The gait clock at host time ``t_s`` (s): ``t_s`` minus the time held (exactly ``t_s`` unheld)."""
        return t_s - self._held_s

    def _advance_clock(self, t_s: float) -> float:
        """Move the gait clock to host time ``t_s``; the rate of this tick."""
        dt = t_s - self._clock_t_s
        self._clock_t_s = t_s
        if not self._hold_on and self._hold_u == 0.0 and self._hold_dir == 0:
            return 1.0                       # running: the gait clock is the host's
        r0 = self.gait_rate
        # a ramp once begun runs to its end (a reversal midway would step the feet's acceleration)
        if self._hold_dir == 0:
            if self._hold_on and self._hold_u < 1.0:
                self._hold_dir = 1
            elif not self._hold_on and self._hold_u > 0.0:
                self._hold_dir = -1
        step = dt / self._hold_ramp_s
        self._hold_u = min(1.0, max(0.0, self._hold_u + self._hold_dir * step))
        if self._hold_u in (0.0, 1.0):
            self._hold_dir = 0
        r = 0.5 * (r0 + self.gait_rate)      # trapezoid over the tick
        self._held_s += (1.0 - r) * dt
        return self.gait_rate

    # Where things are ----------------------------------------------------------------
    def body_pose(self) -> np.ndarray:
        """Planned body pose ``(6,)`` in the world (odometry composed with the start)."""
        return self._body_pose().copy()

    def _body_pose(self) -> np.ndarray:
        """:meth:`body_pose` without the copy (the memo itself: read it, never change it)."""
        targets = self.state.targets
        memo = self._body_memo
        if memo is not None and memo[0] is targets:
            return memo[1]
        x, y, yaw = targets.body_pose.tolist()
        o, c, s = self._origin
        pose = np.array([o[0] + c * x - s * y, o[1] + s * x + c * y, o[2], o[3], o[4], o[5] + yaw])
        self._body_memo = (targets, pose)
        return pose

    def stance_mask(self, t_s: float) -> np.ndarray:
        """``(n_legs,)`` support weights in [0, 1] at ``t_s``: 1 in stance, 0 in the air.

        A swing leg keeps a fading share of the load for ``load_transfer_s`` after lift-off
        and takes a growing share for ``load_transfer_s`` before touchdown (its foot is within
        micrometres of the ground then: the arch starts and ends with zero velocity,
        acceleration and jerk), so the load moves between legs smoothly.
        """
        return self._stance(t_s).copy()

    def _stance(self, t_s: float) -> np.ndarray:
        """:meth:`stance_mask` without the copy (the memo itself: read it, never change it)."""
        t_s = self.gait_time(t_s)
        targets = self.state.targets
        memo = self._mask_memo
        if memo is not None and memo[0] == t_s and memo[1] is targets:
            return memo[2]
        # the weights follow the plan; the measured contacts do not gate them: a swing foot
        # within micrometres of the ground at touchdown reads as out of contact while it is
        # already taking its share (compiled: robot.host_kernels.stance_weights)
        w = np.empty(self.robot.n_legs)
        host_kernels.stance_weights(t_s, targets.in_swing, targets.lift_off_time_s, targets.touchdown_time_s,
                                    self.config.load_transfer_s, w)
        self._mask_memo = (t_s, targets, w)
        return w

    def gait_status(self, t_s: float) -> tuple[str, float, np.ndarray]:
        """Gait name, phase of the gait cycle in [0, 1] and the swing legs ``(n_legs,)`` bool at ``t_s``."""
        plan = self.state.targets
        p = float(self.state.planner.scheduler.pattern_phase(self.gait_time(t_s)))
        p = min(max(p if math.isfinite(p) else 0.0, 0.0), 1.0)
        return plan.gait, p, np.array(plan.in_swing, dtype=bool)

    def finished(self, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Where to stand once the walk is over.

        Returns:
            After a stop, once every foot is down and its reference still: the body pose ``(6,)``
            and the footholds ``(n_legs, 6)`` to stand on; None while the walk goes on.
        """
        st = self.state
        if st.feet is None or st.planner.scheduler.mode is not GaitMode.STANDING:
            return None
        # the stance weights are all 1 again (the last touchdown's load transfer is over)
        if np.max(np.abs(st.feet.velocities_mps)) > _STILL_MPS or not bool(np.all(self._stance(t_s) >= 1.0)):
            return None
        body = self.body_pose()
        legs = np.zeros((self.robot.n_legs, 6))
        legs[:, :3] = st.feet.positions_m
        legs[:, 5] = st.yaw.yaw_rad
        return body, np.array([foot_world_from_leg(self.robot, i, body, legs[i]) for i in range(self.robot.n_legs)])

    # The tick ------------------------------------------------------------------------
    def references(self, t_s: float, statics: StanceStatics, advance: bool) -> list[LegReference]:
        """Every leg's reference at ``t_s``; ``advance``: move the feet to this tick (False: frozen)."""
        if advance:
            self._update_feet(t_s)
        feet = self.state.feet
        stance = self._stance(t_s)
        body = self._body_pose()
        # the stance feet's world positions for the statics: body (level) + hip + foot
        foot_world = self._foot_world
        host_kernels.feet_in_world(body, self._hips, self._hip_rotations, feet.positions_m, foot_world)
        wrenches = statics.wrenches(body, stance, foot_world)
        if advance:
            self._update_yaw(self.gait_time(t_s), body[5], stance)
        yaw = self.state.yaw
        n = self.robot.n_legs
        pose, rate = np.empty((n, 6)), np.empty((n, 6))
        host_kernels.leg_references(feet.positions_m, feet.velocities_mps, yaw.yaw_rad, yaw.rate_radps, pose, rate)
        return [LegReference(p, r, None, w if s > 0 else None)
                for p, r, w, s in zip(pose, rate, wrenches, stance.tolist(), strict=True)]

    def _update_feet(self, t_s: float) -> None:
        st = self.state
        if st.feet is not None and t_s == st.feet_t_s:
            return                          # already advanced to this tick (references are idempotent)
        lookahead = st.smoother.lookahead_s
        rate = self._advance_clock(t_s)
        if rate == 1.0 and self._held_s == 0.0:
            t_plan = t_s + lookahead          # never held: the host's clock, exactly
        else:
            # the nominal the smoother reaches lookahead_s ahead (in host time), never behind the last
            t_plan = max(self.gait_time(t_s) + rate * lookahead, self._planner_t_s)
        nominal = st.planner.update(t_plan) if st.smoother.needs_nominal else None
        if nominal is not None:
            self._planner_t_s = t_plan
            st.targets = PlanSnapshot.of(nominal)
            pos, vel, acc = self._with_clearance(t_plan, nominal)
            if rate != 1.0 or self._hold_u != 0.0:
                # the plan's rates in host time: d/dt p(g(t)) = r p', d2/dt2 = r^2 p'' + r' p' (the smoother
                # reaches positions, velocities and accelerations: all three of one motion)
                acc *= rate * rate
                acc += self.gait_rate_change * vel
                vel *= rate
            feet = st.smoother.update(t_s, pos, vel, acc)
        else:
            feet = st.smoother.update(t_s, None)
        st.feet = feet
        st.feet_t_s = t_s

    def _with_clearance(self, t_s: float, nominal: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nominal feet plus a lift-off clearance.

        Once a swing leg has handed over its load, its foot rises ``clearance_m`` above the
        arch (a quintic over ``clearance_s``), and comes back onto the arch before the
        touchdown load transfer; the smoother then keeps the sum within the jerk limits. A
        foot that leaves the ground at the arch's own pace (z ~ tau^4) lingers for a tenth of
        a second within micrometres of it, where contact chatter and the stiff leg loop feed
        each other.
        """
        pos, vel, acc = self._nominal
        phase = nominal.phase
        # the nominal copied, then per swing leg the lower of a quintic rise from half the lift-off transfer
        # on and a quintic descent ending half the touchdown transfer before touchdown
        # (gait.kernels.nominal_with_clearance, gait.kernels.with_clearance)
        cfg = self.config
        kernels.nominal_with_clearance(t_s, phase.in_swing, phase.lift_off_time_s, phase.touchdown_time_s,
                                       cfg.clearance_m, cfg.clearance_s, cfg.load_transfer_s, nominal.positions_m,
                                       nominal.velocities_mps, nominal.accelerations_mps2, pos, vel, acc)
        return pos, vel, acc

    def _update_yaw(self, t_s: float, body_yaw: float, stance: np.ndarray) -> None:
        """Foot yaw references (leg frames) of this tick.

        A foot on the ground (support weight > 0) keeps the world heading it landed with, so
        its yaw in the leg frame is minus the body's turn since touchdown (a locked wheel on the
        ground does not twist); a foot in the air turns back to 0 (a smoothstep over its time in
        the air), so it lands straight under its hip's heading.
        """
        st = self.state.yaw
        if t_s == st.t_s:
            return
        plan = self.state.targets
        # compiled, in place: robot.host_kernels.foot_yaw
        host_kernels.foot_yaw(t_s, st.t_s, float(body_yaw), stance, plan.lift_off_time_s, plan.touchdown_time_s,
                              self.config.load_transfer_s, st.yaw_rad, st.rate_radps, st.touchdown_heading_rad,
                              st.lift_off_yaw_rad, st.in_air)
        st.t_s = t_s
