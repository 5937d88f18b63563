"""Standing: every foot on its foothold, the body blended between postures through the legs.

In stance a foot is fixed in the world, so the leg reference is the foot's pose in the leg
frame that the *desired* body pose implies: driving every stance leg there moves the body to
its desired pose (posture control through the legs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from legs.interfaces import LegReference
from robot.config import RobotConfig
from robot.frames import foot_leg_from_world
from robot.host_common import StanceStatics, central_rate
from robot.host_config import HostConfig
from robot.posture import PostureMove


@dataclass
class StandingState:
    """Where the robot stands."""

    posture: PostureMove
    """The body's posture blend (a hold once it has ended)."""
    footholds: np.ndarray
    """Every foot's pose in the world ``(n_legs, 6)``."""
    body_pose: np.ndarray
    """The body pose the robot last stood at ``(6,)`` (reset, or the end of a walk or a drive)."""
    stand_z_m: float
    """Body height at the reset: relative posture commands are relative to it (m)."""


class StandingMode:
    """The standing mode: posture commands and every leg's reference from its foothold."""

    def __init__(self, robot: RobotConfig, config: HostConfig) -> None:
        self.robot = robot
        self.config = config
        zero = np.zeros(6)
        self.state = StandingState(PostureMove(0.0, config.hold_move_s, zero, zero),
                                   np.zeros((robot.n_legs, 6)), zero.copy(), 0.0)
        self._ones = np.ones(robot.n_legs)
        self._still: tuple[bytes, np.ndarray] | None = None
        """The leg poses ``(n_legs, 6)`` of a still body, with the body pose and footholds they are for."""

    def reset(self, t_s: float, body_pose: np.ndarray, foot_world: np.ndarray) -> None:
        """Stand at ``body_pose`` ``(6,)`` with feet at ``foot_world`` ``(n_legs, 6)``."""
        self.state.stand_z_m = float(body_pose[2])
        self.stand_on(t_s, np.array(body_pose, dtype=float), np.array(foot_world, dtype=float))

    def stand_on(self, t_s: float, body_pose: np.ndarray, footholds: np.ndarray) -> None:
        """Stand still at ``body_pose`` ``(6,)`` on ``footholds`` ``(n_legs, 6)`` from ``t_s``."""
        self.state.footholds = footholds
        self.state.body_pose = body_pose.copy()
        self.hold(t_s, body_pose)

    def hold(self, t_s: float, pose: np.ndarray) -> None:
        """Hold the body at ``pose`` ``(6,)`` from ``t_s``."""
        self.state.posture = PostureMove(t_s, self.config.hold_move_s, pose.copy(), pose.copy())

    def command_posture(self, t_s: float, target_body_pose: np.ndarray, duration_s: float) -> None:
        """Blend the body to ``target_body_pose`` ``(6,)`` over ``duration_s``."""
        start, _ = self.body_reference(t_s)
        self.state.posture = PostureMove(t_s, duration_s, start, np.asarray(target_body_pose, dtype=float))

    def command_relative(self, t_s: float, dz_m: float, roll_rad: float, pitch_rad: float,
                         duration_s: float) -> None:
        """Blend the body to the standing height + ``dz_m`` with the given roll and pitch."""
        target, _ = self.body_reference(t_s)
        target = target.copy()
        target[2] = self.state.stand_z_m + dz_m
        target[3], target[4] = roll_rad, pitch_rad
        self.command_posture(t_s, target, duration_s)

    def body_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired body pose ``(6,)`` and rate ``(6,)`` at ``t_s``."""
        return self.state.posture.at(t_s)

    def leg_pose(self, t_s: float, i: int) -> np.ndarray:
        """Leg i's foot pose ``(6,)`` in its leg frame at ``t_s`` (its fixed foothold)."""
        body, _ = self.body_reference(t_s)
        return foot_leg_from_world(self.robot, i, body, self.state.footholds[i])

    def references(self, t_s: float, statics: StanceStatics) -> list[LegReference]:
        """Every leg's reference at ``t_s``.

        Pose from the body reference and the foothold, rate by central difference, the static
        ground reaction as its measured disturbance.
        """
        n = self.robot.n_legs
        body, body_rate = self.body_reference(t_s)
        footholds = self.state.footholds
        wrenches = statics.wrenches(body, self._ones, footholds)
        if body_rate.any():                       # the body moves (a rate is nonzero, or NaN)
            refs = []
            for i in range(n):
                pose = self.leg_pose(t_s, i)
                rate = central_rate(lambda t, i=i: self.leg_pose(t, i), t_s)
                refs.append(LegReference(pose, rate, external_wrench_n=wrenches[i]))
            return refs
        # body still and feet on their footholds: the references are constant, computed once
        # for this body pose and these footholds
        key = body.tobytes() + footholds.tobytes()
        memo = self._still
        if memo is None or memo[0] != key:
            poses = np.array([foot_leg_from_world(self.robot, i, body, footholds[i]) for i in range(n)])
            memo = self._still = (key, poses)
        poses = memo[1].copy()
        rates = np.zeros((n, 6))
        return [LegReference(p, r, None, w) for p, r, w in zip(poses, rates, wrenches, strict=True)]
