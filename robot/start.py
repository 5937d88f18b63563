"""Where a run starts: the robot standing, and what host, legs and plant need to know of it.

:func:`standing_start` is computed once per run from the plant's reading after its reset
(ground truth of the feet and the body): the host resets on the body pose and the feet in the
world, every leg controller is seeded with the thrust that carries its share of the weight,
and a lockstep plant holds that thrust until a leg's first command arrives.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from legs.config import GRAVITY_MPS2
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics
from robot.config import RobotConfig
from robot.controller import supported_mass_kg
from robot.frames import foot_world_from_leg


@dataclass(frozen=True)
class StandingStart:
    """The robot at the start of a run.

    Attributes:
        body_pose: body pose ``(6,)`` in the world.
        foot_world: every foot's pose ``(n_legs, 6)`` in the world.
        stance_thrust_n: thrusts ``(n_legs, n_actuators)`` (N) that carry an equal share of the
            supported weight per leg.
    """

    body_pose: np.ndarray
    foot_world: np.ndarray
    stance_thrust_n: np.ndarray


def stance_thrusts_n(robot: RobotConfig, foot_poses_leg: np.ndarray) -> np.ndarray:
    """Thrusts ``(n_legs, n_actuators)`` (N) that carry an equal share of the supported weight per leg.

    The ground pushes every foot up by its share; the leg pushes the foot down with the same
    force: the actuator wrench on the foot is ``[0, 0, -share, 0, 0, 0]`` in the (level) leg frame.

    Args:
        robot: the robot model.
        foot_poses_leg: every foot's platform pose ``(n_legs, 6)`` in its leg frame.
    """
    n = robot.n_legs
    share = supported_mass_kg(robot) * GRAVITY_MPS2 / n
    kin = Kinematics(robot.leg)
    wrench = np.array([0.0, 0.0, -share, 0.0, 0.0, 0.0])
    out = np.empty((n, robot.leg.n_actuators))
    for i in range(n):
        out[i] = np.linalg.solve(kin.jacobian(kin.inverse(foot_poses_leg[i])), wrench)
    return out


def standing_start(robot: RobotConfig, body_pose: np.ndarray, sensors: Sequence[LegSensors]) -> StandingStart:
    """The start of a run from the body pose and every leg's reading (with ground truth) after a reset.

    Raises:
        ValueError: a reading has no ground-truth pose (a plant that cannot tell where its feet are).
    """
    poses = []
    for i, s in enumerate(sensors):
        if s.true_pose is None:
            raise ValueError(f"leg {i}: the plant's reading has no true_pose; a standing start needs the feet's poses")
        poses.append(np.asarray(s.true_pose, dtype=float))
    feet_leg = np.array(poses)
    body = np.asarray(body_pose, dtype=float)
    feet = np.array([foot_world_from_leg(robot, i, body, feet_leg[i]) for i in range(robot.n_legs)])
    return StandingStart(body, feet, stance_thrusts_n(robot, feet_leg))
