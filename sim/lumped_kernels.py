"""Compiled geometry of the lumped legs (:class:`sim.lumped_robot.LumpedRobot`): one kernel per physics state.

In the ``lumped`` physics profile each leg's six actuators are force elements between the
body joint a_i and the platform joint b_i. :func:`lumped_legs` turns the raw states PyBullet
reports for the body and the feet (position, quaternion, linear and angular velocity, all in
the world) into everything the world needs at that state, in one call:

* the rotations of the body and the feet (from the quaternions, Bullet's formula);
* every actuator's length l_i = |b_w - a_w| and rate ldot_i = n_i . (v_b_i - v_a_i), with
  a_w = p_b + R_b a_i (a_i: hip_k + R_hip_k a_i of the leg, in the body's frame), b_w = p_f +
  R_f b_i, n_i = (b_w - a_w) / l_i and v_x the velocity of the point on its rigid body;
* the actuator friction (the law of :func:`sim.bullet_common.actuator_friction_n`, on ldot
  and the thrust) when asked;
* the force elements' wrench sums: per foot F = sum (f_i + fr_i) n_i at its centre of mass and
  the torque sum (R_f b_i) x (f_i + fr_i) n_i about it; on the body the opposite forces at the
  a_i, summed to one force and one torque about the body's centre of mass; with the friction,
  unless told not to (``wrenches=False``: the state a control period ends on, which is read and
  measured; the next period's first sub-step works out its wrenches for the thrusts it applies);
* every foot's pose and twist in its leg frame (:func:`sim.sensor_kernels.leg_frame_states`),
  unless told not to (``frames=False``: the world's physics sub-steps, which need the wrenches
  only; the readings come from the state a control period ends on).

:func:`lumped_step` is the world's one call per physics state: :func:`lumped_legs` on two flat
buffers (the constants and the outputs, laid out by :func:`const_offsets` and
:func:`out_offsets`), so that a dispatch passes four arrays instead of sixteen, plus what
the world does with the outputs next: per base (body first) the wrench and the point
``applyExternalForce`` takes (its centre of mass) in one ``(1 + n, 3, 3)`` block, and the
body's pose [position; roll, pitch, yaw] and twist [v; omega] (the formulas of
:func:`legs.rotation.matrix_to_rpy`).

IEEE arithmetic, no fastmath; tests/test_lumped_world.py checks it against a plain numpy
form of the same maths on seeded random states (1e-12 relative).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.sensor_kernels import STATE_WIDTH, leg_frame_states, quaternion_matrix


@njit(cache=True)
def lumped_legs(states: np.ndarray, a_body: np.ndarray, b_plat: np.ndarray, hip_rot: np.ndarray,
                hip_in_leg: np.ndarray, thrust: np.ndarray, friction: bool, friction_law: np.ndarray,
                slope_dt: np.ndarray, rot: np.ndarray, lengths: np.ndarray, rates: np.ndarray,
                friction_n: np.ndarray, wrench_feet: np.ndarray, wrench_body: np.ndarray,
                leg_frames: np.ndarray, frames: bool = True, wrenches: bool = True) -> None:
    """Every output of the module docstring at one physics state.

    Args:
        states: raw states ``(1 + n, STATE_WIDTH)``: row 0 the body, row 1 + k foot k.
        a_body: body joints ``(n, 6, 3)`` in the body's frame, about its centre of mass (m).
        b_plat: platform joints ``(6, 3)`` in the platform frame, about its centre of mass (m).
        hip_rot: the hips' rotations ``(n, 3, 3)`` (N_k -> body).
        hip_in_leg: R_hip^T hip ``(n, 3)`` (m).
        thrust: thrusts ``(n, 6)`` (N, positive extends: pushes the platform away from the body).
        friction: apply the friction law (else ``friction_n`` is 0).
        friction_law: [mu_static, mu_dynamic, preload (N), v_min (m/s), v_stribeck (m/s)] ``(5,)``.
        slope_dt: per leg, the sub-step time times the lightest mode's inverse mass ``(n,)`` (s/kg).
        rot: out, rotations ``(1 + n, 3, 3)`` (row 0 the body).
        lengths: out, actuator lengths ``(n, 6)`` (m).
        rates: out, actuator rates ``(n, 6)`` (m/s).
        friction_n: out, friction ``(n, 6)`` (N).
        wrench_feet: out, per foot [force (N); torque about its centre of mass (N m)] ``(n, 6)``, world.
        wrench_body: out, on the body [force; torque about its centre of mass] ``(6,)``, world.
        leg_frames: out, every foot's pose and twist in its leg frame ``(n, 12)``.
        frames: compute ``leg_frames`` (else left as they are: a physics sub-step needs the
            wrenches only, the readings are taken once per control period).
        wrenches: compute ``friction_n``, ``wrench_feet`` and ``wrench_body`` (else left as they
            are: a measured state is read, not pushed on; the wrenches at it are those of the
            thrusts the next control period applies, worked out by its first sub-step).
    """
    n = a_body.shape[0]
    m = a_body.shape[1]
    for j in range(n + 1):
        quaternion_matrix(states[j, 3:7], rot[j])
    mu_s, mu_d, preload, v_min, v_s = (friction_law[0], friction_law[1], friction_law[2], friction_law[3],
                                       friction_law[4])
    if wrenches:
        for c in range(6):
            wrench_body[c] = 0.0
    pb0, pb1, pb2 = states[0, 0], states[0, 1], states[0, 2]
    vb0, vb1, vb2 = states[0, 7], states[0, 8], states[0, 9]
    wb0, wb1, wb2 = states[0, 10], states[0, 11], states[0, 12]
    r00, r01, r02 = rot[0, 0, 0], rot[0, 0, 1], rot[0, 0, 2]
    r10, r11, r12 = rot[0, 1, 0], rot[0, 1, 1], rot[0, 1, 2]
    r20, r21, r22 = rot[0, 2, 0], rot[0, 2, 1], rot[0, 2, 2]
    for k in range(n):
        f = 1 + k
        q00, q01, q02 = rot[f, 0, 0], rot[f, 0, 1], rot[f, 0, 2]
        q10, q11, q12 = rot[f, 1, 0], rot[f, 1, 1], rot[f, 1, 2]
        q20, q21, q22 = rot[f, 2, 0], rot[f, 2, 1], rot[f, 2, 2]
        pf0, pf1, pf2 = states[f, 0], states[f, 1], states[f, 2]
        vf0, vf1, vf2 = states[f, 7], states[f, 8], states[f, 9]
        wf0, wf1, wf2 = states[f, 10], states[f, 11], states[f, 12]
        sl = slope_dt[k]
        F0 = 0.0
        F1 = 0.0
        F2 = 0.0
        T0 = 0.0
        T1 = 0.0
        T2 = 0.0
        for i in range(m):
            a0, a1, a2 = a_body[k, i, 0], a_body[k, i, 1], a_body[k, i, 2]
            b0, b1, b2 = b_plat[i, 0], b_plat[i, 1], b_plat[i, 2]
            ra0 = r00 * a0 + r01 * a1 + r02 * a2
            ra1 = r10 * a0 + r11 * a1 + r12 * a2
            ra2 = r20 * a0 + r21 * a1 + r22 * a2
            rb0 = q00 * b0 + q01 * b1 + q02 * b2
            rb1 = q10 * b0 + q11 * b1 + q12 * b2
            rb2 = q20 * b0 + q21 * b1 + q22 * b2
            d0 = pf0 + rb0 - pb0 - ra0
            d1 = pf1 + rb1 - pb1 - ra1
            d2 = pf2 + rb2 - pb2 - ra2
            length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            n0, n1, n2 = d0 / length, d1 / length, d2 / length
            # velocities of b_i on the foot and of a_i on the body: v + omega x r
            dv0 = (vf0 + wf1 * rb2 - wf2 * rb1) - (vb0 + wb1 * ra2 - wb2 * ra1)
            dv1 = (vf1 + wf2 * rb0 - wf0 * rb2) - (vb1 + wb2 * ra0 - wb0 * ra2)
            dv2 = (vf2 + wf0 * rb1 - wf1 * rb0) - (vb2 + wb0 * ra1 - wb1 * ra0)
            rate = n0 * dv0 + n1 * dv1 + n2 * dv2
            lengths[k, i] = length
            rates[k, i] = rate
            if not wrenches:
                continue
            force = thrust[k, i]
            if friction:
                mu = mu_d + (mu_s - mu_d) * math.exp(-((rate / v_s) ** 2))
                coulomb = preload + mu * abs(force)
                v_eps = max(v_min, coulomb * sl)
                fr = -coulomb * math.tanh(rate / v_eps)
                friction_n[k, i] = fr
                force += fr
            else:
                friction_n[k, i] = 0.0
            fx, fy, fz = force * n0, force * n1, force * n2
            F0 += fx
            F1 += fy
            F2 += fz
            T0 += rb1 * fz - rb2 * fy
            T1 += rb2 * fx - rb0 * fz
            T2 += rb0 * fy - rb1 * fx
            wrench_body[3] -= ra1 * fz - ra2 * fy
            wrench_body[4] -= ra2 * fx - ra0 * fz
            wrench_body[5] -= ra0 * fy - ra1 * fx
        if not wrenches:
            continue
        wrench_feet[k, 0] = F0
        wrench_feet[k, 1] = F1
        wrench_feet[k, 2] = F2
        wrench_feet[k, 3] = T0
        wrench_feet[k, 4] = T1
        wrench_feet[k, 5] = T2
        wrench_body[0] -= F0
        wrench_body[1] -= F1
        wrench_body[2] -= F2
    if frames:
        leg_frame_states(states[0, 0:3], rot[0], states[0, 7:10], states[0, 10:13], states[1:, 0:3], rot[1:],
                         states[1:, 7:10], states[1:, 10:13], hip_rot, hip_in_leg, leg_frames)


@njit(cache=True)
def const_offsets(n: int, m: int) -> tuple[int, int, int, int, int, int, int, int]:
    """Offsets of the parts of :func:`lumped_step`'s constants, then their total size.

    In order: a_body ``(n, m, 3)``, b_plat ``(m, 3)``, hip_rot ``(n, 3, 3)``, hip_in_leg ``(n, 3)``,
    friction_law ``(5,)``, slope_dt ``(n,)``, the friction switch (1.0 on, 0.0 off).
    """
    o_b = n * m * 3
    o_hip = o_b + m * 3
    o_hin = o_hip + n * 9
    o_law = o_hin + n * 3
    o_slope = o_law + 5
    o_fric = o_slope + n
    return 0, o_b, o_hip, o_hin, o_law, o_slope, o_fric, o_fric + 1


@njit(cache=True)
def out_offsets(n: int, m: int) -> tuple[int, int, int, int, int, int, int, int]:
    """Offsets of the parts of :func:`lumped_step`'s outputs, then their total size.

    In order: rot ``(1 + n, 3, 3)``, lengths ``(n, m)``, rates ``(n, m)``, leg_frames ``(n, 12)``,
    friction ``(n, m)``, loads ``(1 + n, 3, 3)``, body ``(12,)``.
    """
    o_len = (n + 1) * 9
    o_rate = o_len + n * m
    o_leg = o_rate + n * m
    o_fric = o_leg + n * 12
    o_load = o_fric + n * m
    o_body = o_load + (n + 1) * 9
    return 0, o_len, o_rate, o_leg, o_fric, o_load, o_body, o_body + 12


@njit(cache=True)
def lumped_step(states: np.ndarray, consts: np.ndarray, thrust: np.ndarray, out: np.ndarray,
                frames: bool = True, wrenches: bool = True) -> None:
    """:func:`lumped_legs` on flat buffers, plus the wrenches' points of application and the body's state.

    Args:
        states: raw states ``(1 + n, STATE_WIDTH)``: row 0 the body, row 1 + k foot k.
        consts: the constants of :func:`lumped_legs`, flat (:func:`const_offsets`).
        thrust: thrusts ``(n, m)`` (N).
        out: the outputs, flat (:func:`out_offsets`): those of :func:`lumped_legs` (its wrench
            sums in ``loads``), then ``loads`` ``(1 + n, 3, 3)``: per base (row 0 the body, 1 + k
            foot k) [force (N); torque about its centre of mass (N m); its centre of mass (m)],
            world; ``body`` ``(12,)``: [position (m); roll, pitch, yaw (rad); v (m/s); omega
            (rad/s)], world.
        frames: compute the leg frames (:func:`lumped_legs`).
        wrenches: compute the friction and ``loads`` (:func:`lumped_legs`; else both left as they are).
    """
    n = thrust.shape[0]
    m = thrust.shape[1]
    c_a, c_b, c_hip, c_hin, c_law, c_slope, c_fric, c_end = const_offsets(n, m)
    o_rot, o_len, o_rate, o_leg, o_fric, o_load, o_body, o_end = out_offsets(n, m)
    rot = out[o_rot:o_len].reshape((n + 1, 3, 3))
    loads = out[o_load:o_body].reshape((n + 1, 9))
    lumped_legs(states, consts[c_a:c_b].reshape((n, m, 3)), consts[c_b:c_hip].reshape((m, 3)),
                consts[c_hip:c_hin].reshape((n, 3, 3)), consts[c_hin:c_law].reshape((n, 3)), thrust,
                consts[c_fric] != 0.0, consts[c_law:c_slope], consts[c_slope:c_fric], rot,
                out[o_len:o_rate].reshape((n, m)), out[o_rate:o_leg].reshape((n, m)),
                out[o_fric:o_load].reshape((n, m)), loads[1:, 0:6], loads[0, 0:6],
                out[o_leg:o_fric].reshape((n, 12)), frames, wrenches)
    if wrenches:
        for j in range(n + 1):
            for c in range(3):
                loads[j, 6 + c] = states[j, c]
    body = out[o_body:o_end]
    r = rot[0]
    for c in range(3):
        body[c] = states[0, c]
        body[6 + c] = states[0, 7 + c]
        body[9 + c] = states[0, 10 + c]
    body[3] = math.atan2(r[2, 1], r[2, 2])
    body[4] = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    body[5] = math.atan2(r[1, 0], r[0, 0])


__all__ = ["STATE_WIDTH", "const_offsets", "lumped_legs", "lumped_step", "out_offsets"]
