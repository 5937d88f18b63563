"""Statics of the standing robot: the ground reaction each stance foot carries.

The host gives every stance leg's MPC its ground reaction as a measured disturbance in v(k)
(MODEL-NOTES: the paper's model has no external force). PyBullet's per-step contact forces
are impulses that jump from step to step, so the host uses the statics instead: the
least-norm set of ground forces G_k at the stance wheels' contact points that balances the
robot's weight with no net moment about its centre of mass. On a symmetric stance the load
is shared evenly; on a tripod it follows the centre of mass.
"""

from __future__ import annotations

import numpy as np

from legs.config import GRAVITY_MPS2
from legs.rotation import rpy_to_matrix
from robot import host_kernels
from robot.config import RobotConfig


def centre_of_mass_body_m(robot: RobotConfig) -> np.ndarray:
    """Centre of mass ``(3,)`` of body + payload + legs (legs lumped at their hips) in the body frame."""
    top = np.array([0.0, 0.0, 0.5 * robot.body_size_m[2] + robot.payload_height_m])
    legs = robot.n_legs * robot.leg_mass_kg()
    weighted = robot.body_mass_kg * np.zeros(3) + robot.payload_kg * top
    weighted = weighted + robot.leg_mass_kg() * robot.hips_m().sum(axis=0)
    return weighted / (robot.body_mass_kg + robot.payload_kg + legs)


def centre_of_mass_m(robot: RobotConfig, body_pose: np.ndarray) -> np.ndarray:
    """World centre of mass ``(3,)`` of body + payload + legs (legs lumped at their hips)."""
    r_b = rpy_to_matrix(*body_pose[3:])
    return body_pose[:3] + r_b @ centre_of_mass_body_m(robot)


def contact_points_m(robot: RobotConfig, foot_world: np.ndarray) -> np.ndarray:
    """Wheel contact points ``(n, 3)`` under level feet at world poses ``(n, 6)``."""
    pts = np.array(foot_world[:, :3], dtype=float)
    pts[:, 2] -= robot.foot_to_wheel_contact_m()
    return pts


def ground_reactions_n(robot: RobotConfig, body_pose: np.ndarray, foot_world: np.ndarray,
                       stance: np.ndarray) -> np.ndarray:
    """Least-norm ground forces ``(n_legs, 3)`` (N, world) on the stance wheels; zero in swing.

    The robot model's contact points (:func:`contact_points_m`), centre of mass
    (:func:`centre_of_mass_m`) and weight, solved by :func:`least_norm_ground_forces_n`.

    Args:
        robot: the robot model (masses).
        body_pose: body pose ``(6,)`` in the world.
        foot_world: foot (platform) world poses ``(n_legs, 6)``.
        stance: ``(n_legs,)`` bool, True for feet on the ground, or support weights in [0, 1]:
            the forces minimise sum |G_k|^2 / w_k, so a leg's share fades smoothly with its
            weight (load transfer at lift-off and touchdown) and a zero weight carries nothing.
    """
    return least_norm_ground_forces_n(contact_points_m(robot, foot_world), centre_of_mass_m(robot, body_pose),
                                      robot.total_mass_kg() * GRAVITY_MPS2, stance)


def least_norm_ground_forces_n(contacts_m: np.ndarray, com_m: np.ndarray, weight_n: float,
                               support: np.ndarray) -> np.ndarray:
    """Least-norm ground forces ``(n, 3)`` (N, world) that carry a weight with no moment about the COM.

    The forces G_k at the contact points with sum G_k = weight e_z and sum (c_k - com) x G_k = 0
    that minimise sum |G_k|^2 / w_k (statically indeterminate with more than three contacts: on
    a symmetric layout the load is shared evenly; on a tripod it follows the centre of mass).

    Args:
        contacts_m: contact points ``(n, 3)`` in the world (m).
        com_m: centre of mass ``(3,)`` in the world (m).
        weight_n: the weight carried (N).
        support: ``(n,)`` bool or weights w_k in [0, 1]; a zero weight carries nothing.

    Solved by :func:`robot.host_kernels.least_norm_forces` (compiled; LAPACK's ``gelsd`` as
    ``numpy.linalg.lstsq`` uses it, tests/test_statics_kernels.py checks it against the numpy form).
    """
    contacts = np.ascontiguousarray(contacts_m, dtype=float)
    weights = np.ascontiguousarray(support, dtype=float)
    com = np.ascontiguousarray(com_m, dtype=float)
    if contacts.ndim != 2 or contacts.shape[1] != 3 or weights.shape != (contacts.shape[0],) or com.shape != (3,):
        raise ValueError(f"contacts_m must be (n, 3), support (n,) and com_m (3,); got {contacts.shape}, "
                         f"{weights.shape} and {com.shape}")
    out = np.empty((contacts.shape[0], 3))
    host_kernels.least_norm_forces(contacts, com, float(weight_n), weights, out)
    return out


def foot_wrench_in_leg_n(robot: RobotConfig, i: int, body_pose: np.ndarray, foot_world: np.ndarray,
                         force_world_n: np.ndarray) -> np.ndarray:
    """Wrench ``(6,)`` of a ground force on leg i's foot, about the foot centroid, in leg frame."""
    r_n = rpy_to_matrix(*body_pose[3:]) @ robot.hip_rotation(i)
    force = r_n.T @ force_world_n
    arm = r_n.T @ (contact_points_m(robot, foot_world[i:i + 1])[0] - foot_world[i, :3])
    # arm x force written out: np.cross's products and differences, without its axis handling
    # (about 30 us a call on this machine, and a stance change asks for up to six)
    torque = [arm[1] * force[2] - arm[2] * force[1], arm[2] * force[0] - arm[0] * force[2],
              arm[0] * force[1] - arm[1] * force[0]]
    return np.concatenate([force, torque])
