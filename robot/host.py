"""The host: the robot-level state machine and the source of every leg's reference.

Modes: STANDING (feet on their footholds, body posture commands; :mod:`robot.host_standing`),
WALKING (the gait planner moves swing feet along arches and the body over the stance feet;
:mod:`robot.host_walking`), WHEEL (feet hold posture, wheels drive; :mod:`robot.host_wheels`),
SAFE_STOP (gait frozen, every foot holds where it is, body stays up). :class:`HostController`
composes them: it performs the mission's steps, switches modes, stops and resumes; every tuning
value is in its :class:`robot.host_config.HostConfig`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from gait import kernels as gait_kernels
from gait.config import GaitConfig
from legs.errors import require_finite
from legs.interfaces import LegReference
from robot import host_kernels
from robot.config import RobotConfig
from robot.frames import foot_leg_from_world
from robot.host_common import HostOutput, HostStateError, RobotMode, StanceStatics
from robot.host_config import HostConfig
from robot.host_standing import StandingMode
from robot.host_walking import WalkingMode
from robot.host_wheels import WheelMode, curvature_of, neutral_feet
from robot.mission import Mission, MissionStep
from robot.posture import PostureMove

__all__ = ["HostConfig", "HostController", "HostOutput", "HostStateError", "RobotMode"]

_KERNELS_WARM: list[bool] = [False]
"""Whether this process has loaded the compiled kernels (:func:`warm_up_kernels`)."""


def warm_up_kernels(n_legs: int) -> None:
    """Load the host's and the gait's compiled kernels once per process, before any tick.

    numba loads a cached kernel at its first call (milliseconds each, about 30 ms for a walk's
    first tick on the machine of the README's figures): a host loads them when it is built,
    so that no tick of a run pays for it (:func:`gait.kernels.warm_up`, :func:`robot.host_kernels.warm_up`).
    """
    if _KERNELS_WARM[0]:
        return                       # the kernels' argument types do not depend on the leg count
    gait_kernels.warm_up(n_legs)
    host_kernels.warm_up(n_legs)
    _KERNELS_WARM[0] = True


class HostController:
    """Host of the robot (the paper's host CPU).

    Args:
        robot: the robot model.
        gait: gait settings used by the mission's ``walk`` steps (defaults when None).
        mission: timeline of operator commands performed by :meth:`tick` (none when None).
        config: the host's tuning (defaults when None).
    """

    def __init__(self, robot: RobotConfig, gait: GaitConfig | None = None, mission: Mission | None = None,
                 config: HostConfig | None = None) -> None:
        self.robot = robot
        self.gait = gait or GaitConfig()
        self.mission = mission or Mission()
        self.config = config or HostConfig()
        self.mode = RobotMode.STANDING
        self.contacts: np.ndarray | None = None
        """Measured foot contacts ``(n_legs,)`` bool, set by the caller every tick (None: unknown)."""
        self.fault: str | None = None
        """Why the robot is in SAFE_STOP (None otherwise)."""
        self._standing = StandingMode(robot, self.config)
        self._walking: WalkingMode | None = None
        self._wheels: WheelMode | None = None
        self._statics = StanceStatics(robot, self.config.statics_refresh_m_rad)
        self._last_tick_s: float | None = None
        self._pending: list[MissionStep] = []
        warm_up_kernels(robot.n_legs)

    def reset(self, t_s: float, body_pose: np.ndarray, foot_world: np.ndarray) -> None:
        """Start standing at ``body_pose`` ``(6,)`` with feet at ``foot_world`` ``(n_legs, 6)``."""
        require_finite("host body pose", body_pose)
        require_finite("host foot poses", foot_world)
        self.mode = RobotMode.STANDING
        self._standing.reset(t_s, body_pose, foot_world)
        self.fault = None
        self._statics.clear()
        self._walking = None
        self._wheels = None
        self._last_tick_s = None
        self._pending = []
        self.mission.reset()

    # What the modes hold -----------------------------------------------------------------
    @property
    def footholds(self) -> np.ndarray:
        """Every foot's standing pose in the world ``(n_legs, 6)``."""
        return self._standing.state.footholds

    @property
    def body_pose_ref(self) -> np.ndarray:
        """The body pose ``(6,)`` the robot last stood at (reset, or the end of a walk or a drive)."""
        return self._standing.state.body_pose

    @property
    def walking(self) -> WalkingMode | None:
        """The walk under way (also while safe-stopped from it), else None."""
        return self._walking

    @property
    def wheels(self) -> WheelMode | None:
        """The drive under way (also while safe-stopped from it), else None."""
        return self._wheels

    @property
    def pending(self) -> tuple[MissionStep, ...]:
        """Mission steps that are due but wait for the robot to stand."""
        return tuple(self._pending)

    # Posture, stop, resume ---------------------------------------------------------------
    def command_posture(self, t_s: float, target_body_pose: np.ndarray, duration_s: float) -> None:
        """Blend the body to ``target_body_pose`` ``(6,)`` over ``duration_s`` (raise, lower, tilt)."""
        start, _ = self.body_reference(t_s)
        move = PostureMove(t_s, duration_s, start, np.asarray(target_body_pose, dtype=float))
        if self._wheels is not None:
            self._wheels.state.posture = move
        else:
            self._standing.state.posture = move

    def command_relative_posture(self, t_s: float, dz_m: float, roll_rad: float, pitch_rad: float,
                                 duration_s: float) -> None:
        """Blend the body to the standing height + ``dz_m`` with the given roll and pitch."""
        if self.mode is RobotMode.WHEEL and self._wheels is not None:
            self._wheels.command_relative(t_s, dz_m, roll_rad, pitch_rad, duration_s)
            return
        if self.mode is not RobotMode.STANDING:
            raise HostStateError(f"posture at t = {t_s:.4f} s: the robot is {self.mode.value}; posture moves "
                                 "are for standing or wheel mode")
        self._standing.command_relative(t_s, dz_m, roll_rad, pitch_rad, duration_s)

    def safe_stop(self, t_s: float, reason: str) -> None:
        """Freeze: hold the current body reference, every foot stays where it is, wheels brake."""
        if self._wheels is not None:
            self._wheels.hold(t_s)                     # wheel mode: the posture in the wheel frame
            self._wheels.brake()
        else:
            self._standing.hold(t_s, self.body_reference(t_s)[0])
        self.mode = RobotMode.SAFE_STOP
        self.fault = reason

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
        if self._walking is not None:
            self.mode = RobotMode.WALKING
        elif self._wheels is not None:
            self._wheels.state.stopping = True        # wheels braked at the stop: lock them and stand
            self.mode = RobotMode.WHEEL
        else:
            self.mode = RobotMode.STANDING
        self.fault = None
        return self.mode

    # References --------------------------------------------------------------------------
    def body_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired body pose ``(6,)`` and rate ``(6,)`` at ``t_s`` (walking: the planned pose)."""
        if self._walking is not None:
            return self._walking.body_pose(), np.zeros(6)
        if self._wheels is not None:
            return self._wheels.body_reference(t_s)
        return self._standing.body_reference(t_s)

    def walk_body_pose(self) -> np.ndarray:
        """Planned body pose ``(6,)`` in the world while walking (odometry composed with the start)."""
        if self._walking is None:
            return self.body_pose_ref.copy()
        return self._walking.body_pose()

    def leg_pose_reference(self, t_s: float, i: int) -> np.ndarray:
        """Leg i's foot pose ``(6,)`` in its leg frame at ``t_s`` (stance: fixed foothold)."""
        body, _ = self.body_reference(t_s)
        return foot_leg_from_world(self.robot, i, body, self.footholds[i])

    def stance_mask(self, t_s: float) -> np.ndarray:
        """``(n_legs,)`` support weights in [0, 1] at ``t_s``: 1 in stance, 0 in the air.

        See :meth:`robot.host_walking.WalkingMode.stance_mask`.
        """
        if self._walking is None:
            return np.ones(self.robot.n_legs)
        return self._walking.stance_mask(t_s)

    def references(self, t_s: float) -> list[LegReference]:
        """Every leg's reference at ``t_s``.

        Pose from the desired body pose and the foothold, rate by central difference, and for
        a stance leg the static ground reaction as its measured disturbance.
        """
        if self._walking is not None:
            return self._walking.references(t_s, self._statics, advance=self.mode is RobotMode.WALKING)
        if self._wheels is not None:
            return self._wheels.references(t_s, self._statics)
        return self._standing.references(t_s, self._statics)

    def wheel_commands(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Per-wheel modes and speeds (rad/s): each wheel at its contact point's speed about the turn centre."""
        n = self.robot.n_legs
        if self.mode is not RobotMode.WHEEL or self._wheels is None:
            return ("locked",) * n, np.zeros(n)
        return self._wheels.commands()

    def gait_status(self, t_s: float) -> tuple[str, float, np.ndarray]:
        """Gait name, phase of the gait cycle in [0, 1] and the swing legs ``(n_legs,)`` bool at ``t_s``.

        Standing, in wheel mode or stopped before any walk: ``("none", 0.0, all False)``.
        """
        if self._walking is None:
            return "none", 0.0, np.zeros(self.robot.n_legs, dtype=bool)
        return self._walking.gait_status(t_s)

    # The tick ----------------------------------------------------------------------------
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
        if body_pose is not None and not host_kernels.all_finite(np.asarray(body_pose, dtype=float)):
            require_finite("host measured body pose", body_pose)     # raises, naming the bad entries
        dt = 0.0 if self._last_tick_s is None else max(0.0, t_s - self._last_tick_s)
        self._last_tick_s = t_s
        if self.mode is not RobotMode.SAFE_STOP and (self._pending or self.mission.any_due(t_s)):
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
        if self.mode is RobotMode.WHEEL and self._wheels is not None:
            stand = self._wheels.update(t_s, dt, body_pose, wheel_loads_n)
            if stand is not None:
                self._stand_on(t_s, *stand)
        elif self.mode is RobotMode.WALKING and self._walking is not None:
            stand = self._walking.finished(t_s)
            if stand is not None:
                self._stand_on(t_s, *stand)
        refs = self.references(t_s)
        return HostOutput(refs, *self.wheel_commands())

    def _stand_on(self, t_s: float, body: np.ndarray, footholds: np.ndarray) -> None:
        """A walk or a drive is over: stand at ``body`` ``(6,)`` on ``footholds`` ``(n_legs, 6)``."""
        self._standing.stand_on(t_s, body, footholds)
        self._walking = None
        self._wheels = None
        self.mode = RobotMode.STANDING

    # Mission steps -----------------------------------------------------------------------
    def perform(self, t_s: float, step: MissionStep, body_pose: np.ndarray | None = None) -> None:
        """Carry out one mission step now (see :mod:`robot.mission`)."""
        a = step.action
        twist = np.array([step.number("vx_mps"), step.number("vy_mps"), step.number("yaw_rate_radps")])
        if a == "walk":
            if self.mode is RobotMode.WALKING and self._walking is not None:
                if "gait" in step.args and step.args["gait"] != self._walking.pattern_name:
                    self.switch_gait(t_s, str(step.args["gait"]))
                self.set_twist(t_s, twist)
            else:
                self._require_standing(t_s, "walk")
                gait = self.gait if "gait" not in step.args else dataclasses.replace(self.gait,
                                                                                     gait=step.args["gait"])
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
        walk_ending = self.mode is RobotMode.WALKING and not (self._walking is not None and self._walking.running())
        wheels_ending = self.mode is RobotMode.WHEEL and self._wheels is not None and self._wheels.state.stopping
        return walk_ending or wheels_ending

    def _require_standing(self, t_s: float, what: str) -> None:
        if self.mode is not RobotMode.STANDING:
            raise HostStateError(f"{what} at t = {t_s:.4f} s: the robot is {self.mode.value}, not standing "
                                 "(stop first and let the steps or the wheels finish)")

    def _legs_now(self, t_s: float) -> np.ndarray:
        """Every foot's current reference pose in its leg frame ``(n_legs, 6)``."""
        return np.array([self.leg_pose_reference(t_s, i) for i in range(self.robot.n_legs)])

    # Walking -----------------------------------------------------------------------------
    def start_walking(self, t_s: float, gait: GaitConfig, twist: np.ndarray) -> None:
        """Walk from standing with a gait and a body twist [vx_mps, vy_mps, yaw_rate_radps].

        The planner starts from the neutral stance (every foot straight under its hip) at the
        current body height: the feet must be there (within ``neutral_tolerance_m``), or the
        start is refused. A foot still yawed from an earlier turn keeps its heading and
        straightens in its first swing.

        Raises:
            HostStateError: a foot is off the neutral stance, or the yaw rate would twist a stance
                foot beyond the steering limit over one stance.
        """
        legs = self._legs_now(t_s)
        body, _ = self.body_reference(t_s)
        self._walking = WalkingMode(self.robot, self.config, gait, twist, t_s, legs, body)
        self.mode = RobotMode.WALKING

    def stop_walking(self, t_s: float) -> None:
        """Finish the current steps and come back to standing (the planner's stop)."""
        if self._walking is not None:
            self._walking.stop(t_s)

    def set_twist(self, t_s: float, twist: np.ndarray) -> None:
        """Change the commanded body twist while walking."""
        if self._walking is not None:
            self._walking.set_twist(t_s, twist)

    def switch_gait(self, t_s: float, gait: str, cycle_s: float | None = None) -> None:
        """Switch gait while walking (the planner picks the safe instant)."""
        if self._walking is not None:
            self._walking.switch_gait(t_s, gait, cycle_s)

    # Wheel mode --------------------------------------------------------------------------
    def start_wheels(self, t_s: float, vx_mps: float, yaw_rate_radps: float) -> None:
        """Drive on the wheels from standing; the legs hold the posture, level the body and steer the feet."""
        self._require_standing(t_s, "wheel")
        # refuse before anything changes
        curvature_of(t_s, vx_mps, yaw_rate_radps, neutral_feet(self.robot), self.config.max_steer_rad)
        body, _ = self.body_reference(t_s)
        wheels = WheelMode(self.robot, self.config, t_s, body, self._legs_now(t_s))
        wheels.set_twist(t_s, vx_mps, yaw_rate_radps)
        self._wheels = wheels
        self.mode = RobotMode.WHEEL

    def set_wheel_twist(self, t_s: float, vx_mps: float, yaw_rate_radps: float) -> None:
        """New wheel-mode speed and yaw rate: the speed ramps, the path curvature ramps (feet steer)."""
        if self._wheels is not None:
            self._wheels.set_twist(t_s, vx_mps, yaw_rate_radps)

    def stop_wheels(self, t_s: float) -> None:
        """Ramp the wheels down and the feet straight; once still they lock and the robot stands."""
        if self._wheels is not None:
            self._wheels.stop()
