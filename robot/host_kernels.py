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

from legs.kernels import rpy_to_matrix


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


@njit(cache=True)
def least_norm_forces(contacts_m: np.ndarray, com_m: np.ndarray, weight_n: float, support: np.ndarray,
                      out: np.ndarray) -> None:
    """:func:`robot.statics.least_norm_ground_forces_n` compiled, into ``out`` ``(n, 3)`` (N, world).

    The same least-squares problem as the numpy form, solved by the same LAPACK routine
    (``gelsd``, numpy's rcond ``eps * max(rows, columns)``): the forces G_k at the contacts with
    weights w_k > 0 that carry ``weight_n`` along +z with no moment about ``com_m`` and minimise
    sum |G_k|^2 / w_k (G = D H, min |H|^2 with D = diag(sqrt(w_k))); zero where w_k <= 0.
    """
    n = contacts_m.shape[0]
    m = 0
    for k in range(n):
        if support[k] > 0:
            m += 1
    for k in range(n):
        for a in range(3):
            out[k, a] = 0.0
    if m == 0:
        return
    a = np.zeros((6, 3 * m))
    scale = np.empty(3 * m)
    j = 0
    for k in range(n):
        if not support[k] > 0:
            continue
        s = math.sqrt(support[k])
        rx, ry, rz = contacts_m[k, 0] - com_m[0], contacts_m[k, 1] - com_m[1], contacts_m[k, 2] - com_m[2]
        c = 3 * j
        # [I; skew(c_k - com)] for this contact, each column scaled by sqrt(w_k)
        a[0, c] = s
        a[1, c + 1] = s
        a[2, c + 2] = s
        a[3, c + 1], a[3, c + 2] = -rz * s, ry * s
        a[4, c], a[4, c + 2] = rz * s, -rx * s
        a[5, c], a[5, c + 1] = -ry * s, rx * s
        scale[c] = scale[c + 1] = scale[c + 2] = s
        j += 1
    b = np.zeros(6)
    b[2] = weight_n
    sol, _, _, _ = np.linalg.lstsq(a, b, np.finfo(np.float64).eps * max(6, 3 * m))
    j = 0
    for k in range(n):
        if not support[k] > 0:
            continue
        for q in range(3):
            out[k, q] = scale[3 * j + q] * sol[3 * j + q]
        j += 1


@njit(cache=True)
def stance_wrenches(body: np.ndarray, feet: np.ndarray, support: np.ndarray, hip_rotations: np.ndarray,
                    com_body_m: np.ndarray, wheel_drop_m: float, weight_n: float, ground: np.ndarray,
                    wrenches: np.ndarray) -> None:
    """Every stance leg's static ground-reaction wrench in its leg frame (``StanceStatics.wrenches``).

    The robot's centre of mass (``com_body_m`` ``(3,)`` in the body frame) and the wheel contacts
    ``wheel_drop_m`` below the feet ``(n, 6)`` (world; positions used), the least-norm ground
    forces of :func:`least_norm_forces` for the support weights ``(n,)`` into ``ground``
    ``(n, 3)``, and per leg with weight > 0 the wrench of its force about the foot centroid in
    the leg frame (:func:`robot.statics.foot_wrench_in_leg_n`) into ``wrenches`` ``(n, 6)``
    (zeros elsewhere).
    """
    n = feet.shape[0]
    r_b = np.empty((3, 3))
    rpy_to_matrix(body[3], body[4], body[5], r_b)
    com = np.empty(3)
    for a in range(3):
        com[a] = body[a] + (r_b[a, 0] * com_body_m[0] + r_b[a, 1] * com_body_m[1] + r_b[a, 2] * com_body_m[2])
    contacts = np.empty((n, 3))
    for k in range(n):
        contacts[k, 0], contacts[k, 1] = feet[k, 0], feet[k, 1]
        contacts[k, 2] = feet[k, 2] - wheel_drop_m
    least_norm_forces(contacts, com, weight_n, support, ground)
    r_n = np.empty((3, 3))
    arm_w = np.empty(3)
    for i in range(n):
        for q in range(6):
            wrenches[i, q] = 0.0
        if not support[i] > 0:
            continue
        for a in range(3):
            for c in range(3):
                r_n[a, c] = (r_b[a, 0] * hip_rotations[i, 0, c] + r_b[a, 1] * hip_rotations[i, 1, c]
                             + r_b[a, 2] * hip_rotations[i, 2, c])
        for a in range(3):
            arm_w[a] = contacts[i, a] - feet[i, a]
        f0 = r_n[0, 0] * ground[i, 0] + r_n[1, 0] * ground[i, 1] + r_n[2, 0] * ground[i, 2]
        f1 = r_n[0, 1] * ground[i, 0] + r_n[1, 1] * ground[i, 1] + r_n[2, 1] * ground[i, 2]
        f2 = r_n[0, 2] * ground[i, 0] + r_n[1, 2] * ground[i, 1] + r_n[2, 2] * ground[i, 2]
        a0 = r_n[0, 0] * arm_w[0] + r_n[1, 0] * arm_w[1] + r_n[2, 0] * arm_w[2]
        a1 = r_n[0, 1] * arm_w[0] + r_n[1, 1] * arm_w[1] + r_n[2, 1] * arm_w[2]
        a2 = r_n[0, 2] * arm_w[0] + r_n[1, 2] * arm_w[1] + r_n[2, 2] * arm_w[2]
        wrenches[i, 0], wrenches[i, 1], wrenches[i, 2] = f0, f1, f2
        wrenches[i, 3] = a1 * f2 - a2 * f1
        wrenches[i, 4] = a2 * f0 - a0 * f2
        wrenches[i, 5] = a0 * f1 - a1 * f0


def warm_up(n: int = 6) -> None:
    """Load (or compile) the host's kernels for the argument types its ticks pass (see :func:`gait.kernels.warm_up`).

    Throwaway arrays for ``n`` legs; nothing outside them is read or changed.
    """
    f1, b1 = np.zeros(n), np.zeros(n, dtype=bool)
    f6, p6 = np.zeros(6), np.zeros((n, 6))
    rots = np.zeros((n, 3, 3))
    for i in range(n):
        rots[i] = np.eye(3)
    all_finite(f6)
    stance_weights(0.0, b1, f1, f1, 0.1, f1.copy())
    hips = np.zeros((n, 3))
    hips.flags.writeable = False                       # the robot model's hips are read-only
    feet_in_world(f6, hips, rots, np.zeros((n, 3)), p6.copy())
    foot_yaw(0.0, -math.inf, 0.0, np.ones(n), f1, f1, 0.1, f1.copy(), f1.copy(), f1.copy(), f1.copy(), b1.copy())
    leg_references(np.zeros((n, 3)), np.zeros((n, 3)), f1, f1, p6.copy(), p6.copy())
    statics_unchanged(f1, f1, f6, f6, p6, p6, 1e-3)
    feet = np.zeros((n, 6))
    feet[:, 0] = np.cos(np.arange(n))
    feet[:, 1] = np.sin(np.arange(n))
    stance_wrenches(f6, feet, np.ones(n), rots, np.zeros(3), 0.3, 1000.0, np.zeros((n, 3)), p6.copy())
    least_norm_forces(np.ascontiguousarray(feet[:, :3]), np.zeros(3), 1000.0, np.ones(n), np.zeros((n, 3)))
