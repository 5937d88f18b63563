"""Transforms between the world, the body and each leg's base frame.

A body pose is ``(6,)`` [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad] of the body frame in the
world (R = Rz Ry Rx). Leg i's base frame sits at ``hip_i`` in the body frame, rotated by
``R_hip_i``; a foot pose in leg frame is the platform pose of :mod:`legs` (``(6,)``).
"""

from __future__ import annotations

import numpy as np

from legs.rotation import matrix_to_rpy, rpy_to_matrix
from robot.config import RobotConfig


def foot_world_from_leg(robot: RobotConfig, i: int, body_pose: np.ndarray, foot_leg: np.ndarray) -> np.ndarray:
    """World pose ``(6,)`` of leg i's foot (platform centroid) given its pose in the leg frame."""
    r_b = rpy_to_matrix(*body_pose[3:])
    r_h = robot.hip_rotation(i)
    r_f = rpy_to_matrix(*foot_leg[3:])
    pos = body_pose[:3] + r_b @ (robot.hips_m()[i] + r_h @ foot_leg[:3])
    return np.concatenate([pos, matrix_to_rpy(r_b @ r_h @ r_f)])


def foot_leg_from_world(robot: RobotConfig, i: int, body_pose: np.ndarray, foot_world: np.ndarray) -> np.ndarray:
    """Pose ``(6,)`` of leg i's foot in its leg frame, for a body pose and a world foot pose."""
    r_b = rpy_to_matrix(*body_pose[3:])
    r_h = robot.hip_rotation(i)
    r_fw = rpy_to_matrix(*foot_world[3:])
    pos = r_h.T @ (r_b.T @ (foot_world[:3] - body_pose[:3]) - robot.hips_m()[i])
    return np.concatenate([pos, matrix_to_rpy(r_h.T @ r_b.T @ r_fw)])


def foot_leg_rate_from_world(robot: RobotConfig, i: int, body_pose: np.ndarray, body_twist: np.ndarray,
                             foot_world: np.ndarray, foot_world_velocity: np.ndarray) -> np.ndarray:
    """Velocity ``(3,)`` of the foot position in leg i's frame (m/s).

    With p_leg = R_h^T R_b^T (p_w - p_b) - R_h^T hip:
    dp_leg/dt = R_h^T R_b^T (v_w - v_b - omega_b x (p_w - p_b)), omega_b in the world frame.
    """
    r_b = rpy_to_matrix(*body_pose[3:])
    r_h = robot.hip_rotation(i)
    rel = foot_world[:3] - body_pose[:3]
    return r_h.T @ r_b.T @ (foot_world_velocity - body_twist[:3] - np.cross(body_twist[3:], rel))
