"""The host: the robot-level state machine and the source of every leg's reference.

Modes: STANDING (feet on their footholds, body posture commands), WALKING (the gait planner
moves swing feet along arches and the body over the stance feet), WHEEL (feet hold posture,
wheels drive), SAFE_STOP (gait frozen, every foot holds where it is, body stays up).

In stance a foot is fixed in the world, so the leg reference is the foot's pose in the leg
frame that the *desired* body pose implies: driving every stance leg there moves the body to
its desired pose (posture control through the legs).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from gait.config import GaitConfig
from legs.errors import require_finite
from legs.interfaces import LegReference
from legs.rotation import rpy_to_matrix
from robot.config import RobotConfig
from robot.frames import foot_leg_from_world, foot_world_from_leg
from robot.mission import Mission, MissionStep
from robot.posture import PostureMove
from robot.statics import foot_wrench_in_leg_n, ground_reactions_n

_RATE_STEP_S = 1e-4
"""Time step of the central difference that gives every reference's rate (s)."""


def _quintic(x: float) -> tuple[float, float, float]:
    """Quintic 10x^3 - 15x^4 + 6x^5 on [0, 1] and its first two derivatives (in x)."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    return (x**3 * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) ** 2, 60 * x * (1 - x) * (1 - 2 * x))


def _toward_zero(x, step: float):  # noqa: ANN001, ANN202
    """``x`` (a float or an array) moved toward 0 by at most ``step``, landing exactly on 0."""
    return np.sign(x) * np.maximum(np.abs(x) - step, 0.0) if isinstance(x, np.ndarray) else \
        math.copysign(max(abs(x) - step, 0.0), x)


def _smooth(x: float) -> float:
    """Smoothstep 3x^2 - 2x^3 of x clipped to [0, 1]."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class HostStateError(RuntimeError):
    """A command the host cannot carry out in its current mode (named in the message)."""


def _replace_gait(gait: GaitConfig, name: str) -> GaitConfig:
    import dataclasses

    return dataclasses.replace(gait, gait=name)


class RobotMode(enum.Enum):
    """Robot-level state."""

    STANDING = "standing"
    WALKING = "walking"
    WHEEL = "wheel"
    SAFE_STOP = "safe_stop"


@dataclass
class HostOutput:
    """What the host sends out every tick."""

    references: list[LegReference]
    """Every leg's reference."""
    wheel_modes: tuple[str, ...]
    """Per wheel: ``locked`` or ``velocity``."""
    wheel_speeds_radps: np.ndarray
    """Per wheel: commanded speed relative to its platform (rad/s; 0 when locked)."""


