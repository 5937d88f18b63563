"""Rotations: R = Rz(yaw) Ry(pitch) Rx(roll), skew matrices and the SO(3) exponential.

Conventions (docs/conventions.md): a pose is ``(6,)`` = ``[x_m, y_m, z_m, roll_rad,
pitch_rad, yaw_rad]``; angular velocities are expressed in the inertial frame N.
"""

from __future__ import annotations

import math

import numpy as np


def rpy_to_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` R = Rz(yaw) Ry(pitch) Rx(roll) (the paper's R)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
            [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def matrix_to_rpy(rot: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_to_matrix`: ``(3,)`` [roll, pitch, yaw] in rad, pitch in (-pi/2, pi/2)."""
    pitch = math.asin(max(-1.0, min(1.0, -rot[2, 0])))
    roll = math.atan2(rot[2, 1], rot[2, 2])
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    return np.array([roll, pitch, yaw])


def skew(v: np.ndarray) -> np.ndarray:
    """Skew matrix ``(3, 3)`` with ``skew(a) @ b == cross(a, b)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def exp_so3(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation matrix ``(3, 3)`` of the rotation vector ``phi`` (rad)."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    t2 = x * x + y * y + z * z
    if t2 < 1e-12:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0          # Taylor: sin t / t, (1 - cos t) / t^2
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    # R = I + a K + b K^2 with K = skew(phi); K^2 = phi phi^T - t2 I
    return np.array(
        [
            [1.0 + b * (x * x - t2), b * x * y - a * z, b * x * z + a * y],
            [b * x * y + a * z, 1.0 + b * (y * y - t2), b * y * z - a * x],
            [b * x * z - a * y, b * y * z + a * x, 1.0 + b * (z * z - t2)],
        ]
    )


def rpy_rate_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Matrix E ``(3, 3)`` with omega_N = E @ [roll_rate, pitch_rate, yaw_rate] for R = Rz Ry Rx."""
    del roll_rad
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    # omega = Rz Ry e_x droll + Rz e_y dpitch + e_z dyaw
    return np.array([[cp * cy, -sy, 0.0], [cp * sy, cy, 0.0], [-sp, 0.0, 1.0]])


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of two ``(n, 3)`` arrays (numpy's ``cross`` is slow for small n)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def cross_rows_t(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of two ``(n, 3)`` arrays, returned transposed ``(3, n)``."""
    at, bt = a.T, b.T
    return np.array([at[1] * bt[2] - at[2] * bt[1], at[2] * bt[0] - at[0] * bt[2], at[0] * bt[1] - at[1] * bt[0]])
