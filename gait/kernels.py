"""Compiled scalar maths of the foot smoother (:mod:`gait.smoothing`): target clipping, recovery jerk.

The one implementation of this maths: :class:`gait.smoothing.FootSmoother` calls these kernels
every control tick (and :func:`gait.smoothing.clip_target_state` / :func:`gait.smoothing.recovery_jerk`
are these functions). Plain scalar code compiled by numba (``cache=True``), IEEE arithmetic (no
fastmath): the same operations in the same order as the Python they replaced, so the results
are the same bits; tests/test_gait_kernels.py checks each against its plain-Python form
(``.py_func``) on seeded random inputs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

MARGIN: float = 1e-9
"""Relative margin that keeps Ruckig target states strictly inside the limits."""
RECOVERY_MARGIN: float = 1e-2
"""Recovery segments use at most 99 % of the jerk limit, so Ruckig finds them in one segment."""


@njit(cache=True)
def clip_target_state(velocity_mps: float, acceleration_mps2: float, max_velocity_mps: float,
                      max_acceleration_mps2: float, max_jerk_mps3: float,
                      braking_margin: float = 1e-2) -> tuple[float, float, bool]:
    """Clip one DoF's target (v, a) so that Ruckig accepts it.

    Ruckig refuses |a| > a_max, |v| > v_max and a target from which the velocity limit would
    inevitably be crossed; |v| + a^2 / (2 j_b) <= v_max (1 - 1e-9) covers both directions, with
    j_b = (1 - braking_margin) j_max, by default the jerk a recovery segment brakes with
    (see :func:`recovery_jerk`).

    Returns:
        The clipped velocity (m/s), acceleration (m/s^2) and whether anything changed.
    """
    v_cap = max_velocity_mps * (1.0 - MARGIN)
    j_brake = max_jerk_mps3 * (1.0 - braking_margin)
    a_lim = min(max_acceleration_mps2, math.sqrt(2.0 * j_brake * v_cap)) * (1.0 - MARGIN)
    a = min(max(acceleration_mps2, -a_lim), a_lim)
    v_lim = v_cap - a * a / (2.0 * j_brake)
    v = min(max(velocity_mps, -v_lim), v_lim)
    return v, a, (v != velocity_mps or a != acceleration_mps2)


@njit(cache=True)
def quadratic_le_zero(a: float, b: float, c: float) -> tuple[bool, float, float]:
    """The interval where a x^2 + b x + c <= 0 for a > 0: (found, low, high); found False if nowhere."""
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return False, 0.0, 0.0
    root = math.sqrt(disc)
    q = -0.5 * (b + math.copysign(root, b))
    if q == 0.0:
        return True, 0.0, 0.0
    x1, x2 = q / a, c / q
    return True, min(x1, x2), max(x1, x2)


@njit(cache=True)
def recovery_bounds(v_mps: float, a_mps2: float, t: float, v_cap: float, max_acceleration_mps2: float,
                    j_cap: float) -> tuple[bool, float, float]:
    """Jerks in [-j_cap, j_cap] whose segment end keeps |a| <= a_cap, |v| + a^2 / (2 j_cap) <= v_cap.

    Returns:
        (found, low, high); found False when no jerk does.
    """
    a_cap = min(max_acceleration_mps2, math.sqrt(2.0 * j_cap * v_cap)) * (1.0 - MARGIN)
    lo = max(-j_cap, (-a_cap - a_mps2) / t)
    hi = min(j_cap, (a_cap - a_mps2) / t)
    if lo > hi:
        return False, lo, hi
    # |v_end| + a_end^2 / (2 j_cap) <= v_cap, with v_end = v + a t + j t^2 / 2, a_end = a + j t:
    # two convex quadratics in j, each <= 0 on an interval
    q2 = t * t / (2.0 * j_cap)
    q1 = a_mps2 * t / j_cap
    q0 = a_mps2 * a_mps2 / (2.0 * j_cap) - v_cap
    for sign in (1.0, -1.0):
        found, i_lo, i_hi = quadratic_le_zero(q2, q1 + sign * 0.5 * t * t, q0 + sign * (v_mps + a_mps2 * t))
        if not found or i_hi < lo or i_lo > hi:
            return False, lo, hi
        lo, hi = max(lo, i_lo), min(hi, i_hi)
    return True, lo, hi


@njit(cache=True)
def recovery_jerk(p_m: float, v_mps: float, a_mps2: float, p_nom_m: float, v_nom_mps: float, a_nom_mps2: float,
                  j_ff_mps3: float, segment_s: float, max_velocity_mps: float, max_acceleration_mps2: float,
                  max_jerk_mps3: float, rate_per_s: float) -> float:
    """Constant jerk for one segment that steers one axis back towards the nominal.

    A cascade with saturated set-points, on the errors at the segment end between the
    nominal there and the state the axis would reach with the feed-forward jerk j_ff alone
    (so j = j_ff exactly on the nominal): v_d = v_nom + sat(rate e_p, v_max / 2),
    a_d = a_nom + sat(3 rate (v_d - v), a_max / 2), j = j_ff + 9 rate (a_d - a); then j is
    clipped to what keeps the segment's end state inside Ruckig's limits with the braking
    margin of :func:`clip_target_state` (|j| <= 0.99 j_max, |a| <= a_max,
    |v| + a^2 / (2 * 0.99 j_max) <= v_max, solved exactly as two quadratics in j), so the
    constant-jerk end state is a valid Ruckig target that Ruckig reaches in exactly one
    segment (at the full jerk limit it sometimes needs longer). A state that only the full
    jerk can still turn in time gets the full jerk.

    Returns:
        The jerk (m/s^3).
    """
    t = segment_s
    # end of the segment under the feed-forward jerk alone: on the nominal it is the nominal
    pf = p_m + t * (v_mps + t * (0.5 * a_mps2 + t * j_ff_mps3 / 6.0))
    vf = v_mps + t * (a_mps2 + 0.5 * t * j_ff_mps3)
    af = a_mps2 + t * j_ff_mps3
    half_v, half_a = 0.5 * max_velocity_mps, 0.5 * max_acceleration_mps2
    v_d = v_nom_mps + min(max(rate_per_s * (p_nom_m - pf), -half_v), half_v)
    a_d = a_nom_mps2 + min(max(3.0 * rate_per_s * (v_d - vf), -half_a), half_a)
    j_d = j_ff_mps3 + 9.0 * rate_per_s * (a_d - af)
    v_cap = max_velocity_mps * (1.0 - MARGIN)
    # first with the braking margin; a state that only the full jerk can still turn in time
    # (sampled inside a coarse segment, where Ruckig brakes at the full limit) gets the full jerk
    for j_cap in (max_jerk_mps3 * (1.0 - RECOVERY_MARGIN), max_jerk_mps3):
        found, lo, hi = recovery_bounds(v_mps, a_mps2, t, v_cap, max_acceleration_mps2, j_cap)
        if found:
            return min(max(j_d, lo), hi)
    # outside what any jerk can keep: turn the acceleration (or, at zero, the velocity) back
    turning_down = a_mps2 > 0.0 or (a_mps2 == 0.0 and v_mps > 0.0)
    return -max_jerk_mps3 if turning_down else max_jerk_mps3


@njit(cache=True)
def clip_targets(velocity: np.ndarray, acceleration: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
                 j_max: np.ndarray, tv: np.ndarray, ta: np.ndarray) -> tuple[bool, bool]:
    """:func:`clip_target_state` on every axis of one foot ``(3,)`` into ``tv``, ``ta``.

    Returns:
        Whether any axis changed, and whether the nominal moves (|v| or |a| above 1e-9 on any axis).
    """
    clipped = False
    moving = False
    for k in range(velocity.shape[0]):
        vk, ak, changed = clip_target_state(velocity[k], acceleration[k], v_max[k], a_max[k], j_max[k])
        clipped = clipped or changed
        moving = moving or abs(velocity[k]) > 1e-9 or abs(acceleration[k]) > 1e-9
        tv[k] = vk
        ta[k] = ak
    return clipped, moving


@njit(cache=True)
def recovery_target(cur_p: np.ndarray, cur_v: np.ndarray, cur_a: np.ndarray, p: np.ndarray, v: np.ndarray,
                    a: np.ndarray, nominal_acc_prev: np.ndarray, have_nominal: bool, segment_s: float,
                    v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray, rate_per_s: float, tp: np.ndarray,
                    tv: np.ndarray, ta: np.ndarray) -> int:
    """One foot's recovery target ``(3,)`` into ``tp``, ``tv``, ``ta``: the end of a constant-jerk segment.

    Per axis: the feed-forward jerk (the nominal acceleration's change over the last segment,
    0 without a previous nominal), :func:`recovery_jerk`, the segment's end state, its (v, a)
    clipped with no braking margin (a guard: valid by construction). Returns the number of axes
    the clip changed.
    """
    seg = segment_s
    clipped = 0
    for k in range(cur_p.shape[0]):
        j_ff = (a[k] - nominal_acc_prev[k]) / seg if have_nominal else 0.0
        pk, vk, ak = cur_p[k], cur_v[k], cur_a[k]
        jk = recovery_jerk(pk, vk, ak, p[k], v[k], a[k], j_ff, seg, v_max[k], a_max[k], j_max[k], rate_per_s)
        tp[k] = pk + seg * (vk + seg * (0.5 * ak + seg * jk / 6.0))
        tv_k, ta_k, changed = clip_target_state(vk + seg * (ak + 0.5 * seg * jk), ak + seg * jk, v_max[k],
                                                a_max[k], j_max[k], 0.0)
        tv[k] = tv_k
        ta[k] = ta_k
        if changed:
            clipped += 1
    return clipped


@njit(cache=True)
def foot_references(foot_w: np.ndarray, disp_w: np.ndarray, c: np.ndarray, c_d: np.ndarray, c_dd: np.ndarray,
                    b: np.ndarray, b_d: np.ndarray, b_dd: np.ndarray, height_m: float, z0_m: float, w: np.ndarray,
                    dw: np.ndarray, pose: np.ndarray, hip_xy: np.ndarray, leg_cos: np.ndarray, leg_sin: np.ndarray,
                    pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> None:
    """The planner's nominal feet in their leg frames into pos, vel, acc ``(n, 3)`` (``FootPlanner._compute``).

    Per foot: the world position relative to the body origin r = foot_w + disp c - p_body and its
    rates (disp c_d, disp c_dd), into the body frame (p_b = R^T r, g, h), pdot = g - v - w x p,
    pddot = h - alpha x p - w x pdot - w x g - vdot, then into the leg frame (yawed by
    leg_cos/leg_sin); z = z0 + height b with its rates. ``c``... ``b_dd`` ``(n,)`` are the arch
    profiles (:func:`gait.cycloid.arch_profile`), ``w``, ``dw`` ``(3,)`` the body twist and its rate,
    ``pose`` ``(3,)`` [x, y, yaw] the body pose (odometry frame).
    """
    x0, y0, yaw = pose[0], pose[1], pose[2]
    cy, sy = math.cos(yaw), math.sin(yaw)
    om, al = w[2], dw[2]
    for i in range(foot_w.shape[0]):
        dx, dy = disp_w[i, 0], disp_w[i, 1]
        rx = foot_w[i, 0] + dx * c[i] - x0
        ry = foot_w[i, 1] + dy * c[i] - y0
        qdx, qdy = dx * c_d[i], dy * c_d[i]
        qddx, qddy = dx * c_dd[i], dy * c_dd[i]
        pbx, pby = cy * rx + sy * ry, cy * ry - sy * rx
        gx, gy = cy * qdx + sy * qdy, cy * qdy - sy * qdx
        hx, hy = cy * qddx + sy * qddy, cy * qddy - sy * qddx
        vbx = gx - w[0] + om * pby
        vby = gy - w[1] - om * pbx
        abx = hx + al * pby + om * vby + om * gy - dw[0]
        aby = hy - al * pbx - om * vbx - om * gx - dw[1]
        lc, ls = leg_cos[i], leg_sin[i]
        dxb, dyb = pbx - hip_xy[i, 0], pby - hip_xy[i, 1]
        pos[i, 0] = lc * dxb + ls * dyb
        pos[i, 1] = lc * dyb - ls * dxb
        pos[i, 2] = z0_m + height_m * b[i]
        vel[i, 0] = lc * vbx + ls * vby
        vel[i, 1] = lc * vby - ls * vbx
        vel[i, 2] = height_m * b_d[i]
        acc[i, 0] = lc * abx + ls * aby
        acc[i, 1] = lc * aby - ls * abx
        acc[i, 2] = height_m * b_dd[i]


@njit(cache=True)
def segment_targets(cur_p: np.ndarray, cur_v: np.ndarray, cur_a: np.ndarray, p: np.ndarray, v: np.ndarray,
                    a: np.ndarray, nominal_acc_prev: np.ndarray, have_nominal: bool, segment_s: float,
                    v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray, rate_per_s: float, tv: np.ndarray,
                    ta: np.ndarray, rp: np.ndarray, rv: np.ndarray, ra: np.ndarray, clipped: np.ndarray,
                    moving: np.ndarray, recovery_clips: np.ndarray) -> None:
    """Every foot's segment targets ``(n, 3)`` at once: :func:`clip_targets` and :func:`recovery_target` per foot.

    ``tv``, ``ta``: the nominal's clipped (v, a) (the position target is the nominal's);
    ``clipped`` and ``moving`` ``(n,)`` bool as :func:`clip_targets` returns them; ``rp``, ``rv``,
    ``ra``: the recovery target a limited segment towards a moving nominal aims at instead, with
    ``recovery_clips`` ``(n,)`` its clipped axes. Each foot reads only its own rows: the same
    numbers as the per-foot calls.
    """
    for i in range(cur_p.shape[0]):
        c, m = clip_targets(v[i], a[i], v_max, a_max, j_max, tv[i], ta[i])
        clipped[i] = c
        moving[i] = m
        recovery_clips[i] = recovery_target(cur_p[i], cur_v[i], cur_a[i], p[i], v[i], a[i], nominal_acc_prev[i],
                                            have_nominal, segment_s, v_max, a_max, j_max, rate_per_s, rp[i], rv[i],
                                            ra[i])


REACH_MARGIN: float = 1e-3
"""Relative margin of :func:`reach_class`: within it of a limit the answer is left to Ruckig."""
REACH_SLACK: float = 4e-6
"""A segment Ruckig makes longer than ``(1 + 1e-6) t`` counts as limited: ``reach_class`` proves
unreachability over ``[t, (1 + REACH_SLACK) t]``."""
REACHED, RECOVERY, ASK_RUCKIG = 0, 1, 2
"""Codes of :func:`segment_shortcuts` per foot."""


@njit(cache=True)
def reach_class(p0: float, v0: float, a0: float, p1: float, v1: float, a1: float, t: float, v_max: float,
                a_max: float, j_max: float) -> int:
    """Whether one DoF gets from (p0, v0, a0) to (p1, v1, a1) in exactly ``t`` within the limits.

    Returns:
        1: surely (three constant-jerk pieces of ``t / 3`` do it with every limit kept with
        ``REACH_MARGIN`` to spare, so ``t`` is a feasible duration and a time-synchronised Ruckig
        segment with ``minimum_duration = t`` lasts exactly ``t`` and ends on the target);
        -1: surely not in any duration up to ``(1 + REACH_SLACK) t`` (a moment of the jerk exceeds
        what ``|j| <= j_max`` allows, with the change of that moment over the extra time added);
        0: too close to call (ask Ruckig).
    """
    m = REACH_MARGIN
    # moments of the jerk the segment needs: int j, int (t - s) j, int (t - s)^2 / 2 j
    da = a1 - a0
    dv = v1 - v0 - a0 * t
    dp = p1 - p0 - v0 * t - 0.5 * a0 * t * t
    t2 = t * (1.0 + REACH_SLACK)
    ext = t2 - t
    if (abs(da) > j_max * t2 * (1.0 + m)
            or abs(dv) > j_max * t2 * t2 * 0.5 * (1.0 + m) + abs(a0) * ext
            or abs(dp) > j_max * t2 * t2 * t2 / 6.0 * (1.0 + m) + (abs(v0) + abs(a0) * t2) * ext):
        return -1
    # three pieces of h = t / 3 with jerks j1, j2, j3:
    #   h (j1 + j2 + j3) = da, h^2 (5 j1 + 3 j2 + j3) / 2 = dv, h^3 (19 j1 + 7 j2 + j3) / 6 = dp
    h = t / 3.0
    x = da / h
    y = dv / (h * h)
    z = 6.0 * dp / (h * h * h)
    j1 = (z - x) / 6.0 - (y - 0.5 * x)
    j2 = y - 0.5 * x - 2.0 * j1
    j3 = x - j1 - j2
    j_cap = j_max * (1.0 - m)
    a_cap = a_max * (1.0 - m)
    v_cap = v_max * (1.0 - m)
    a, v = a0, v0
    if abs(a) > a_cap or abs(v) > v_cap:
        return 0
    for j in (j1, j2, j3):
        if abs(j) > j_cap:
            return 0
        if j != 0.0:
            s = -a / j                      # where the acceleration crosses zero: a velocity extreme
            if 0.0 < s < h and abs(v - a * a / (2.0 * j)) > v_cap:
                return 0
        v = v + h * (a + 0.5 * h * j)
        a = a + h * j
        if abs(a) > a_cap or abs(v) > v_cap:
            return 0
    return 1


@njit(cache=True)
def segment_shortcuts(cur_p: np.ndarray, cur_v: np.ndarray, cur_a: np.ndarray, p: np.ndarray, tv: np.ndarray,
                      ta: np.ndarray, rp: np.ndarray, rv: np.ndarray, ra: np.ndarray, moving: np.ndarray,
                      recovery_clips: np.ndarray, segment_s: float, v_max: np.ndarray, a_max: np.ndarray,
                      j_max: np.ndarray, codes: np.ndarray) -> None:
    """Every foot's one-period segment where its outcome is certain, in place of a Ruckig update.

    Per foot ``(n, 3)``: towards the nominal's target (``p``, ``tv``, ``ta``, as
    :func:`segment_targets` wrote it) :func:`reach_class` on every axis; all reachable: the state
    becomes the target (code ``REACHED``: what Ruckig's segment ends on, not limited); one axis
    surely out of reach, the nominal moving and the recovery target (``rp``, ``rv``, ``ra``)
    unclipped and surely reachable on every axis: the state becomes the recovery target (code
    ``RECOVERY``: limited, the segment Ruckig would compute towards it ends there); otherwise code
    ``ASK_RUCKIG`` and the foot's state is left alone. The state ``cur_p``, ``cur_v``,
    ``cur_a`` is updated in place for the first two codes; each foot reads only its own rows.
    """
    t = segment_s
    for i in range(cur_p.shape[0]):
        n_axes = cur_p.shape[1]
        reach = 1
        for k in range(n_axes):
            c = reach_class(cur_p[i, k], cur_v[i, k], cur_a[i, k], p[i, k], tv[i, k], ta[i, k], t, v_max[k],
                            a_max[k], j_max[k])
            if c < reach:
                reach = c
            if c < 0:
                break
        code = ASK_RUCKIG
        if reach == 1:
            code = REACHED
            for k in range(n_axes):
                cur_p[i, k], cur_v[i, k], cur_a[i, k] = p[i, k], tv[i, k], ta[i, k]
        elif reach == -1 and moving[i] and recovery_clips[i] == 0:
            ok = True
            for k in range(n_axes):
                if reach_class(cur_p[i, k], cur_v[i, k], cur_a[i, k], rp[i, k], rv[i, k], ra[i, k], t, v_max[k],
                               a_max[k], j_max[k]) != 1:
                    ok = False
                    break
            if ok:
                code = RECOVERY
                for k in range(n_axes):
                    cur_p[i, k], cur_v[i, k], cur_a[i, k] = rp[i, k], rv[i, k], ra[i, k]
        codes[i] = code


# ---- the planner's per-tick maths ---------------------------------------------------------
TWO_PI: float = 2.0 * math.pi


@njit(cache=True)
def arch_point(tau: float, duration_s: float) -> tuple[float, float, float, float, float, float]:
    """One leg's unit arch at normalised time ``tau``: (c, c_d, c_dd, b, b_d, b_dd).

    :func:`gait.cycloid.arch_profile` (``jerk=False``) for a scalar, the same operations in the
    same order (tests/test_gait_kernels.py compares them).
    """
    u = min(max(tau, 0.0), 1.0)
    s = u * u * (3.0 - 2.0 * u)
    s1 = 6.0 * u * (1.0 - u)
    s2 = 6.0 - 12.0 * u
    phi = TWO_PI * s
    sin_phi = math.sin(phi)
    cos_phi = math.cos(phi)
    one_minus_cos = 1.0 - cos_phi
    c = (phi - sin_phi) / TWO_PI
    c1 = one_minus_cos * s1
    c2 = TWO_PI * sin_phi * s1 * s1 + one_minus_cos * s2
    b = 0.5 * one_minus_cos
    b1 = math.pi * sin_phi * s1
    b2 = 2.0 * math.pi ** 2 * cos_phi * s1 * s1 + math.pi * sin_phi * s2
    inv = 1.0 / duration_s
    inv2 = inv * inv
    return c, c1 * inv, c2 * inv2, b, b1 * inv, b2 * inv2


@njit(cache=True)
def planner_feet(t_s: float, in_swing: np.ndarray, lift_off_time_s: np.ndarray, swing_duration_s: np.ndarray,
                 foot_w: np.ndarray, disp_w: np.ndarray, height_m: float, z0_m: float, w: np.ndarray,
                 dw: np.ndarray, pose: np.ndarray, hip_xy: np.ndarray, leg_cos: np.ndarray, leg_sin: np.ndarray,
                 prof: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> None:
    """The planner's nominal feet at ``t_s``: every leg's arch progress, :func:`arch_point`, :func:`foot_references`.

    A swing leg's tau is ``(t_s - lift_off_time_s) / swing_duration_s``, a stance leg's 0 (where
    c = b = 0 and so are their rates); ``prof`` ``(6, n)`` is scratch for the profiles.
    """
    n = in_swing.shape[0]
    for i in range(n):
        tau = (t_s - lift_off_time_s[i]) if in_swing[i] else 0.0
        tau = tau / swing_duration_s[i]
        c, c_d, c_dd, b, b_d, b_dd = arch_point(tau, swing_duration_s[i])
        prof[0, i], prof[1, i], prof[2, i], prof[3, i], prof[4, i], prof[5, i] = c, c_d, c_dd, b, b_d, b_dd
    foot_references(foot_w, disp_w, prof[0], prof[1], prof[2], prof[3], prof[4], prof[5], height_m, z0_m, w, dw,
                    pose, hip_xy, leg_cos, leg_sin, pos, vel, acc)


@njit(cache=True)
def quintic_state(coef: np.ndarray, tau: float, duration_s: float, w: np.ndarray, dw: np.ndarray,
                  ddw: np.ndarray) -> None:
    """Value, rate and second rate ``(k,)`` of the quintic ``coef`` ``(6, k)`` at ``tau``, into ``w``, ``dw``, ``ddw``.

    :meth:`gait.body_motion.TwistFilter.evaluate` inside the blend, the same operations in the same order.
    """
    d = duration_s
    for j in range(coef.shape[1]):
        c0, c1, c2, c3, c4, c5 = coef[0, j], coef[1, j], coef[2, j], coef[3, j], coef[4, j], coef[5, j]
        w[j] = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
        dw[j] = (c1 + tau * (2 * c2 + tau * (3 * c3 + tau * (4 * c4 + tau * 5 * c5)))) / d
        ddw[j] = (2 * c2 + tau * (6 * c3 + tau * (12 * c4 + tau * 20 * c5))) / (d * d)


@njit(cache=True)
def phase_fractions(t_s: float, in_swing: np.ndarray, lift_off_time_s: np.ndarray, swing_duration_s: np.ndarray,
                    touchdown_time_s: np.ndarray, stance_duration_s: np.ndarray, swing_phase: np.ndarray,
                    stance_phase: np.ndarray) -> None:
    """The scheduler's swing and stance progress ``(n,)`` at ``t_s`` (``GaitScheduler._phase``).

    Clipped to [0, 1]; 0 for the phase a leg is not in.
    """
    for i in range(in_swing.shape[0]):
        if in_swing[i]:
            swing_phase[i] = min(max((t_s - lift_off_time_s[i]) / swing_duration_s[i], 0.0), 1.0)
            stance_phase[i] = 0.0
        else:
            swing_phase[i] = 0.0
            stance_phase[i] = min(max((t_s - touchdown_time_s[i]) / stance_duration_s[i], 0.0), 1.0)


@njit(cache=True)
def all_finite(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    """True if no element of the three arrays is NaN or infinite."""
    for x in (a.ravel(), b.ravel(), c.ravel()):
        for v in x:
            if not math.isfinite(v):
                return False
    return True


@njit(cache=True)
def max_deviation(pos: np.ndarray, nominal: np.ndarray) -> tuple[float, int]:
    """Largest Euclidean distance between the rows ``(n, 3)`` of two arrays: (distance, row).

    (-1, 0) if ``nominal`` holds NaN (no nominal recorded).
    """
    best, worst = -1.0, 0
    for i in range(pos.shape[0]):
        s = 0.0
        for k in range(pos.shape[1]):
            d = pos[i, k] - nominal[i, k]
            s += d * d
        if math.isnan(s):
            return -1.0, 0
        d = math.sqrt(s)
        if d > best:
            best, worst = d, i
    return best, worst


@njit(cache=True)
def quintic_step(x: float) -> tuple[float, float, float]:
    """:func:`gait.blends.quintic_step` compiled: ``10x^3 - 15x^4 + 6x^5`` and two derivatives; flat outside [0, 1]."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    return (x * x * x * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) * (1 - x), 60 * x * (1 - x) * (1 - 2 * x))


@njit(cache=True)
def with_clearance(t_s: float, in_swing: np.ndarray, lift_off_time_s: np.ndarray, touchdown_time_s: np.ndarray,
                   clearance_m: float, clearance_s: float, load_transfer_s: float, pos: np.ndarray, vel: np.ndarray,
                   acc: np.ndarray) -> None:
    """A swing foot's lift-off clearance added in place to its nominal z (``WalkingMode._with_clearance``).

    Per swing leg: a quintic rise over ``clearance_s`` from half its lift-off load transfer on,
    back onto the arch the same way ending half a transfer before touchdown; the lower of the
    two blends wins, scaled by ``clearance_m``.
    """
    c, d, tr = clearance_m, clearance_s, load_transfer_s
    for i in range(in_swing.shape[0]):
        if not in_swing[i]:
            continue
        up = t_s - (lift_off_time_s[i] + 0.5 * tr)
        down = (touchdown_time_s[i] - 0.5 * tr) - t_s
        s_up, v_up, a_up = quintic_step(up / d)
        s_dn, v_dn, a_dn = quintic_step(down / d)
        if s_up <= s_dn:
            s, v, a = s_up, v_up / d, a_up / d / d
        else:
            s, v, a = s_dn, -v_dn / d, a_dn / d / d
        pos[i, 2] += c * s
        vel[i, 2] += c * v
        acc[i, 2] += c * a


@njit(cache=True)
def nominal_with_clearance(t_s: float, in_swing: np.ndarray, lift_off_time_s: np.ndarray,
                           touchdown_time_s: np.ndarray, clearance_m: float, clearance_s: float, load_transfer_s: float,
                           nominal_pos: np.ndarray, nominal_vel: np.ndarray, nominal_acc: np.ndarray, pos: np.ndarray,
                           vel: np.ndarray, acc: np.ndarray) -> None:
    """The nominal feet ``(n, 3)`` copied into ``pos``, ``vel``, ``acc``, then :func:`with_clearance` on them."""
    for i in range(pos.shape[0]):
        for k in range(pos.shape[1]):
            pos[i, k] = nominal_pos[i, k]
            vel[i, k] = nominal_vel[i, k]
            acc[i, k] = nominal_acc[i, k]
    with_clearance(t_s, in_swing, lift_off_time_s, touchdown_time_s, clearance_m, clearance_s, load_transfer_s, pos,
                   vel, acc)


@njit(cache=True)
def one_period_segments(state: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray, have_nominal: bool,
                        segment_s: float, limits: np.ndarray, rate_per_s: float, targets: np.ndarray,
                        flags: np.ndarray, counts: np.ndarray) -> tuple[int, int, int, int]:
    """:func:`segment_targets` then :func:`segment_shortcuts` for one-period segments, with their counts.

    Blocks of the smoother (``FootSmoother``): ``state`` ``(6, n, 3)`` position, velocity,
    acceleration, jerk, previous acceleration, the last nominal's acceleration; ``limits``
    ``(3, 3)`` v, a, j per axis; ``targets`` ``(5, n, 3)`` tv, ta, recovery p, v, a; ``flags``
    ``(3, n)`` clipped, moving, limited; ``counts`` ``(2, n)`` recovery clips, codes. ``limited``
    is set for the feet the shortcuts decided (False reached, True recovery).

    Returns:
        (feet left to Ruckig, recovery segments, clipped nominal targets over all feet, clipped
        axes of the recovery targets taken).
    """
    cur_p, cur_v, cur_a, nominal_acc_prev = state[0], state[1], state[2], state[5]
    v_max, a_max, j_max = limits[0], limits[1], limits[2]
    tv, ta, rp, rv, ra = targets[0], targets[1], targets[2], targets[3], targets[4]
    clipped, moving, limited = flags[0], flags[1], flags[2]
    recovery_clips, codes = counts[0], counts[1]
    segment_targets(cur_p, cur_v, cur_a, p, v, a, nominal_acc_prev, have_nominal, segment_s, v_max, a_max, j_max,
                    rate_per_s, tv, ta, rp, rv, ra, clipped, moving, recovery_clips)
    segment_shortcuts(cur_p, cur_v, cur_a, p, tv, ta, rp, rv, ra, moving, recovery_clips, segment_s, v_max, a_max,
                      j_max, codes)
    n_ask, n_recovery, n_clipped, n_recovery_clips = 0, 0, 0, 0
    for i in range(codes.shape[0]):
        if clipped[i]:
            n_clipped += 1
        if codes[i] == REACHED:
            limited[i] = False
        elif codes[i] == RECOVERY:
            limited[i] = True
            n_recovery += 1
            n_recovery_clips += recovery_clips[i]
        else:
            n_ask += 1
    return n_ask, n_recovery, n_clipped, n_recovery_clips


@njit(cache=True)
def se2_advance(pose: np.ndarray, twist: np.ndarray, h_s: float) -> None:
    """:func:`gait.body_motion.se2_step` in place: ``pose`` ``(3,)`` after a constant twist ``(3,)`` for ``h_s``."""
    vx, vy, w = twist[0], twist[1], twist[2]
    dth = w * h_s
    if abs(dth) < 1e-9:
        s_over, c_over = 1.0 - dth * dth / 6.0, 0.5 * dth
    else:
        s_over, c_over = math.sin(dth) / dth, (1.0 - math.cos(dth)) / dth
    dx_b = (s_over * vx - c_over * vy) * h_s
    dy_b = (c_over * vx + s_over * vy) * h_s
    c, s = math.cos(pose[2]), math.sin(pose[2])
    x, y, yaw = pose[0] + c * dx_b - s * dy_b, pose[1] + s * dx_b + c * dy_b, pose[2] + dth
    pose[0], pose[1], pose[2] = x, y, yaw


@njit(cache=True)
def finish_tick(state: np.ndarray, control_period_s: float, history: np.ndarray, write_slot: int,
                nominal: np.ndarray, have_nominal: bool, read_slot: int) -> tuple[float, int]:
    """The end of a smoother tick: mean jerks, the nominal's history, the deviation from the nominal.

    ``state`` is the smoother's block (:func:`one_period_segments`): jerk = (acc - acc_prev) /
    ``control_period_s`` ``(n, 3)``; ``history[write_slot]`` becomes the nominal handed over this
    tick (NaN without one); then :func:`max_deviation` of the position from
    ``history[read_slot]`` (the nominal of this instant), or (-1, 0) when ``read_slot`` < 0.
    """
    pos, acc, jerk, acc_prev = state[0], state[2], state[3], state[4]
    for i in range(acc.shape[0]):
        for k in range(acc.shape[1]):
            jerk[i, k] = (acc[i, k] - acc_prev[i, k]) / control_period_s
            history[write_slot, i, k] = nominal[i, k] if have_nominal else np.nan
    if read_slot < 0:
        return -1.0, 0
    return max_deviation(pos, history[read_slot])


@njit(cache=True)
def one_period_tick(state: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray, have_nominal: bool,
                    segment_s: float, limits: np.ndarray, rate_per_s: float, targets: np.ndarray, flags: np.ndarray,
                    counts: np.ndarray, control_period_s: float, history: np.ndarray, write_slot: int,
                    read_slot: int) -> tuple[bool, int, int, int, int, float, int]:
    """A one-period smoother tick that starts a segment (``FootSmoother.update`` at m = 1), in one call.

    The previous acceleration kept (``state[4]``), the nominal ``p, v, a`` ``(n, 3)`` checked finite,
    :func:`one_period_segments`, the nominal's acceleration kept (``state[5]``); when no foot is
    left to Ruckig, :func:`finish_tick` too (else the caller runs Ruckig and then finish_tick).

    Returns:
        (nominal finite, feet left to Ruckig, recovery segments, clipped nominal targets,
        clipped recovery axes, deviation, its foot); the deviation is (-1, 0) when not computed.
    """
    acc, acc_prev, nominal_acc = state[2], state[4], state[5]
    for i in range(acc.shape[0]):
        for k in range(acc.shape[1]):
            acc_prev[i, k] = acc[i, k]
    if not all_finite(p, v, a):
        return False, 0, 0, 0, 0, -1.0, 0
    n_ask, n_recovery, n_clipped, n_recovery_clips = one_period_segments(state, p, v, a, have_nominal, segment_s,
                                                                         limits, rate_per_s, targets, flags, counts)
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            nominal_acc[i, k] = a[i, k]
    if n_ask > 0:
        return True, n_ask, n_recovery, n_clipped, n_recovery_clips, -1.0, 0
    dev, worst = finish_tick(state, control_period_s, history, write_slot, p, True, read_slot)
    return True, n_ask, n_recovery, n_clipped, n_recovery_clips, dev, worst


def warm_up(n: int = 6) -> None:
    """Load (or compile) the kernels a walking tick calls, for the argument types it passes.

    numba loads a cached kernel at its first call, which costs milliseconds: called before the
    control loop (the host's construction), so that the first walking tick is not the one that
    pays. Every call here is on throwaway arrays of the shapes and types the gait passes
    (``n`` feet); nothing outside them is read or changed.
    """
    f1, b1, i2 = np.zeros(n), np.zeros(n, dtype=bool), np.zeros((2, n), dtype=np.int64)
    f3, f2 = np.zeros(3), np.zeros((n, 2))
    feet = np.zeros((n, 3))
    state = np.zeros((6, n, 3))
    limits = np.ones((3, 3))
    flags = np.zeros((3, n), dtype=bool)
    one_period_tick(state, feet, feet, feet, False, 5e-4, limits, 1.0, np.zeros((5, n, 3)), flags, i2, 5e-4,
                    np.zeros((1, n, 3)), 0, 0)
    finish_tick(state, 5e-4, np.zeros((1, n, 3)), 0, feet, True, 0)
    all_finite(feet, feet, feet)
    phase_fractions(0.0, b1, f1, np.ones(n), f1, np.ones(n), f1.copy(), f1.copy())
    planner_feet(0.0, b1, f1, np.ones(n), f2, f2.copy(), 0.1, -0.5, f3, f3.copy(), f3.copy(), f2.copy(), np.ones(n),
                 f1.copy(), np.zeros((6, n)), feet.copy(), feet.copy(), feet.copy())
    se2_advance(f3.copy(), f3, 5e-4)
    quintic_state(np.zeros((6, 3)), 0.5, 1.0, f3.copy(), f3.copy(), f3.copy())
    nominal_with_clearance(0.0, b1, f1, np.ones(n), 0.01, 0.1, 0.1, feet, feet, feet, feet.copy(), feet.copy(),
                           feet.copy())
