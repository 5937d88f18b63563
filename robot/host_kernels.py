"""Compiled per-tick maths of the host's walking mode (:mod:`robot.host_walking`) and its statics cache.

Plain scalar code compiled by numba (``cache=True``), IEEE arithmetic (no fastmath): the maths the
host's Python did with numpy per leg, in one call per job so that a 0.5 ms tick pays the call
overhead a few times instead of a few dozen. tests/test_host_kernels.py checks each against the
plain numpy form on seeded random inputs (1e-12 relative).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def all_finite(x: np.ndarray) -> bool:
    """True if no element of ``x`` is NaN or infinite."""
    for v in x.ravel():
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True)
def smoothstep(x: float) -> float:
    """:func:`gait.blends.smoothstep` compiled: ``3x^2 - 2x^3`` of ``x`` clipped to [0, 1]."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@njit(cache=True)
def stance_weights(t_s: float, in_swing: np.ndarray, lift_off_time_s: np.ndarray, touchdown_time_s: np.ndarray,
                   load_transfer_s: float, out: np.ndarray) -> None:
    """Support weights ``(n,)`` in [0, 1] at ``t_s`` (``WalkingMode.stance_mask``).

    1 in stance; a swing leg keeps a fading share for ``load_transfer_s`` after lift-off and
    takes a growing share for ``load_transfer_s`` before touchdown (smoothsteps), else 0.
    """
    tr = load_transfer_s
    for i in range(in_swing.shape[0]):
        if not in_swing[i]:
            out[i] = 1.0
            continue
        w = 0.0
        since = t_s - lift_off_time_s[i]
        until = touchdown_time_s[i] - t_s
        if since < tr:
            w = max(w, smoothstep(1.0 - since / tr))
        if until < tr:
            w = max(w, smoothstep(1.0 - until / tr))
        out[i] = w


@njit(cache=True)
def feet_in_world(body: np.ndarray, hips_m: np.ndarray, hip_rotations: np.ndarray, feet_leg_m: np.ndarray,
                  out: np.ndarray) -> None:
    """World positions of the feet into ``out[:, :3]`` ``(n, 6)``: body ``(6,)`` + R_body (hip + R_hip foot).

    ``hips_m`` ``(n, 3)`` and ``hip_rotations`` ``(n, 3, 3)`` from the robot model, ``feet_leg_m``
    ``(n, 3)`` the feet in their leg frames; R_body = Rz(yaw) Ry(pitch) Rx(roll)
    (:func:`legs.rotation.rpy_to_matrix`). ``out[:, 3:]`` is left alone.
    """
    cr, sr = math.cos(body[3]), math.sin(body[3])
    cp, sp = math.cos(body[4]), math.sin(body[4])
    cy, sy = math.cos(body[5]), math.sin(body[5])
    r = np.empty((3, 3))
    r[0, 0], r[0, 1], r[0, 2] = cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy
    r[1, 0], r[1, 1], r[1, 2] = cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy
    r[2, 0], r[2, 1], r[2, 2] = -sp, sr * cp, cr * cp
    q = np.empty(3)
    for i in range(hips_m.shape[0]):
        for a in range(3):
            q[a] = hips_m[i, a] + (hip_rotations[i, a, 0] * feet_leg_m[i, 0] + hip_rotations[i, a, 1] * feet_leg_m[i, 1]
                                   + hip_rotations[i, a, 2] * feet_leg_m[i, 2])
        for a in range(3):
            out[i, a] = body[a] + (r[a, 0] * q[0] + r[a, 1] * q[1] + r[a, 2] * q[2])


@njit(cache=True)
def foot_yaw(t_s: float, t_prev_s: float, body_yaw_rad: float, stance: np.ndarray, lift_off_time_s: np.ndarray,
             touchdown_time_s: np.ndarray, load_transfer_s: float, yaw_rad: np.ndarray, rate_radps: np.ndarray,
             touchdown_heading_rad: np.ndarray, lift_off_yaw_rad: np.ndarray, in_air: np.ndarray) -> None:
    """Foot yaw references of this tick in place (``WalkingMode._update_yaw``).

    A foot with support weight > 0 keeps the world heading it landed with (its leg-frame yaw is
    that heading minus the body's yaw); a foot in the air turns back to 0 by a smoothstep over
    its time in the air (from the end of its lift-off load transfer to the start of its
    touchdown transfer). The rate is the change since ``t_prev_s`` over the time step (0 when
    there is no finite positive step).
    """
    tr = load_transfer_s
    dt = t_s - t_prev_s
    have_rate = math.isfinite(dt) and dt > 0
    for i in range(stance.shape[0]):
        prev = yaw_rad[i]
        if stance[i] > 0.0:
            if in_air[i]:
                touchdown_heading_rad[i] = body_yaw_rad + prev      # touchdown: keep the heading it lands with
                in_air[i] = False
            y = touchdown_heading_rad[i] - body_yaw_rad
        else:
            if not in_air[i]:
                lift_off_yaw_rad[i] = prev
                in_air[i] = True
            t0 = lift_off_time_s[i] + tr
            span = touchdown_time_s[i] - tr - t0
            x = (t_s - t0) / span if span > 0 else 1.0
            y = lift_off_yaw_rad[i] * (1.0 - smoothstep(x))
        rate_radps[i] = (y - prev) / dt if have_rate else 0.0
        yaw_rad[i] = y


@njit(cache=True)
def leg_references(feet_m: np.ndarray, feet_mps: np.ndarray, yaw_rad: np.ndarray, yaw_rate_radps: np.ndarray,
                   pose: np.ndarray, rate: np.ndarray) -> None:
    """Every leg's reference pose and rate ``(n, 6)``: the foot position and velocity, level, with its yaw."""
    for i in range(feet_m.shape[0]):
        for a in range(3):
            pose[i, a] = feet_m[i, a]
            rate[i, a] = feet_mps[i, a]
        pose[i, 3] = pose[i, 4] = rate[i, 3] = rate[i, 4] = 0.0
        pose[i, 5] = yaw_rad[i]
        rate[i, 5] = yaw_rate_radps[i]


@njit(cache=True)
def statics_unchanged(stance: np.ndarray, stance_prev: np.ndarray, body: np.ndarray, body_prev: np.ndarray,
                      feet: np.ndarray, feet_prev: np.ndarray, tol: float) -> bool:
    """True if the stance weights are equal and body and feet moved by less than ``tol`` on every coordinate."""
    for i in range(stance.shape[0]):
        if stance[i] != stance_prev[i]:
            return False
    for i in range(body.shape[0]):
        if not abs(body[i] - body_prev[i]) < tol:
            return False
    f, fp = feet.ravel(), feet_prev.ravel()
    for i in range(f.shape[0]):
        if not abs(f[i] - fp[i]) < tol:
            return False
    return True
