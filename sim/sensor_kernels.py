"""Compiled frame maths of the PyBullet robot's state and its legs' readings (``PyBulletRobot.read``).

:func:`quaternion_matrices` turns the raw base states of the body and the feet (one row each,
:data:`STATE_WIDTH` columns) into their rotations with Bullet's own formula (bit-identical to
``getMatrixFromQuaternion``, tested). :func:`leg_frame_states` turns the world-frame states
PyBullet reports (body, feet) into every leg's ground truth in its own leg frame, in one call
instead of a dozen small numpy operations per tick. :func:`copy_finite` is ``apply``'s check and
copy of the thrusts in one call (NaN and inf refused before anything is copied). IEEE arithmetic, no fastmath;
tests/test_sensor_kernels.py checks it against the numpy form it replaced on seeded random
states (1e-12 relative).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

STATE_WIDTH = 13
"""Columns of a raw base state row: position (3), quaternion [x, y, z, w] (4), velocity (3), omega (3)."""


@njit(cache=True)
def quaternion_matrix(q: np.ndarray, out: np.ndarray) -> None:
    """Rotation matrix ``(3, 3)`` of the quaternion ``q`` = [x, y, z, w] into ``out``.

    Bullet's btMatrix3x3::setRotation operation for operation: the same bits as PyBullet's
    ``getMatrixFromQuaternion`` (tests/test_lumped_world.py).
    """
    x, y, z, w = q[0], q[1], q[2], q[3]
    s = 2.0 / (x * x + y * y + z * z + w * w)
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    out[0, 0] = 1.0 - (yy + zz)
    out[0, 1] = xy - wz
    out[0, 2] = xz + wy
    out[1, 0] = xy + wz
    out[1, 1] = 1.0 - (xx + zz)
    out[1, 2] = yz - wx
    out[2, 0] = xz - wy
    out[2, 1] = yz + wx
    out[2, 2] = 1.0 - (xx + yy)


@njit(cache=True)
def quaternion_matrices(states: np.ndarray, out: np.ndarray) -> None:
    """The rotation ``(3, 3)`` of every row's quaternion (columns 3:7) of ``states`` into ``out`` ``(rows, 3, 3)``."""
    for j in range(states.shape[0]):
        quaternion_matrix(states[j, 3:7], out[j])



@njit(cache=True)
def leg_frame_states(p_b: np.ndarray, r_b: np.ndarray, v_b: np.ndarray, w_b: np.ndarray, p_f: np.ndarray,
                     r_f: np.ndarray, v_f: np.ndarray, w_f: np.ndarray, hip_rot: np.ndarray, hip_in_leg: np.ndarray,
                     out: np.ndarray) -> None:
    """Every foot's pose and twist in its leg frame N_k into ``out`` ``(n_legs, 12)``.

    Inputs in the world: body position ``(3,)``, rotation ``(3, 3)``, velocity and omega ``(3,)``;
    feet positions ``(n, 3)``, rotations ``(n, 3, 3)``, velocities and omegas ``(n, 3)``; the hips'
    rotations ``(n, 3, 3)`` (N_k -> body) and positions in their own frames ``hip_in_leg`` ``(n, 3)``.
    With R_nt = (R_b R_hip)^T (world -> N_k), rel = p_f - p_b:
    out[:, 0:3] = R_nt rel - hip_in_leg; out[:, 3:6] = rpy of R_nt R_f (roll = atan2(r21, r22),
    pitch = asin(clip(-r20)), yaw = atan2(r10, r00)); out[:, 6:9] = R_nt (v_f - v_b - w_b x rel);
    out[:, 9:12] = R_nt (w_f - w_b).
    """
    n = p_f.shape[0]
    rn = np.empty((3, 3))
    rel = np.empty(3)
    vr = np.empty(3)
    for k in range(n):
        # R_nt[i, j] = (R_b R_hip)[j, i]
        for i in range(3):
            for j in range(3):
                rn[i, j] = r_b[j, 0] * hip_rot[k, 0, i] + r_b[j, 1] * hip_rot[k, 1, i] + r_b[j, 2] * hip_rot[k, 2, i]
        for c in range(3):
            rel[c] = p_f[k, c] - p_b[c]
        vr[0] = v_f[k, 0] - v_b[0] - (w_b[1] * rel[2] - w_b[2] * rel[1])
        vr[1] = v_f[k, 1] - v_b[1] - (w_b[2] * rel[0] - w_b[0] * rel[2])
        vr[2] = v_f[k, 2] - v_b[2] - (w_b[0] * rel[1] - w_b[1] * rel[0])
        for i in range(3):
            out[k, i] = rn[i, 0] * rel[0] + rn[i, 1] * rel[1] + rn[i, 2] * rel[2] - hip_in_leg[k, i]
            out[k, 6 + i] = rn[i, 0] * vr[0] + rn[i, 1] * vr[1] + rn[i, 2] * vr[2]
            out[k, 9 + i] = (rn[i, 0] * (w_f[k, 0] - w_b[0]) + rn[i, 1] * (w_f[k, 1] - w_b[1])
                             + rn[i, 2] * (w_f[k, 2] - w_b[2]))
        # the three entries of R_nt R_f the angles need
        r00 = rn[0, 0] * r_f[k, 0, 0] + rn[0, 1] * r_f[k, 1, 0] + rn[0, 2] * r_f[k, 2, 0]
        r10 = rn[1, 0] * r_f[k, 0, 0] + rn[1, 1] * r_f[k, 1, 0] + rn[1, 2] * r_f[k, 2, 0]
        r20 = rn[2, 0] * r_f[k, 0, 0] + rn[2, 1] * r_f[k, 1, 0] + rn[2, 2] * r_f[k, 2, 0]
        r21 = rn[2, 0] * r_f[k, 0, 1] + rn[2, 1] * r_f[k, 1, 1] + rn[2, 2] * r_f[k, 2, 1]
        r22 = rn[2, 0] * r_f[k, 0, 2] + rn[2, 1] * r_f[k, 1, 2] + rn[2, 2] * r_f[k, 2, 2]
        out[k, 3] = math.atan2(r21, r22)
        out[k, 4] = math.asin(min(max(-r20, -1.0), 1.0))
        out[k, 5] = math.atan2(r10, r00)


@njit(cache=True)
def copy_finite(src: np.ndarray, dst: np.ndarray) -> int:
    """Copy ``src`` ``(n, m)`` into ``dst`` (the same shape) when every entry is finite.

    Returns -1 when copied; else the flat index (row-major) of the first NaN or inf, and ``dst``
    is left as it was (``PyBulletRobot.apply``: one call for the check and the copy).
    """
    n, m = src.shape
    for i in range(n):
        for j in range(m):
            if not math.isfinite(src[i, j]):
                return i * m + j
    for i in range(n):
        for j in range(m):
            dst[i, j] = src[i, j]
    return -1
