"""Wheel mode: the wheels drive, the legs hold the posture, level the body and steer the feet.

Every wheel steers by yawing its foot so that it rolls about the path's turn centre; speed and
curvature ramp (an S-curve for the curvature), so neither the hub motors nor the feet see a
step. On uneven ground an admittance on the measured wheel loads shares the load between the
six hyperstatic legs, and an integral loop levels the body. The wheel frame is the body's
starting frame with odometry: the body reference in the world is the posture in the wheel
frame carried along by the odometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legs.interfaces import LegReference
from robot.config import RobotConfig
from robot.frames import foot_leg_from_world, foot_world_from_leg
from robot.host_common import HostStateError, StanceStatics, central_rate, toward_zero
from robot.host_config import HostConfig
from robot.posture import PostureMove
from robot.statics import ground_reactions_n

_CURVATURE_STEP_PM = 1e-6
"""Curvature step of the central difference that gives the steering rate (1/m)."""


def steer_angles(k: float, feet: np.ndarray) -> np.ndarray:
    """Foot yaw of every wheel (rad) on a path of curvature ``k`` (1/m): each rolls about the turn centre."""
    return np.arctan2(k * feet[:, 0], 1.0 - k * feet[:, 1])


def neutral_feet(robot: RobotConfig) -> np.ndarray:
    """Wheel-frame foot poses ``(n_legs, 6)`` of the neutral stance at the standing height."""
    virtual0 = np.array([0.0, 0.0, robot.standing_height_m(), 0.0, 0.0, 0.0])
    pose = robot.leg.neutral_pose()
    return np.array([foot_world_from_leg(robot, i, virtual0, pose) for i in range(robot.n_legs)])


def curvature_of(t_s: float, vx_mps: float, yaw_rate_radps: float, feet: np.ndarray, max_steer_rad: float) -> float:
    """Path curvature (1/m) of a wheel command, checked against the feet's steering range.

    Raises:
        HostStateError: a non-finite command, a turn in place, or a foot yaw beyond ``max_steer_rad``.
    """
    v, w = float(vx_mps), float(yaw_rate_radps)
    if not (math.isfinite(v) and math.isfinite(w)):
        raise HostStateError(f"wheel command at t = {t_s:.4f} s must be finite, got vx {v!r}, yaw rate {w!r}")
    if w == 0.0:
        return 0.0
    if v == 0.0:
        raise HostStateError(f"wheel command at t = {t_s:.4f} s: yaw rate {w} rad/s at zero speed; the "
                             "wheels steer by yawing the feet and cannot turn the robot in place (walk instead)")
    k = w / v
    worst = float(np.max(np.abs(steer_angles(k, feet))))
    if worst > max_steer_rad:
        raise HostStateError(f"wheel command at t = {t_s:.4f} s: yaw rate {w} rad/s at {v} m/s (curvature "
                             f"{k:.3f} 1/m) needs a foot yawed {math.degrees(worst):.1f} deg, beyond the "
                             f"{math.degrees(max_steer_rad):.0f} deg steering limit")
    return k


@dataclass
class WheelState:
    """The drive under way (wheel frame: the body's frame when the wheels started)."""

    virtual0: np.ndarray
    """Body pose ``(6,)`` in the wheel frame at the start."""
    feet: np.ndarray
    """Foot poses ``(n_legs, 6)`` in the wheel frame at the start."""
    posture: PostureMove
    """The body's posture blend in the wheel frame."""
    odometry: np.ndarray
    """Body x (m), y (m) and yaw (rad) in the world ``(3,)``."""
    yaw0_rad: np.ndarray
    """Foot yaw left from an earlier turn ``(n_legs,)`` (rad), straightening out."""
    level_rad: np.ndarray
    """Levelling correction of the body's roll and pitch ``(2,)`` (rad)."""
    lift_m: np.ndarray
    """Load-sharing lift of every foot ``(n_legs,)`` (m)."""
    speed_mps: float = 0.0
    """Ramped speed (m/s)."""
    speed_cmd_mps: float = 0.0
    """Commanded speed (m/s)."""
    yaw_rate_radps: float = 0.0
    """Yaw rate of the ramped speed on the ramped path (rad/s)."""
    curvature_pm: float = 0.0
    """Ramped path curvature (1/m)."""
    curvature_rate_pmps: float = 0.0
    """Its rate (1/m per s)."""
    curvature_cmd_pm: float = 0.0
    """Commanded path curvature (1/m)."""
    stopping: bool = False
    """Braking to a stand."""
    load_filtered_n: np.ndarray | None = None
    """Filtered wheel loads ``(n_legs,)`` (N; None before the first measurement)."""


class WheelMode:
    """A drive on the wheels from standing back to standing.

    Args:
        robot: the robot model.
        config: the host's tuning.
        t_s: start time (s).
        body: the body's reference pose in the world ``(6,)``.
        legs: every foot's reference in its leg frame ``(n_legs, 6)``.
    """

    def __init__(self, robot: RobotConfig, config: HostConfig, t_s: float, body: np.ndarray,
                 legs: np.ndarray) -> None:
        self.robot = robot
        self.config = config
        n = robot.n_legs
        virtual0 = np.array([0.0, 0.0, body[2], body[3], body[4], 0.0])
        feet0 = np.array([foot_world_from_leg(robot, i, virtual0, legs[i]) for i in range(n)])
        # farthest foot from the body's centre (m): undoing the levelling by an angle a moves it by a times this
        self._lever_m = float(np.max(np.hypot(feet0[:, 0], feet0[:, 1])))
        self.state = WheelState(virtual0=virtual0, feet=feet0,
                                posture=PostureMove(t_s, config.hold_move_s, virtual0.copy(), virtual0.copy()),
                                odometry=np.array([body[0], body[1], body[5]]), yaw0_rad=feet0[:, 5].copy(),
                                level_rad=np.zeros(2), lift_m=np.zeros(n))

    # Commands ------------------------------------------------------------------------
    def set_twist(self, t_s: float, vx_mps: float, yaw_rate_radps: float) -> None:
        """New speed and yaw rate: the speed ramps, the path curvature ramps (feet steer)."""
        k = curvature_of(t_s, vx_mps, yaw_rate_radps, self.state.feet, self.config.max_steer_rad)
        self.state.speed_cmd_mps, self.state.curvature_cmd_pm = float(vx_mps), k
        self.state.stopping = False

    def stop(self) -> None:
        """Ramp the wheels down and the feet straight; once still they lock."""
        self.state.speed_cmd_mps, self.state.curvature_cmd_pm = 0.0, 0.0
        self.state.stopping = True

    def brake(self) -> None:
        """Stop at once (a safe stop): speed, its command and the yaw rate to 0."""
        self.state.speed_mps = self.state.yaw_rate_radps = self.state.speed_cmd_mps = 0.0

    def command_relative(self, t_s: float, dz_m: float, roll_rad: float, pitch_rad: float,
                         duration_s: float) -> None:
        """Blend the body to the starting height + ``dz_m`` with the given roll and pitch."""
        start, _ = self.state.posture.at(t_s)
        target = self.state.virtual0.copy()
        target[2] += dz_m
        target[3], target[4] = roll_rad, pitch_rad
        self.state.posture = PostureMove(t_s, duration_s, start, target)

    def hold(self, t_s: float) -> None:
        """Hold the posture where it is now (a safe stop)."""
        pose = self.state.posture.at(t_s)[0]
        self.state.posture = PostureMove(t_s, self.config.hold_move_s, pose, pose)

    # Where things are ----------------------------------------------------------------
    def body_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Body pose ``(6,)`` in the world (posture carried by the odometry) and its rate ``(6,)``."""
        pose, rate = self.state.posture.at(t_s)
        x, y, yaw = self.state.odometry
        out = pose.copy()
        out[0], out[1], out[5] = x, y, yaw
        return out, rate

    def _virtual(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Body pose and rate in the wheel frame (posture blend + levelling correction)."""
        pose, rate = self.state.posture.at(t_s)
        pose = pose.copy()
        pose[3:5] += self.state.level_rad
        return pose, rate

    def _steered_feet(self) -> np.ndarray:
        """The wheel-frame foot poses: yawed to their steering angles, lifted by the load sharing."""
        st = self.state
        feet = st.feet.copy()
        feet[:, 2] += st.lift_m
        feet[:, 5] = st.yaw0_rad + steer_angles(st.curvature_pm, feet)
        return feet

    def commands(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Per-wheel modes and speeds (rad/s): each wheel at its contact point's speed about the turn centre."""
        n = self.robot.n_legs
        v, k = self.state.speed_mps, self.state.curvature_pm
        feet = self.state.feet
        speeds = v * np.hypot(1.0 - k * feet[:, 1], k * feet[:, 0]) / self.robot.wheel_radius_m
        return ("velocity",) * n, speeds

    # The tick ------------------------------------------------------------------------
    def update(self, t_s: float, dt: float, body_pose: np.ndarray | None,
               loads_n: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
        """Advance by ``dt`` (s) to ``t_s``.

        Returns:
            Once the wheels have stopped and the feet are back: the body pose ``(6,)`` and the
            footholds ``(n_legs, 6)`` to stand on (lock the wheels); None while driving.
        """
        st, cfg = self.state, self.config
        if loads_n is not None and not (st.stopping and st.speed_mps == 0.0):
            self._share_load(t_s, dt, np.asarray(loads_n, dtype=float))
        dv = cfg.wheel_accel_mps2 * dt
        st.speed_mps += min(max(st.speed_cmd_mps - st.speed_mps, -dv), dv)
        if st.stopping:
            # brake on the current path; straighten once still
            k_target = st.curvature_pm if st.speed_mps != 0.0 else 0.0
        else:
            k_target = st.curvature_cmd_pm
        # an S-curve: the curvature rate itself ramps (the feet's yaw rate never steps), bounded by
        # curvature_rate_pmps, braking in time to land on the target
        err = k_target - st.curvature_pm
        acc = cfg.curvature_accel_pmps2
        want = math.copysign(min(cfg.curvature_rate_pmps, math.sqrt(2.0 * acc * abs(err))), err)
        rate = st.curvature_rate_pmps + min(max(want - st.curvature_rate_pmps, -acc * dt), acc * dt)
        dk = rate * dt
        if abs(err) <= acc * dt * dt or (err != 0.0 and dk / err > 1.0):
            dk, rate = err, 0.0                       # arrived (never overshoot)
        st.curvature_pm += dk
        st.curvature_rate_pmps = rate
        st.yaw_rate_radps = st.curvature_pm * st.speed_mps
        # a foot yaw left from an earlier turn straightens out (the wheels then roll true)
        st.yaw0_rad = toward_zero(st.yaw0_rad, cfg.straighten_rate_radps * dt)
        odo = st.odometry
        odo[0] += st.speed_mps * math.cos(odo[2]) * dt
        odo[1] += st.speed_mps * math.sin(odo[2]) * dt
        odo[2] += st.yaw_rate_radps * dt
        still = st.stopping and st.speed_mps == 0.0
        if body_pose is not None and not still:
            # levelling: integrate the measured attitude error into the legs' body-relative attitude
            want_rad = st.posture.at(t_s)[0][3:5]
            lim = cfg.level_limit_rad
            st.level_rad = np.clip(st.level_rad - cfg.level_gain_1ps * (np.asarray(body_pose[3:5]) - want_rad) * dt,
                                   -lim, lim)
        if still and st.curvature_pm == 0.0:
            # still: the feet go back to the posture the wheels started from (load-sharing lift and
            # levelling undone), so that a walk can start from the neutral stance
            st.lift_m = toward_zero(st.lift_m, cfg.straighten_lift_mps * dt)
            # the levelling is undone with every wheel on the ground: at straighten_rate_radps (0.1 rad/s)
            # the farthest foot would start moving at 0.1 m/s and the body's roll and pitch rate step (a
            # thrust peak on every leg at once); no foot moves faster than the lift returns
            level_rate = min(cfg.straighten_rate_radps, cfg.straighten_lift_mps / max(self._lever_m, 1e-9))
            st.level_rad = toward_zero(st.level_rad, level_rate * dt)
            if not np.any(st.lift_m) and not np.any(st.level_rad) and not np.any(st.yaw0_rad):
                # lock the wheels and stand on the feet where they are
                virtual, _ = self._virtual(t_s)
                feet = self._steered_feet()
                legs = [foot_leg_from_world(self.robot, i, virtual, feet[i]) for i in range(self.robot.n_legs)]
                body = np.asarray(body_pose, dtype=float) if body_pose is not None else self.body_reference(t_s)[0]
                return body, np.array([foot_world_from_leg(self.robot, i, body, legs[i])
                                       for i in range(self.robot.n_legs)])
        return None

    def _share_load(self, t_s: float, dt: float, loads_n: np.ndarray) -> None:
        """Load sharing on uneven ground: overloaded wheels rise, unloaded ones reach down.

        An admittance (``load_admittance_mpns`` m/s per N above the static share) with the
        mean offset removed, so the body keeps its height. Six stiff legs on uneven ground are
        hyperstatic: without it the load concentrates on three wheels.
        """
        st, cfg = self.state, self.config
        pose, _ = self._virtual(t_s)
        feet = self._steered_feet()
        share = ground_reactions_n(self.robot, pose, feet, np.ones(self.robot.n_legs))[:, 2]
        # the contact forces of a rigid-body simulation (like a load cell's raw signal) jump from
        # sample to sample: filter them first (first order, load_filter_s)
        a = min(1.0, dt / cfg.load_filter_s) if dt > 0 else 1.0
        st.load_filtered_n = share.copy() if st.load_filtered_n is None else \
            st.load_filtered_n + a * (loads_n - st.load_filtered_n)
        rate = cfg.load_admittance_mpns * (st.load_filtered_n - share)
        rate -= rate.mean()
        st.lift_m = np.clip(st.lift_m + rate * dt, -cfg.max_lift_m, cfg.max_lift_m)

    def references(self, t_s: float, statics: StanceStatics) -> list[LegReference]:
        """Every leg's reference: the posture through the steered feet, the steering rate, the statics."""
        st = self.state
        feet = self._steered_feet()
        pose, rate = self._virtual(t_s)
        n = self.robot.n_legs
        wrenches = statics.wrenches(pose, np.ones(n), feet)
        moving = bool(np.any(rate != 0.0))
        k, k_rate = st.curvature_pm, st.curvature_rate_pmps
        steer_rate = np.zeros(n)
        if k_rate != 0.0:
            eps = _CURVATURE_STEP_PM
            steer_rate = (steer_angles(k + eps, feet) - steer_angles(k - eps, feet)) / (2 * eps) * k_rate
        refs = []
        for i in range(n):
            leg = foot_leg_from_world(self.robot, i, pose, feet[i])
            if moving:
                leg_rate = central_rate(lambda t, i=i: foot_leg_from_world(self.robot, i, st.posture.at(t)[0],
                                                                           feet[i]), t_s)
            else:
                leg_rate = np.zeros(6)
            leg_rate[5] += steer_rate[i]          # leg frames are level: the foot's yaw rate is the steering rate
            refs.append(LegReference(leg, leg_rate, external_wrench_n=wrenches[i]))
        return refs