class HostController:
    """Host of the robot (the paper's host CPU).

    Args:
        robot: the robot model.
        gait: gait settings used by the mission's ``walk`` steps (defaults when None).
        mission: timeline of operator commands performed by :meth:`tick` (none when None).
    """

    wheel_accel_mps2 = 0.25
    """Ramp of the commanded wheel-mode speed (m/s^2): the hub motors never see a step."""
    level_gain_1ps = 2.0
    """Integral gain of the wheel-mode levelling loop (1/s): body roll/pitch driven to the command."""
    curvature_rate_pmps = 0.2
    """Largest rate of the wheel-mode path curvature (1/m per s): the feet steer smoothly."""
    curvature_accel_pmps2 = 0.4
    """Largest change of that rate (1/m per s^2): the S-curve of the steering."""
    straighten_rate_radps = 0.1
    """Rate at which leftover foot yaw and the levelling correction return to 0 (rad/s)."""
    straighten_lift_mps = 0.01
    """Rate at which the load-sharing lift returns to 0 once the wheels have stopped (m/s)."""
    load_admittance_mpns = 1.5e-5
    """Wheel-mode load sharing: foot lift rate per newton of load above the static share (m/s/N)."""
    load_filter_s = 0.02
    """Time constant of the wheel-load filter ahead of the load sharing (s)."""
    max_lift_m = 0.08
    """Largest load-sharing offset of a foot (m), well within the legs' stroke."""
    max_steer_rad = math.radians(25.0)
    """Largest foot yaw used to steer a wheel (the leg reaches 30 deg at its neutral height)."""

    def __init__(self, robot: RobotConfig, gait: GaitConfig | None = None, mission: Mission | None = None) -> None:
        self.robot = robot
        self.gait = gait or GaitConfig()
        self.mission = mission or Mission()
        self._wheel: dict | None = None
        self._last_tick_s: float | None = None
        self._pending: list[MissionStep] = []
        self.mode = RobotMode.STANDING
        self.load_transfer_s = 0.1
        """Time over which a leg gives up or takes its share of the load (s)."""
        self.contacts: np.ndarray | None = None
        """Measured foot contacts ``(n_legs,)`` bool, set by the caller every tick (None: unknown)."""
        self.clearance_m = 0.005
        """Extra lift of a swing foot above the arch once it has handed over its load (m)."""
        self.clearance_s = 0.4
        """Duration of the clearance rise and descent (s)."""
        self._move: PostureMove | None = None
        self.footholds = np.zeros((robot.n_legs, 6))
        self.body_pose_ref = np.zeros(6)
        self.fault: str | None = None
        self._wrench_key: tuple | None = None
        self._wrench_body: np.ndarray | None = None
        self._wrench_cache = np.zeros((robot.n_legs, 6))
        self._wrench_feet: np.ndarray | None = None
        self._walk: tuple | None = None
        self._walk_targets = None
        self._walk_origin = np.zeros(6)
        self._feet_now = None

    def reset(self, t_s: float, body_pose: np.ndarray, foot_world: np.ndarray) -> None:
        """Start standing at ``body_pose`` ``(6,)`` with feet at ``foot_world`` ``(n_legs, 6)``."""
        require_finite("host body pose", body_pose)
        require_finite("host foot poses", foot_world)
        self.mode = RobotMode.STANDING
        self.footholds = np.array(foot_world, dtype=float)
        self.body_pose_ref = np.array(body_pose, dtype=float)
        self._stand_z = float(body_pose[2])
        self._move = PostureMove(t_s, 1e-3, self.body_pose_ref.copy(), self.body_pose_ref.copy())
        self.fault = None
        self._wrench_key = None
        self._walk = None
        self._walk_targets = None
        self._wheel = None
        self._last_tick_s = None
        self._pending = []
        self.mission.reset()

    def command_posture(self, t_s: float, target_body_pose: np.ndarray, duration_s: float) -> None:
        """Blend the body to ``target_body_pose`` ``(6,)`` over ``duration_s`` (raise, lower, tilt)."""
        start, _ = self.body_reference(t_s)
        self._move = PostureMove(t_s, duration_s, start, np.asarray(target_body_pose, dtype=float))

    def safe_stop(self, t_s: float, reason: str) -> None:
        """Freeze: hold the current body reference, every foot stays where it is, wheels brake."""
        if self._wheel is not None and self._move is not None:
            pose = self._move.at(t_s)[0]                 # wheel mode: the posture in the wheel frame
            self._wheel["v"] = self._wheel["w"] = self._wheel["v_cmd"] = 0.0
        else:
            pose, _ = self.body_reference(t_s)
        self._move = PostureMove(t_s, 1e-3, pose, pose)
        self.mode = RobotMode.SAFE_STOP
        self.fault = reason

    def body_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired body pose ``(6,)`` and rate ``(6,)`` at ``t_s`` (walking: the planned pose)."""
        if self._walk is not None and self._walk_targets is not None:
            return self.walk_body_pose(), np.zeros(6)
        if self._wheel is not None:
            pose, rate = self._move.at(t_s) if self._move is not None else (self._wheel["virtual0"], np.zeros(6))
            x, y, yaw = self._wheel["odo"]
            out = pose.copy()
            out[0], out[1], out[5] = x, y, yaw
            return out, rate
        if self._move is None:
            return self.body_pose_ref.copy(), np.zeros(6)
        return self._move.at(t_s)

    def leg_pose_reference(self, t_s: float, i: int) -> np.ndarray:
        """Leg i's foot pose ``(6,)`` in its leg frame at ``t_s`` (stance: fixed foothold)."""
        body, _ = self.body_reference(t_s)
        return foot_leg_from_world(self.robot, i, body, self.footholds[i])

    def stance_mask(self, t_s: float) -> np.ndarray:
        """``(n_legs,)`` support weights in [0, 1] at ``t_s``: 1 in stance, 0 in the air.

        While walking, a swing leg keeps a fading share of the load for ``load_transfer_s``
        after lift-off and takes a growing share for ``load_transfer_s`` before touchdown
        (its foot is within micrometres of the ground then: the arch starts and ends with
        zero velocity, acceleration and jerk), so the load moves between legs smoothly.
        """
        n = self.robot.n_legs
        if self._walk is None or self._walk_targets is None:
            return np.ones(n)
        phase = self._walk_targets.phase
        # the weights follow the plan; the measured contacts are recorded (self.contacts) but do
        # not gate them: a swing foot within micrometres of the ground at touchdown reads as out
        # of contact while it is already taking its share
        w = np.where(phase.in_swing, 0.0, 1.0)
        tr = self.load_transfer_s
        for i in np.flatnonzero(phase.in_swing):
            since = t_s - phase.lift_off_time_s[i]
            until = phase.touchdown_time_s[i] - t_s
            if since < tr:
                w[i] = max(w[i], _smooth(1.0 - since / tr))
            if until < tr:
                w[i] = max(w[i], _smooth(1.0 - until / tr))
        return w

    # The tick ------------------------------------------------------------------------
    def tick(self, t_s: float, contacts: np.ndarray | None = None,
             body_pose: np.ndarray | None = None, wheel_loads_n: np.ndarray | None = None) -> HostOutput:
        """One host period: mission steps due, mode updates, every leg's reference, wheel commands.

        Args:
            t_s: plant time of this tick (s).
            contacts: measured wheel contacts ``(n_legs,)`` bool (None: unknown).
            body_pose: measured body pose ``(6,)`` (IMU attitude and odometry; None: unknown).
                Used by the wheel-mode levelling loop and to anchor footholds after wheels stop.
            wheel_loads_n: measured ground normal force on every wheel ``(n_legs,)`` (N; load
                cells in the hubs; None: unknown). Used by the wheel-mode load-sharing loop.
        """
        if contacts is not None:
            self.contacts = np.asarray(contacts, dtype=bool)
        if body_pose is not None:
            require_finite("host measured body pose", body_pose)
        dt = 0.0 if self._last_tick_s is None else max(0.0, t_s - self._last_tick_s)
        self._last_tick_s = t_s
        if self.mode is not RobotMode.SAFE_STOP:
            # a step that needs the robot standing waits until the steps or wheels under way finish
            # (and every later step waits behind it: steps run in time order, none overtakes)
            todo, self._pending = self._pending + self.mission.due(t_s), []
            for k, step in enumerate(todo):
                if self._pending or self._must_wait(step):
                    self._pending.append(step)
                    continue
                try:
                    self.perform(t_s, step, body_pose)
                except Exception:
                    self._pending.extend(todo[k + 1:])     # nothing due is lost if the caller goes on
                    raise
        if self.mode is RobotMode.WHEEL:
            self._wheel_update(t_s, dt, body_pose, wheel_loads_n)
        elif self.mode is RobotMode.WALKING:
            self._finish_walk_if_standing(t_s)
        refs = self.references(t_s)
        return HostOutput(refs, *self.wheel_commands())

    def perform(self, t_s: float, step: MissionStep, body_pose: np.ndarray | None = None) -> None:
        """Carry out one mission step now (see :mod:`robot.mission`)."""
        a = step.action
        twist = np.array([step.number("vx_mps"), step.number("vy_mps"), step.number("yaw_rate_radps")])
        if a == "walk":
            if self.mode is RobotMode.WALKING and self._walk is not None:
                if "gait" in step.args and step.args["gait"] != self._walk[0].scheduler.pattern.name:
                    self.switch_gait(t_s, str(step.args["gait"]))
                self.set_twist(t_s, twist)
            else:
                self._require_standing(t_s, "walk")
                gait = self.gait if "gait" not in step.args else _replace_gait(self.gait, step.args["gait"])
                self.start_walking(t_s, gait, twist)
        elif a == "twist":
            self.set_twist(t_s, twist)
        elif a == "switch":
            self.switch_gait(t_s, str(step.args["gait"]))
        elif a == "stop":
            if self.mode is RobotMode.WHEEL:
                self.stop_wheels(t_s)
            else:
                self.stop_walking(t_s)
        elif a == "wheel":
            if self.mode is RobotMode.WHEEL:
                self.set_wheel_twist(t_s, step.number("vx_mps"), step.number("yaw_rate_radps"))
            else:
                self._require_standing(t_s, "wheel")
                self.start_wheels(t_s, step.number("vx_mps"), step.number("yaw_rate_radps"))
        elif a == "posture":
            self.command_relative_posture(t_s, step.number("dz_m"), math.radians(step.number("roll_deg")),
                                          math.radians(step.number("pitch_deg")), step.number("duration_s", 1.0))

    def _must_wait(self, step: MissionStep) -> bool:
        """A walk or wheel step waits while the steps or the wheels under way are finishing."""
        if step.action not in ("walk", "wheel") or self.mode is RobotMode.STANDING:
            return False
        walk_ending = self.mode is RobotMode.WALKING and not self._walk_running()
        wheels_ending = self.mode is RobotMode.WHEEL and self._wheel_stopping()
        return walk_ending or wheels_ending

    def _walk_running(self) -> bool:
        """Walking and not stopping (a new twist is accepted)."""
        from gait.scheduler import GaitMode

        return self._walk is not None and self._walk[0].scheduler.mode not in (GaitMode.STOPPING, GaitMode.STANDING)

    def _wheel_stopping(self) -> bool:
        return self._wheel is not None and bool(self._wheel["stopping"])

    def _require_standing(self, t_s: float, what: str) -> None:
        if self.mode is not RobotMode.STANDING:
            raise HostStateError(f"{what} at t = {t_s:.4f} s: the robot is {self.mode.value}, not standing "
                                 "(stop first and let the steps or the wheels finish)")

    def command_relative_posture(self, t_s: float, dz_m: float, roll_rad: float, pitch_rad: float,
                                 duration_s: float) -> None:
        """Blend the body to the standing height + ``dz_m`` with the given roll and pitch."""
        if self.mode is RobotMode.WHEEL and self._wheel is not None:
            start, _ = self._move.at(t_s) if self._move is not None else (self._wheel["virtual0"], None)
            target = self._wheel["virtual0"].copy()
            target[2] += dz_m
            target[3], target[4] = roll_rad, pitch_rad
            self._move = PostureMove(t_s, duration_s, start, target)
            return
        if self.mode is not RobotMode.STANDING:
            raise HostStateError(f"posture at t = {t_s:.4f} s: the robot is {self.mode.value}; posture moves "
                                 "are for standing or wheel mode")
        target, _ = self.body_reference(t_s)
        target = target.copy()
        target[2] = self._stand_z + dz_m
        target[3], target[4] = roll_rad, pitch_rad
        self.command_posture(t_s, target, duration_s)

    # Wheel mode ------------------------------------------------------------------------
    def _curvature(self, t_s: float, vx_mps: float, yaw_rate_radps: float) -> float:
        """Path curvature (1/m) of a wheel command, checked against the feet's steering range."""
        v, w = float(vx_mps), float(yaw_rate_radps)
        if not (math.isfinite(v) and math.isfinite(w)):
            raise HostStateError(f"wheel command at t = {t_s:.4f} s must be finite, got vx {v!r}, yaw rate {w!r}")
        if w == 0.0:
            return 0.0
        if v == 0.0:
            raise HostStateError(f"wheel command at t = {t_s:.4f} s: yaw rate {w} rad/s at zero speed; the "
                                 "wheels steer by yawing the feet and cannot turn the robot in place (walk instead)")
        k = w / v
        feet = self._wheel["feet"] if self._wheel is not None else self._neutral_feet()
        worst = float(np.max(np.abs(self._steer_angles(k, feet))))
        if worst > self.max_steer_rad:
            raise HostStateError(f"wheel command at t = {t_s:.4f} s: yaw rate {w} rad/s at {v} m/s (curvature "
                                 f"{k:.3f} 1/m) needs a foot yawed {math.degrees(worst):.1f} deg, beyond the "
                                 f"{math.degrees(self.max_steer_rad):.0f} deg steering limit")
        return k

    def _neutral_feet(self) -> np.ndarray:
        virtual0 = np.array([0.0, 0.0, self.robot.standing_height_m(), 0.0, 0.0, 0.0])
        pose = self.robot.leg.neutral_pose()
        return np.array([foot_world_from_leg(self.robot, i, virtual0, pose) for i in range(self.robot.n_legs)])

    @staticmethod
    def _steer_angles(k: float, feet: np.ndarray) -> np.ndarray:
        """Foot yaw of every wheel (rad) on a path of curvature ``k``: each rolls about the turn centre."""
        return np.arctan2(k * feet[:, 0], 1.0 - k * feet[:, 1])

    def start_wheels(self, t_s: float, vx_mps: float, yaw_rate_radps: float) -> None:
        """Drive on the wheels from standing; the legs hold the posture, level the body and steer the feet."""
        self._require_standing(t_s, "wheel")
        self._curvature(t_s, vx_mps, yaw_rate_radps)       # refuse before anything changes
        body, _ = self.body_reference(t_s)
        virtual0 = np.array([0.0, 0.0, body[2], body[3], body[4], 0.0])
        legs = np.array([self.leg_pose_reference(t_s, i) for i in range(self.robot.n_legs)])
        feet0 = np.array([foot_world_from_leg(self.robot, i, virtual0, legs[i]) for i in range(self.robot.n_legs)])
        self._wheel = {"virtual0": virtual0, "feet": feet0, "yaw0": feet0[:, 5].copy(), "v": 0.0, "w": 0.0,
                       "k": 0.0, "k_rate": 0.0, "v_cmd": 0.0, "k_cmd": 0.0,
                       "odo": np.array([body[0], body[1], body[5]]), "level": np.zeros(2), "stopping": False,
                       "lift": np.zeros(self.robot.n_legs), "load_f": None}
        self.set_wheel_twist(t_s, vx_mps, yaw_rate_radps)
        self._move = PostureMove(t_s, 1e-3, virtual0.copy(), virtual0.copy())
        self.mode = RobotMode.WHEEL

    def set_wheel_twist(self, t_s: float, vx_mps: float, yaw_rate_radps: float) -> None:
        """New wheel-mode speed and yaw rate: the speed ramps, the path curvature ramps (feet steer)."""
        if self._wheel is not None:
            k = self._curvature(t_s, vx_mps, yaw_rate_radps)
            self._wheel["v_cmd"], self._wheel["k_cmd"] = float(vx_mps), k
            self._wheel["stopping"] = False

    def stop_wheels(self, t_s: float) -> None:
        """Ramp the wheels down and the feet straight; once still they lock and the robot stands."""
        if self._wheel is not None:
            self._wheel["v_cmd"], self._wheel["k_cmd"] = 0.0, 0.0
            self._wheel["stopping"] = True

    def _wheel_update(self, t_s: float, dt: float, body_pose: np.ndarray | None,
                      loads_n: np.ndarray | None = None) -> None:
        w = self._wheel
        assert w is not None
        if loads_n is not None and not (w["stopping"] and w["v"] == 0.0):
            self._share_load(t_s, dt, np.asarray(loads_n, dtype=float))
        dv = self.wheel_accel_mps2 * dt
        w["v"] += min(max(w["v_cmd"] - w["v"], -dv), dv)
        if w["stopping"]:
            k_target = w["k"] if w["v"] != 0.0 else 0.0   # brake on the current path; straighten once still
        else:
            k_target = w["k_cmd"]
        # an S-curve: the curvature rate itself ramps (the feet's yaw rate never steps), bounded by
        # curvature_rate_pmps, braking in time to land on the target
        err = k_target - w["k"]
        acc = self.curvature_accel_pmps2
        want = math.copysign(min(self.curvature_rate_pmps, math.sqrt(2.0 * acc * abs(err))), err)
        rate = w["k_rate"] + min(max(want - w["k_rate"], -acc * dt), acc * dt)
        dk = rate * dt
        if abs(err) <= acc * dt * dt or (err != 0.0 and dk / err > 1.0):
            dk, rate = err, 0.0                       # arrived (never overshoot)
        w["k"] += dk
        w["k_rate"] = rate
        w["w"] = w["k"] * w["v"]
        # a foot yaw left from an earlier turn straightens out (the wheels then roll true)
        w["yaw0"] = _toward_zero(w["yaw0"], self.straighten_rate_radps * dt)
        odo = w["odo"]
        odo[0] += w["v"] * math.cos(odo[2]) * dt
        odo[1] += w["v"] * math.sin(odo[2]) * dt
        odo[2] += w["w"] * dt
        if body_pose is not None and not (w["stopping"] and w["v"] == 0.0):
            # levelling: integrate the measured attitude error into the legs' body-relative attitude
            want = self._move.at(t_s)[0][3:5] if self._move is not None else w["virtual0"][3:5]
            lim = math.radians(5.0)
            w["level"] = np.clip(w["level"] - self.level_gain_1ps * (np.asarray(body_pose[3:5]) - want) * dt,
                                 -lim, lim)
        if w["stopping"] and w["v"] == 0.0 and w["k"] == 0.0:
            # still: the feet go back to the posture the wheels started from (load-sharing lift and
            # levelling undone), so that a walk can start from the neutral stance
            w["lift"] = _toward_zero(w["lift"], self.straighten_lift_mps * dt)
            w["level"] = _toward_zero(w["level"], self.straighten_rate_radps * dt)
        if (w["stopping"] and w["v"] == 0.0 and w["k"] == 0.0 and not np.any(w["lift"]) and not np.any(w["level"])
                and not np.any(w["yaw0"])):
            # lock the wheels and stand on the feet where they are
            virtual, _ = self._wheel_virtual(t_s)
            feet = self._steered_feet()
            legs = [foot_leg_from_world(self.robot, i, virtual, feet[i]) for i in range(self.robot.n_legs)]
            body = np.asarray(body_pose, dtype=float) if body_pose is not None else self.body_reference(t_s)[0]
            self.body_pose_ref = body.copy()
            self.footholds = np.array([foot_world_from_leg(self.robot, i, body, legs[i])
                                       for i in range(self.robot.n_legs)])
            self._move = PostureMove(t_s, 1e-3, body.copy(), body.copy())
            self._wheel = None
            self.mode = RobotMode.STANDING

    def _share_load(self, t_s: float, dt: float, loads_n: np.ndarray) -> None:
        """Load sharing on uneven ground: overloaded wheels rise, unloaded ones reach down.

        An admittance (``load_admittance_mpns`` m/s per N above the static share) with the
        mean offset removed, so the body keeps its height. Six stiff legs on uneven ground are
        hyperstatic: without it the load concentrates on three wheels.
        """
        w = self._wheel
        assert w is not None
        pose, _ = self._wheel_virtual(t_s)
        feet = self._steered_feet()
        share = ground_reactions_n(self.robot, pose, feet, np.ones(self.robot.n_legs))[:, 2]
        # the contact forces of a rigid-body simulation (like a load cell's raw signal) jump from
        # sample to sample: filter them first (first order, load_filter_s)
        a = min(1.0, dt / self.load_filter_s) if dt > 0 else 1.0
        w["load_f"] = share.copy() if w.get("load_f") is None else w["load_f"] + a * (loads_n - w["load_f"])
        rate = self.load_admittance_mpns * (w["load_f"] - share)
        rate -= rate.mean()
        w["lift"] = np.clip(w["lift"] + rate * dt, -self.max_lift_m, self.max_lift_m)

    def _steered_feet(self, k: float | None = None) -> np.ndarray:
        """The wheel-frame foot poses: yawed to their steering angles, lifted by the load sharing."""
        assert self._wheel is not None
        feet = self._wheel["feet"].copy()
        feet[:, 2] += self._wheel["lift"]
        feet[:, 5] = self._wheel["yaw0"] + self._steer_angles(self._wheel["k"] if k is None else k, feet)
        return feet

    def _wheel_virtual(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Body pose and rate in the wheel frame (posture blend + levelling correction)."""
        assert self._wheel is not None
        pose, rate = self._move.at(t_s) if self._move is not None else (self._wheel["virtual0"], np.zeros(6))
        pose = pose.copy()
        pose[3:5] += self._wheel["level"]
        return pose, rate

    def wheel_commands(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Per-wheel modes and speeds (rad/s): each wheel at its contact point's speed about the turn centre."""
        n = self.robot.n_legs
        if self.mode is not RobotMode.WHEEL or self._wheel is None:
            return ("locked",) * n, np.zeros(n)
        v, k = self._wheel["v"], self._wheel["k"]
        feet = self._wheel["feet"]
        speeds = v * np.hypot(1.0 - k * feet[:, 1], k * feet[:, 0]) / self.robot.wheel_radius_m
        return ("velocity",) * n, speeds

    def _wheel_references(self, t_s: float) -> list[LegReference]:
        assert self._wheel is not None
        feet = self._steered_feet()
        pose, rate = self._wheel_virtual(t_s)
        n = self.robot.n_legs
        wrenches = self._stance_wrenches(pose, np.ones(n), feet)
        moving = bool(np.any(rate != 0.0))
        k, k_rate = self._wheel["k"], self._wheel["k_rate"]
        steer_rate = np.zeros(n)
        if k_rate != 0.0:
            eps = 1e-6
            steer_rate = (self._steer_angles(k + eps, feet) - self._steer_angles(k - eps, feet)) / (2 * eps) * k_rate
        refs = []
        for i in range(n):
            leg = foot_leg_from_world(self.robot, i, pose, feet[i])
            if moving:
                plus = foot_leg_from_world(self.robot, i, self._move.at(t_s + _RATE_STEP_S)[0], feet[i])
                minus = foot_leg_from_world(self.robot, i, self._move.at(t_s - _RATE_STEP_S)[0], feet[i])
                leg_rate = (plus - minus) / (2.0 * _RATE_STEP_S)
            else:
                leg_rate = np.zeros(6)
            leg_rate[5] += steer_rate[i]          # leg frames are level: the foot's yaw rate is the steering rate
            refs.append(LegReference(leg, leg_rate, external_wrench_n=wrenches[i]))
        return refs

    def _finish_walk_if_standing(self, t_s: float) -> None:
        """After a stop, once every foot is down and its reference still, stand on the footholds."""
        from gait.scheduler import GaitMode

        if self._walk is None or self._feet_now is None:
            return
        planner = self._walk[0]
        if planner.scheduler.mode is not GaitMode.STANDING:
            return
        if np.max(np.abs(self._feet_now.velocities_mps)) > 1e-9 or not self._walk_settled_since(t_s):
            return
        body = self.walk_body_pose()
        legs = np.zeros((self.robot.n_legs, 6))
        legs[:, :3] = self._feet_now.positions_m
        legs[:, 5] = self._yaw["yaw"]
        self.footholds = np.array([foot_world_from_leg(self.robot, i, body, legs[i]) for i in range(self.robot.n_legs)])
        self.body_pose_ref = body.copy()
        self._move = PostureMove(t_s, 1e-3, body.copy(), body.copy())
        self._walk = None
        self._walk_targets = None
        self._feet_now = None
        self.mode = RobotMode.STANDING

    def _walk_settled_since(self, t_s: float) -> bool:
        # the stance weights are all 1 again (the last touchdown's load transfer is over)
        return bool(np.all(self.stance_mask(t_s) >= 1.0))

    # Walking -----------------------------------------------------------------------
    def start_walking(self, t_s: float, gait: GaitConfig, twist: np.ndarray) -> None:
        """Walk from standing with a gait and a body twist [vx_mps, vy_mps, yaw_rate_radps].

        The planner starts from the neutral stance (every foot straight under its hip) at the
        current body height: the feet must be there (within 1 mm), or the start is refused. A
        foot still yawed from an earlier turn keeps its heading and straightens in its first swing.

        Raises:
            HostStateError: a foot is off the neutral stance, or the yaw rate would twist a stance
                foot beyond the steering limit over one stance.
        """
        from gait.footholds import make_planner
        from gait.smoothing import FootSmoother

        planner = make_planner(gait, self.robot.hips_m(), self.robot.leg, self.robot.hip_yaw_rad)
        first = planner.reset(t_s)
        legs = np.array([self.leg_pose_reference(t_s, i) for i in range(self.robot.n_legs)])
        off = np.linalg.norm(legs[:, :3] - first.positions_m, axis=1)
        if np.max(off) > 1e-3:
            i = int(np.argmax(off))
            raise HostStateError(f"walk at t = {t_s:.4f} s: leg {i}'s foot is {off[i] * 1e3:.1f} mm off the neutral "
                                 "stance the gait starts from (limit 1 mm); stand on the neutral stance first")
        self._check_turn(t_s, planner, float(np.asarray(twist, dtype=float)[2]))
        smoother = FootSmoother(self.robot.n_legs, gait.smoothing)
        # the smoother's clock: its first tick is this one. It starts where the feet are (their
        # current references, within 1 mm of the neutral stance, checked above) at rest, and
        # reaches the plan jerk-limited: a leftover sub-millimetre offset is no step for the legs
        smoother.reset(t_s - gait.smoothing.control_period_s, legs[:, :3], np.zeros_like(first.velocities_mps),
                       np.zeros_like(first.accelerations_mps2))
        planner.start(t_s, np.asarray(twist, dtype=float))
        body, _ = self.body_reference(t_s)
        self._walk = (planner, smoother)
        self._walk_origin = body.copy()        # odometry frame = the body frame at the start
        self._walk_targets = first
        self._walk_t = -math.inf
        self._feet_now = None
        n = self.robot.n_legs
        # foot yaw in the leg frames: a stance foot keeps its world heading while the body turns
        self._yaw = {"t": -math.inf, "yaw": legs[:, 5].copy(), "rate": np.zeros(n), "td": body[5] + legs[:, 5],
                     "lo": np.zeros(n), "air": np.zeros(n, dtype=bool)}
        self.mode = RobotMode.WALKING

    def _check_turn(self, t_s: float, planner, yaw_rate: float) -> None:  # noqa: ANN001
        """Refuse a yaw rate that twists a stance foot past the steering limit within one stance."""
        stance_s = planner.scheduler.stance_duration_s + 2.0 * self.load_transfer_s
        twist = abs(yaw_rate) * stance_s
        if twist > self.max_steer_rad:
            raise HostStateError(f"walk at t = {t_s:.4f} s: yaw rate {yaw_rate} rad/s over a {stance_s:.1f} s stance "
                                 f"({planner.scheduler.pattern.name}) twists a stance foot {math.degrees(twist):.1f} "
                                 f"deg, beyond the {math.degrees(self.max_steer_rad):.0f} deg foot yaw limit")

    def stop_walking(self, t_s: float) -> None:
        """Finish the current steps and come back to standing (the planner's stop)."""
        if self._walk is not None:
            self._walk[0].stop(t_s)

    def set_twist(self, t_s: float, twist: np.ndarray) -> None:
        """Change the commanded body twist while walking."""
        if self._walk is not None:
            self._check_turn(t_s, self._walk[0], float(np.asarray(twist, dtype=float)[2]))
            self._walk[0].set_twist(t_s, np.asarray(twist, dtype=float))

    def switch_gait(self, t_s: float, gait: str, cycle_s: float | None = None) -> None:
        """Switch gait while walking (the planner picks the safe instant)."""
        if self._walk is not None:
            self._walk[0].switch_gait(t_s, gait, cycle_s)

    def _walk_update(self, t_s: float) -> None:
        if self._feet_now is not None and t_s == self._walk_t:
            return                          # already advanced to this tick (references are idempotent)
        planner, smoother = self._walk  # type: ignore[misc]
        lookahead = smoother.lookahead_s
        nominal = planner.update(t_s + lookahead) if smoother.needs_nominal else None
        if nominal is not None:
            self._walk_targets = nominal.copy()
            pos, vel, acc = self._with_clearance(t_s + lookahead, nominal)
            feet = smoother.update(t_s, pos, vel, acc)
        else:
            feet = smoother.update(t_s, None)
        self._feet_now = feet
        self._walk_t = t_s

    def _with_clearance(self, t_s: float, nominal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # noqa: ANN001
        """Nominal feet plus a lift-off clearance.

        Once a swing leg has handed over its load, its foot rises ``clearance_m`` above the
        arch (a quintic over ``clearance_s``), and comes back onto the arch before the
        touchdown load transfer; the smoother then keeps the sum within the jerk limits. A
        foot that leaves the ground at the arch's own pace (z ~ tau^4) lingers for a tenth of
        a second within micrometres of it, where contact chatter and the stiff leg loop feed
        each other.
        """
        pos = nominal.positions_m.copy()
        vel = nominal.velocities_mps.copy()
        acc = nominal.accelerations_mps2.copy()
        phase = nominal.phase
        c, d, tr = self.clearance_m, self.clearance_s, self.load_transfer_s
        for i in np.flatnonzero(phase.in_swing):
            up = t_s - (phase.lift_off_time_s[i] + 0.5 * tr)     # rise as the last half of the load goes
            down = (phase.touchdown_time_s[i] - 0.5 * tr) - t_s  # back on the arch as the load comes
            s_up, v_up, a_up = _quintic(up / d)
            s_dn, v_dn, a_dn = _quintic(down / d)
            if s_up <= s_dn:
                s, v, a = s_up, v_up / d, a_up / d / d
            else:
                s, v, a = s_dn, -v_dn / d, a_dn / d / d
            pos[i, 2] += c * s
            vel[i, 2] += c * v
            acc[i, 2] += c * a
        return pos, vel, acc

    def walk_body_pose(self) -> np.ndarray:
        """Planned body pose ``(6,)`` in the world while walking (odometry composed with the start)."""
        if self._walk_targets is None:
            return self.body_pose_ref.copy()
        x, y, yaw = self._walk_targets.body_pose
        o = self._walk_origin
        c, s = np.cos(o[5]), np.sin(o[5])
        return np.array([o[0] + c * x - s * y, o[1] + s * x + c * y, o[2], o[3], o[4], o[5] + yaw])

    def references(self, t_s: float) -> list[LegReference]:
        """Every leg's reference at ``t_s``.

        Pose from the desired body pose and the foothold, rate by central difference, and for
        a stance leg the static ground reaction as its measured disturbance.
        """
        if self._walk is not None and self.mode in (RobotMode.WALKING, RobotMode.SAFE_STOP):
            return self._walk_references(t_s)
        if self._wheel is not None and self.mode in (RobotMode.WHEEL, RobotMode.SAFE_STOP):
            return self._wheel_references(t_s)
        n = self.robot.n_legs
        body, body_rate = self.body_reference(t_s)
        stance = self.stance_mask(t_s)
        wrenches = self._stance_wrenches(body, stance)
        moving = bool(np.any(body_rate != 0.0))
        refs = []
        for i in range(n):
            pose = self.leg_pose_reference(t_s, i)
            if moving:
                plus = self.leg_pose_reference(t_s + _RATE_STEP_S, i)
                minus = self.leg_pose_reference(t_s - _RATE_STEP_S, i)
                rate = (plus - minus) / (2.0 * _RATE_STEP_S)
            else:
                rate = np.zeros(6)   # body still and foot on its foothold: the reference is constant
            refs.append(LegReference(pose, rate, external_wrench_n=wrenches[i] if stance[i] else None))
        return refs

    def _walk_references(self, t_s: float) -> list[LegReference]:
        if self.mode is RobotMode.WALKING:
            self._walk_update(t_s)
        feet = self._feet_now
        stance = self.stance_mask(t_s)
        body = self.walk_body_pose()
        # the stance feet's world positions for the statics: body (level) + hip + foot
        foot_world = np.zeros((self.robot.n_legs, 6))
        r_b = rpy_to_matrix(*body[3:])
        for i in range(self.robot.n_legs):
            in_body = self.robot.hips_m()[i] + self.robot.hip_rotation(i) @ feet.positions_m[i]
            foot_world[i, :3] = body[:3] + r_b @ in_body
        wrenches = self._stance_wrenches(body, stance, foot_world)
        if self.mode is RobotMode.WALKING:
            self._foot_yaw_update(t_s, body[5], stance)
        refs = []
        for i in range(self.robot.n_legs):
            pose = np.zeros(6)
            rate = np.zeros(6)
            pose[:3] = feet.positions_m[i]
            rate[:3] = feet.velocities_mps[i]
            pose[5], rate[5] = self._yaw["yaw"][i], self._yaw["rate"][i]
            refs.append(LegReference(pose, rate, external_wrench_n=wrenches[i] if stance[i] > 0 else None))
        return refs

    def _foot_yaw_update(self, t_s: float, body_yaw: float, stance: np.ndarray) -> None:
        """Foot yaw references (leg frames) of this tick.

        A foot on the ground (support weight > 0) keeps the world heading it landed with, so
        its yaw in the leg frame is minus the body's turn since touchdown (a locked wheel on the
        ground does not twist); a foot in the air turns back to 0 (a smoothstep over its time in
        the air), so it lands straight under its hip's heading.
        """
        st = self._yaw
        if t_s == st["t"]:
            return
        phase = self._walk_targets.phase
        yaw = st["yaw"].copy()
        for i in range(self.robot.n_legs):
            if stance[i] > 0.0:
                if st["air"][i]:
                    st["td"][i] = body_yaw + yaw[i]      # touchdown: keep the heading it lands with
                    st["air"][i] = False
                yaw[i] = st["td"][i] - body_yaw
            else:
                if not st["air"][i]:
                    st["lo"][i] = yaw[i]
                    st["air"][i] = True
                # over the time the foot is in the air: from the end of its lift-off load transfer
                # to the start of its touchdown transfer
                t0 = phase.lift_off_time_s[i] + self.load_transfer_s
                span = phase.touchdown_time_s[i] - self.load_transfer_s - t0
                x = (t_s - t0) / span if span > 0 else 1.0
                yaw[i] = st["lo"][i] * (1.0 - _smooth(x))
        dt = t_s - st["t"]
        st["rate"] = (yaw - st["yaw"]) / dt if math.isfinite(dt) and dt > 0 else np.zeros_like(yaw)
        st["yaw"], st["t"] = yaw, t_s

    def _stance_wrenches(self, body: np.ndarray, stance: np.ndarray,
                         foot_world: np.ndarray | None = None) -> np.ndarray:
        """Static ground-reaction wrenches ``(n_legs, 6)`` in leg frames.

        Recomputed only when the stance set changes or the body reference moves by more than 1 mm / 1 mrad (the statics
        change by far less than the MPC notices in between).
        """
        feet = self.footholds if foot_world is None else foot_world
        key = tuple(float(s) for s in stance)
        if (self._wrench_key == key and self._wrench_body is not None and self._wrench_feet is not None
                and np.max(np.abs(body - self._wrench_body)) < 1e-3
                and np.max(np.abs(feet - self._wrench_feet)) < 1e-3):
            return self._wrench_cache
        ground = ground_reactions_n(self.robot, body, feet, stance)
        out = np.zeros((self.robot.n_legs, 6))
        for i in np.flatnonzero(np.asarray(stance) > 0):
            out[i] = foot_wrench_in_leg_n(self.robot, int(i), body, feet, ground[i])
        self._wrench_feet = feet.copy()
        self._wrench_key, self._wrench_body, self._wrench_cache = key, body.copy(), out
        return out

    # Distributed runtime (comms/host_node.py): leaving a safe stop, gait status -----------
    # This block only adds methods; nothing above calls them.
    def resume(self, t_s: float) -> RobotMode:
        """Leave SAFE_STOP: go on with what the robot did before the stop (the fault is cleared).

        Walking goes on from the frozen gait: the caller must tick the host on a clock that
        stood still while the robot was stopped (comms.host_node does: plant time minus the
        time spent stopped), so that the planner and the smoother continue from the instant
        they froze. Wheel mode brakes to a stand; standing stays standing.

        Returns:
            The new mode.

        Raises:
            HostStateError: the robot is not in SAFE_STOP.
        """
        if self.mode is not RobotMode.SAFE_STOP:
            raise HostStateError(f"resume at t = {t_s:.4f} s: the robot is {self.mode.value}, not safe_stop")
        if self._walk is not None and self._walk_targets is not None:
            self.mode = RobotMode.WALKING
        elif self._wheel is not None:
            self._wheel["stopping"] = True           # wheels braked at the stop: lock them and stand
            self.mode = RobotMode.WHEEL
        else:
            self.mode = RobotMode.STANDING
        self.fault = None
        return self.mode

    def gait_status(self, t_s: float) -> tuple[str, float, np.ndarray]:
        """Gait name, phase of the gait cycle in [0, 1] and the swing legs ``(n_legs,)`` bool at ``t_s``.

        Standing, in wheel mode or stopped before any walk: ``("none", 0.0, all False)``.
        """
        n = self.robot.n_legs
        if self._walk is None or self._walk_targets is None:
            return "none", 0.0, np.zeros(n, dtype=bool)
        phase = self._walk_targets.phase
        scheduler = self._walk[0].scheduler
        p = float(scheduler.pattern_phase(t_s))
        p = min(max(p if math.isfinite(p) else 0.0, 0.0), 1.0)
        return str(phase.gait), p, np.array(phase.in_swing, dtype=bool)
