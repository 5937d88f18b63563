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

import numpy as np

from legs.errors import require_finite
from legs.interfaces import LegReference
from robot.config import RobotConfig
from robot.controller import supported_mass_kg
from robot.frames import foot_leg_from_world
from robot.posture import PostureMove
from robot.statics import foot_wrench_in_leg_n, ground_reactions_n

_RATE_STEP_S = 1e-4
"""Time step of the central difference that gives every reference's rate (s)."""


class RobotMode(enum.Enum):
    """Robot-level state."""

    STANDING = "standing"
    WALKING = "walking"
    WHEEL = "wheel"
    SAFE_STOP = "safe_stop"


class HostController:
    """Host of the robot (the paper's host CPU).

    Args:
        robot: the robot model.
    """

    def __init__(self, robot: RobotConfig) -> None:
        self.robot = robot
        self.mode = RobotMode.STANDING
        self._move: PostureMove | None = None
        self.footholds = np.zeros((robot.n_legs, 6))
        self.body_pose_ref = np.zeros(6)
        self.fault: str | None = None
        self._wrench_key: tuple | None = None
        self._wrench_body: np.ndarray | None = None
        self._wrench_cache = np.zeros((robot.n_legs, 6))

    def reset(self, t_s: float, body_pose: np.ndarray, foot_world: np.ndarray) -> None:
        """Start standing at ``body_pose`` ``(6,)`` with feet at ``foot_world`` ``(n_legs, 6)``."""
        require_finite("host body pose", body_pose)
        require_finite("host foot poses", foot_world)
        self.mode = RobotMode.STANDING
        self.footholds = np.array(foot_world, dtype=float)
        self.body_pose_ref = np.array(body_pose, dtype=float)
        self._move = PostureMove(t_s, 1e-3, self.body_pose_ref.copy(), self.body_pose_ref.copy())
        self.fault = None
        self._wrench_key = None

    def command_posture(self, t_s: float, target_body_pose: np.ndarray, duration_s: float) -> None:
        """Blend the body to ``target_body_pose`` ``(6,)`` over ``duration_s`` (raise, lower, tilt)."""
        start, _ = self.body_reference(t_s)
        self._move = PostureMove(t_s, duration_s, start, np.asarray(target_body_pose, dtype=float))

    def safe_stop(self, t_s: float, reason: str) -> None:
        """Freeze: hold the current body reference, every foot stays where it is."""
        pose, _ = self.body_reference(t_s)
        self._move = PostureMove(t_s, 1e-3, pose, pose)
        self.mode = RobotMode.SAFE_STOP
        self.fault = reason

    def body_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired body pose ``(6,)`` and rate ``(6,)`` at ``t_s``."""
        if self._move is None:
            return self.body_pose_ref.copy(), np.zeros(6)
        return self._move.at(t_s)

    def stance_mass_kg(self, n_stance: int) -> float:
        """Body share one stance leg carries (kg)."""
        return supported_mass_kg(self.robot) / max(1, n_stance)

    def leg_pose_reference(self, t_s: float, i: int) -> np.ndarray:
        """Leg i's foot pose ``(6,)`` in its leg frame at ``t_s`` (stance: fixed foothold)."""
        body, _ = self.body_reference(t_s)
        return foot_leg_from_world(self.robot, i, body, self.footholds[i])

    def stance_mask(self, t_s: float) -> np.ndarray:
        """``(n_legs,)`` bool: feet on the ground at ``t_s`` (all of them while standing)."""
        del t_s
        return np.ones(self.robot.n_legs, dtype=bool)

    def references(self, t_s: float) -> list[LegReference]:
        """Every leg's reference at ``t_s``.

        Pose from the desired body pose and the foothold, rate by central difference, and for
        a stance leg the static ground reaction as its measured disturbance.
        """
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

    def _stance_wrenches(self, body: np.ndarray, stance: np.ndarray) -> np.ndarray:
        """Static ground-reaction wrenches ``(n_legs, 6)`` in leg frames, recomputed only when the
        stance set changes or the body reference moves by more than 1 mm / 1 mrad (the statics
        change by far less than the MPC notices in between)."""
        key = (tuple(bool(s) for s in stance), self.footholds.tobytes())
        if (self._wrench_key == key and self._wrench_body is not None
                and np.max(np.abs(body - self._wrench_body)) < 1e-3):
            return self._wrench_cache
        ground = ground_reactions_n(self.robot, body, self.footholds, stance)
        out = np.zeros((self.robot.n_legs, 6))
        for i in np.flatnonzero(stance):
            out[i] = foot_wrench_in_leg_n(self.robot, int(i), body, self.footholds, ground[i])
        self._wrench_key, self._wrench_body, self._wrench_cache = key, body.copy(), out
        return out
