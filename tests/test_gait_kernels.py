"""The compiled smoother maths of gait/kernels.py against the plain Python it replaced, on seeded random inputs.

The references below are the smoother's scalar functions as they were written in Python (the
code the kernels replaced). Same operations in the same order, IEEE arithmetic: the kernels
must give the same bits; asserted to 1e-12 relative (round-off) all the same.
"""

from __future__ import annotations

import math

import numpy as np

from gait import kernels
from tests.conftest import random_count

_MARGIN = kernels.MARGIN
_RECOVERY_MARGIN = kernels.RECOVERY_MARGIN
REL = 1e-12


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= REL * max(abs(b), 1e-300)


# ---- plain Python references ------------------------------------------------------------------
def ref_clip_target_state(velocity_mps: float, acceleration_mps2: float, max_velocity_mps: float,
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
    v_cap = max_velocity_mps * (1.0 - _MARGIN)
    j_brake = max_jerk_mps3 * (1.0 - braking_margin)
    a_lim = min(max_acceleration_mps2, math.sqrt(2.0 * j_brake * v_cap)) * (1.0 - _MARGIN)
    a = min(max(acceleration_mps2, -a_lim), a_lim)
    v_lim = v_cap - a * a / (2.0 * j_brake)
    v = min(max(velocity_mps, -v_lim), v_lim)
    return v, a, (v != velocity_mps or a != acceleration_mps2)


def ref_recovery_jerk(p_m: float, v_mps: float, a_mps2: float, p_nom_m: float, v_nom_mps: float, a_nom_mps2: float,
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
    v_cap = max_velocity_mps * (1.0 - _MARGIN)
    # first with the braking margin; a state that only the full jerk can still turn in time
    # (sampled inside a coarse segment, where Ruckig brakes at the full limit) gets the full jerk
    for j_cap in (max_jerk_mps3 * (1.0 - _RECOVERY_MARGIN), max_jerk_mps3):
        bounds = ref_recovery_bounds(v_mps, a_mps2, t, v_cap, max_acceleration_mps2, j_cap)
        if bounds is not None:
            return min(max(j_d, bounds[0]), bounds[1])
    # outside what any jerk can keep: turn the acceleration (or, at zero, the velocity) back
    turning_down = a_mps2 > 0.0 or (a_mps2 == 0.0 and v_mps > 0.0)
    return -max_jerk_mps3 if turning_down else max_jerk_mps3


def ref_recovery_bounds(v_mps: float, a_mps2: float, t: float, v_cap: float, max_acceleration_mps2: float,
                     j_cap: float) -> tuple[float, float] | None:
    """Jerks in [-j_cap, j_cap] whose segment end keeps |a| <= a_cap, |v| + a^2 / (2 j_cap) <= v_cap."""
    a_cap = min(max_acceleration_mps2, math.sqrt(2.0 * j_cap * v_cap)) * (1.0 - _MARGIN)
    lo = max(-j_cap, (-a_cap - a_mps2) / t)
    hi = min(j_cap, (a_cap - a_mps2) / t)
    if lo > hi:
        return None
    # |v_end| + a_end^2 / (2 j_cap) <= v_cap, with v_end = v + a t + j t^2 / 2, a_end = a + j t:
    # two convex quadratics in j, each <= 0 on an interval
    q2 = t * t / (2.0 * j_cap)
    q1 = a_mps2 * t / j_cap
    q0 = a_mps2 * a_mps2 / (2.0 * j_cap) - v_cap
    for sign in (1.0, -1.0):
        interval = ref_quadratic_le_zero(q2, q1 + sign * 0.5 * t * t, q0 + sign * (v_mps + a_mps2 * t))
        if interval is None or interval[1] < lo or interval[0] > hi:
            return None
        lo, hi = max(lo, interval[0]), min(hi, interval[1])
    return lo, hi


def ref_quadratic_le_zero(a: float, b: float, c: float) -> tuple[float, float] | None:
    """The interval where a x^2 + b x + c <= 0 for a > 0, or None if nowhere."""
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return None
    root = math.sqrt(disc)
    q = -0.5 * (b + math.copysign(root, b))
    if q == 0.0:
        return (0.0, 0.0)
    x1, x2 = q / a, c / q
    return (min(x1, x2), max(x1, x2))



# ---- the tests ----------------------------------------------------------------------------------
def _limits(rng: np.random.Generator) -> tuple[float, float, float]:
    return rng.uniform(0.05, 1.0), rng.uniform(0.1, 5.0), rng.uniform(0.5, 50.0)


def test_clip_target_state_matches_the_reference(rng: np.random.Generator) -> None:
    changed = 0
    for _ in range(random_count(2000)):
        v_max, a_max, j_max = _limits(rng)
        v, a = rng.uniform(-1.5, 1.5) * v_max, rng.uniform(-1.5, 1.5) * a_max
        margin = float(rng.choice([1e-2, 0.0]))
        got, ref = kernels.clip_target_state(v, a, v_max, a_max, j_max, margin), \
            ref_clip_target_state(v, a, v_max, a_max, j_max, margin)
        assert _close(got[0], ref[0]) and _close(got[1], ref[1]) and got[2] == ref[2]
        changed += ref[2]
    assert 0 < changed < random_count(2000)          # both branches drawn


def test_recovery_jerk_matches_the_reference(rng: np.random.Generator) -> None:
    saturated = 0
    for _ in range(random_count(2000)):
        v_max, a_max, j_max = _limits(rng)
        args = (rng.normal() * 0.01, rng.uniform(-0.9, 0.9) * v_max, rng.uniform(-0.9, 0.9) * a_max,
                rng.normal() * 0.01, rng.uniform(-0.5, 0.5) * v_max, rng.uniform(-0.5, 0.5) * a_max,
                rng.normal() * j_max * 0.3, float(rng.choice([5e-4, 2e-3, 0.05])), v_max, a_max, j_max,
                rng.uniform(1.0, 200.0))
        got, ref = kernels.recovery_jerk(*args), ref_recovery_jerk(*args)
        assert _close(got, ref), (args, got, ref)
        saturated += abs(ref) >= j_max * (1.0 - _RECOVERY_MARGIN) * (1.0 - 1e-12)
    assert saturated > 0                               # the clipped branches drawn too


def test_recovery_bounds_and_quadratic_match_the_reference(rng: np.random.Generator) -> None:
    found = 0
    for _ in range(random_count(2000)):
        v_max, a_max, j_max = _limits(rng)
        v, a, t = rng.uniform(-1.0, 1.0) * v_max, rng.uniform(-1.0, 1.0) * a_max, float(rng.choice([5e-4, 0.05]))
        ok, lo, hi = kernels.recovery_bounds(v, a, t, v_max * (1.0 - _MARGIN), a_max, j_max)
        ref = ref_recovery_bounds(v, a, t, v_max * (1.0 - _MARGIN), a_max, j_max)
        assert ok == (ref is not None)
        if ref is not None:
            assert _close(lo, ref[0]) and _close(hi, ref[1])
            found += 1
        qa, qb, qc = rng.uniform(0.1, 2.0), rng.normal(), rng.normal()
        ok, lo, hi = kernels.quadratic_le_zero(qa, qb, qc)
        ref = ref_quadratic_le_zero(qa, qb, qc)
        assert ok == (ref is not None) and (ref is None or (_close(lo, ref[0]) and _close(hi, ref[1])))
    assert 0 < found < random_count(2000)


def test_foot_kernels_are_the_per_axis_maths(rng: np.random.Generator) -> None:
    """clip_targets and recovery_target against the per-axis reference loop the smoother ran."""
    v_max, a_max, j_max = np.array([0.5, 0.5, 0.4]), np.array([2.0, 2.0, 3.0]), np.array([30.0, 30.0, 40.0])
    tv, ta, tp = np.empty(3), np.empty(3), np.empty(3)
    for _ in range(random_count(300)):
        v, a = rng.uniform(-1.2, 1.2, 3) * v_max, rng.uniform(-1.2, 1.2, 3) * a_max
        clipped, moving = kernels.clip_targets(v, a, v_max, a_max, j_max, tv, ta)
        refs = [ref_clip_target_state(v[k], a[k], v_max[k], a_max[k], j_max[k]) for k in range(3)]
        assert clipped == any(r[2] for r in refs)
        assert moving == any(abs(v[k]) > 1e-9 or abs(a[k]) > 1e-9 for k in range(3))
        assert all(_close(tv[k], refs[k][0]) and _close(ta[k], refs[k][1]) for k in range(3))
        cur_p, cur_v, cur_a = rng.normal(size=3) * 0.01, rng.uniform(-0.8, 0.8, 3) * v_max, \
            rng.uniform(-0.8, 0.8, 3) * a_max
        p, prev_acc = rng.normal(size=3) * 0.01, rng.uniform(-0.5, 0.5, 3) * a_max
        have, seg, rate = bool(rng.integers(2)), 5e-4, 60.0
        n_clip = kernels.recovery_target(cur_p, cur_v, cur_a, p, v, a, prev_acc, have, seg, v_max, a_max, j_max,
                                         rate, tp, tv, ta)
        expected = 0
        for k in range(3):
            j_ff = (a[k] - prev_acc[k]) / seg if have else 0.0
            pk, vk, ak = float(cur_p[k]), float(cur_v[k]), float(cur_a[k])
            jk = ref_recovery_jerk(pk, vk, ak, p[k], v[k], a[k], j_ff, seg, v_max[k], a_max[k], j_max[k], rate)
            tv_k, ta_k, changed = ref_clip_target_state(vk + seg * (ak + 0.5 * seg * jk), ak + seg * jk, v_max[k],
                                                        a_max[k], j_max[k], braking_margin=0.0)
            assert _close(tp[k], pk + seg * (vk + seg * (0.5 * ak + seg * jk / 6.0)))
            assert _close(tv[k], tv_k) and _close(ta[k], ta_k)
            expected += changed
        assert n_clip == expected
        assert all(math.isfinite(x) for x in (*tp, *tv, *ta))


def ref_foot_references(foot_w, disp_w, prof, height, z0, w, dw, pose, hip_xy, leg_cos, leg_sin):  # noqa: ANN001, ANN201
    """FootPlanner._compute's numpy block as it was written before the kernel."""
    n = foot_w.shape[0]
    pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    dx, dy = disp_w[:, 0], disp_w[:, 1]
    x0, y0, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    rx = foot_w[:, 0] + dx * prof.c - x0
    ry = foot_w[:, 1] + dy * prof.c - y0
    qdx, qdy = dx * prof.c_d, dy * prof.c_d
    qddx, qddy = dx * prof.c_dd, dy * prof.c_dd
    pbx, pby = c * rx + s * ry, c * ry - s * rx
    gx, gy = c * qdx + s * qdy, c * qdy - s * qdx
    hx, hy = c * qddx + s * qddy, c * qddy - s * qddx
    om, al = w[2], dw[2]
    vbx = gx - w[0] + om * pby
    vby = gy - w[1] - om * pbx
    abx = hx + al * pby + om * vby + om * gy - dw[0]
    aby = hy - al * pbx - om * vbx - om * gx - dw[1]
    lc, ls = leg_cos, leg_sin
    dxb, dyb = pbx - hip_xy[:, 0], pby - hip_xy[:, 1]
    pos[:, 0] = lc * dxb + ls * dyb
    pos[:, 1] = lc * dyb - ls * dxb
    pos[:, 2] = z0 + height * prof.b
    vel[:, 0] = lc * vbx + ls * vby
    vel[:, 1] = lc * vby - ls * vbx
    vel[:, 2] = height * prof.b_d
    acc[:, 0] = lc * abx + ls * aby
    acc[:, 1] = lc * aby - ls * abx
    acc[:, 2] = height * prof.b_dd
    return pos, vel, acc


def test_foot_references_match_the_planners_numpy(rng: np.random.Generator) -> None:
    from gait.cycloid import arch_profile

    n = 6
    pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for _ in range(random_count(300)):
        tau = np.where(rng.uniform(size=n) < 0.5, 0.0, rng.uniform(0.0, 1.0, n))
        prof = arch_profile(tau, 3.0, jerk=False)
        foot_w, disp_w = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)) * 0.3
        w, dw, pose = rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.1, rng.normal(size=3)
        hip_xy, yaw = rng.normal(size=(n, 2)), rng.uniform(-np.pi, np.pi, n)
        args = (foot_w, disp_w, prof, 0.08, -0.9, w, dw, pose, hip_xy, np.cos(yaw), np.sin(yaw))
        kernels.foot_references(foot_w, disp_w, prof.c, prof.c_d, prof.c_dd, prof.b, prof.b_d, prof.b_dd, 0.08, -0.9,
                                w, dw, pose, hip_xy, np.cos(yaw), np.sin(yaw), pos, vel, acc)
        for got, ref in zip((pos, vel, acc), ref_foot_references(*args), strict=True):
            assert float(np.max(np.abs(got - ref))) <= REL * float(np.max(np.abs(ref)))


def test_segment_targets_are_the_per_foot_calls(rng: np.random.Generator) -> None:
    """All feet at once gives each foot the numbers of its own clip_targets and recovery_target calls."""
    n = 6
    v_max, a_max, j_max = np.array([0.5, 0.5, 0.4]), np.array([2.0, 2.0, 3.0]), np.array([30.0, 30.0, 40.0])
    bufs = [np.empty((n, 3)) for _ in range(5)]
    clipped, moving, clips = np.empty(n, dtype=bool), np.empty(n, dtype=bool), np.empty(n, dtype=np.int64)
    one = [np.empty(3) for _ in range(5)]
    for _ in range(random_count(100)):
        cur = [rng.normal(size=(n, 3)) * s for s in (0.01, 0.3, 1.0)]
        p, v, a = rng.normal(size=(n, 3)) * 0.01, rng.uniform(-1.2, 1.2, (n, 3)) * v_max, \
            rng.uniform(-1.2, 1.2, (n, 3)) * a_max
        v[rng.integers(n)] = 0.0                      # a foot at rest
        a[rng.integers(n)] = 0.0
        prev, have = rng.uniform(-0.5, 0.5, (n, 3)) * a_max, bool(rng.integers(2))
        kernels.segment_targets(*cur, p, v, a, prev, have, 5e-4, v_max, a_max, j_max, 60.0, *bufs, clipped, moving,
                                clips)
        for i in range(n):
            c, m = kernels.clip_targets(v[i], a[i], v_max, a_max, j_max, one[0], one[1])
            k = kernels.recovery_target(cur[0][i], cur[1][i], cur[2][i], p[i], v[i], a[i], prev[i], have, 5e-4,
                                        v_max, a_max, j_max, 60.0, one[2], one[3], one[4])
            assert (c, m, k) == (clipped[i], moving[i], clips[i])
            assert all(np.array_equal(one[j], bufs[j][i]) for j in range(5))


# ---- the planner's per-tick kernels against the numpy they replaced ------------------------------
def _rel_close(got: np.ndarray, ref: np.ndarray) -> bool:
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    return float(np.max(np.abs(got - ref), initial=0.0)) <= REL * max(float(np.max(np.abs(ref), initial=0.0)), 1e-300)


def test_arch_point_and_planner_feet_are_arch_profile_and_foot_references(rng: np.random.Generator) -> None:
    from gait.cycloid import arch_profile

    n = 6
    pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    prof_buf = np.empty((6, n))
    for _ in range(random_count(300)):
        tau, dur = rng.uniform(-0.2, 1.2), rng.uniform(0.5, 5.0)
        prof = arch_profile(np.array([tau]), dur, jerk=False)
        ref = [prof.c[0], prof.c_d[0], prof.c_dd[0], prof.b[0], prof.b_d[0], prof.b_dd[0]]
        assert _rel_close(np.array(kernels.arch_point(tau, dur)), np.array(ref))
        # every leg at once, stance legs at tau = 0, as FootPlanner._compute did with numpy
        swing = rng.uniform(size=n) < 0.5
        lift = rng.uniform(-3.0, 0.0, n)
        durs = rng.uniform(0.5, 5.0, n)
        t = 0.3
        tau_v = np.where(swing, (t - lift), 0.0) / durs
        prof = arch_profile(tau_v, durs, jerk=False)
        foot_w, disp_w = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)) * 0.3
        w, dw, pose = rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.1, rng.normal(size=3)
        hip_xy, yaw = rng.normal(size=(n, 2)), rng.uniform(-np.pi, np.pi, n)
        kernels.planner_feet(t, swing, lift, durs, foot_w, disp_w, 0.08, -0.9, w, dw, pose, hip_xy, np.cos(yaw),
                             np.sin(yaw), prof_buf, pos, vel, acc)
        refs = ref_foot_references(foot_w, disp_w, prof, 0.08, -0.9, w, dw, pose, hip_xy, np.cos(yaw), np.sin(yaw))
        for got, ref in zip((pos, vel, acc), refs, strict=True):
            assert _rel_close(got, ref)


def test_quintic_state_is_the_twist_filters_numpy(rng: np.random.Generator) -> None:
    for _ in range(random_count(300)):
        c = rng.normal(size=(6, 3))
        tau, d = rng.uniform(0.0, 1.0), rng.uniform(0.1, 3.0)
        w = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        dw = (c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))) / d
        ddw = (2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))) / (d * d)
        got3 = (np.empty(3), np.empty(3), np.empty(3))
        kernels.quintic_state(c, tau, d, *got3)
        for got, ref in zip(got3, (w, dw, ddw), strict=True):
            assert _rel_close(got, ref)


def test_phase_fractions_are_the_schedulers_numpy(rng: np.random.Generator) -> None:
    n = 6
    sw, st = np.empty(n), np.empty(n)
    for _ in range(random_count(300)):
        swing = rng.uniform(size=n) < 0.5
        lift = np.where(rng.uniform(size=n) < 0.2, np.nan, rng.uniform(-4.0, 1.0, n))
        lift[swing] = rng.uniform(-4.0, 1.0, int(swing.sum()))
        td, sd, dd = rng.uniform(-4.0, 1.0, n), rng.uniform(0.5, 4.0, n), rng.uniform(0.5, 4.0, n)
        t = rng.uniform(-1.0, 2.0)
        kernels.phase_fractions(t, swing, lift, sd, td, dd, sw, st)
        ref_sw = np.clip((t - lift) / sd, 0.0, 1.0)
        ref_sw[~swing] = 0.0
        ref_st = np.clip((t - td) / dd, 0.0, 1.0)
        ref_st[swing] = 0.0
        assert np.array_equal(sw, ref_sw) and np.array_equal(st, ref_st)


def test_with_clearance_is_the_walking_modes_loop(rng: np.random.Generator) -> None:
    from gait.blends import quintic_step

    n = 6
    for _ in range(random_count(300)):
        swing = rng.uniform(size=n) < 0.5
        lift, td = rng.uniform(-3.0, 0.0, n), rng.uniform(0.0, 3.0, n)
        t, c, d, tr = rng.uniform(-1.0, 1.0), 0.01, rng.uniform(0.05, 0.5), rng.uniform(0.05, 0.3)
        pos, vel, acc = (rng.normal(size=(n, 3)) for _ in range(3))
        ref = [x.copy() for x in (pos, vel, acc)]
        for i in np.flatnonzero(swing):          # WalkingMode._with_clearance as it was written
            s_up, v_up, a_up = quintic_step((t - (lift[i] + 0.5 * tr)) / d)
            s_dn, v_dn, a_dn = quintic_step(((td[i] - 0.5 * tr) - t) / d)
            s, v, a = (s_up, v_up / d, a_up / d / d) if s_up <= s_dn else (s_dn, -v_dn / d, a_dn / d / d)
            ref[0][i, 2] += c * s
            ref[1][i, 2] += c * v
            ref[2][i, 2] += c * a
        kernels.with_clearance(t, swing, lift, td, c, d, tr, pos, vel, acc)
        for got, r in zip((pos, vel, acc), ref, strict=True):
            assert _rel_close(got, r)
        x = rng.uniform(-0.2, 1.2)
        assert _rel_close(np.array(kernels.quintic_step(x)), np.array(quintic_step(x)))


def test_se2_advance_is_se2_step(rng: np.random.Generator) -> None:
    from gait.body_motion import se2_step

    for _ in range(random_count(300)):
        pose, twist = rng.normal(size=3), rng.normal(size=3) * rng.choice([1e-12, 1.0])
        h = rng.uniform(1e-4, 0.5)
        ref = se2_step(pose, twist, h)
        kernels.se2_advance(pose, twist, h)
        assert _rel_close(pose, ref)


def test_finish_tick_and_max_deviation_are_the_smoothers_numpy(rng: np.random.Generator) -> None:
    n = 6
    state, hist = np.zeros((6, n, 3)), np.full((2, n, 3), np.nan)
    pos, acc, jerk, prev = state[0], state[2], state[3], state[4]
    for _ in range(random_count(200)):
        for x in (acc, prev, pos):
            x[:] = rng.normal(size=(n, 3))
        nom = rng.normal(size=(n, 3))
        dev, worst = kernels.finish_tick(state, 5e-4, hist, 1, nom, True, 1)
        ref = np.sqrt(np.einsum("ij,ij->i", pos - nom, pos - nom))
        assert _rel_close(jerk, (acc - prev) / 5e-4)
        assert np.array_equal(hist[1], nom)
        assert worst == int(np.argmax(ref)) and _close(dev, float(ref[worst]))
        assert kernels.finish_tick(state, 5e-4, hist, 0, nom, False, 0) == (-1.0, 0)   # NaN: none
        assert np.all(np.isnan(hist[0]))
    assert kernels.all_finite(np.zeros(3), np.ones((2, 3)), np.zeros(1))
    assert not kernels.all_finite(np.zeros(3), np.array([[1.0, np.inf]]), np.zeros(1))


def test_nominal_with_clearance_is_the_copy_then_with_clearance(rng: np.random.Generator) -> None:
    n = 6
    out, ref = [np.empty((n, 3)) for _ in range(3)], [np.empty((n, 3)) for _ in range(3)]
    for _ in range(random_count(200)):
        swing = rng.uniform(size=n) < 0.5
        lift, td = rng.uniform(-3.0, 0.0, n), rng.uniform(0.0, 3.0, n)
        t, d, tr = rng.uniform(-1.0, 1.0), rng.uniform(0.05, 0.5), rng.uniform(0.05, 0.3)
        nominal = [rng.normal(size=(n, 3)) for _ in range(3)]
        kept = [x.copy() for x in nominal]
        kernels.nominal_with_clearance(t, swing, lift, td, 0.01, d, tr, *nominal, *out)
        for r, x in zip(ref, nominal, strict=True):
            r[:] = x
        kernels.with_clearance(t, swing, lift, td, 0.01, d, tr, *ref)
        assert all(np.array_equal(a, b) for a, b in zip(out, ref, strict=True))     # the same operations
        assert all(np.array_equal(a, b) for a, b in zip(nominal, kept, strict=True))  # the nominal is only read


def test_one_period_tick_is_its_steps_in_order(rng: np.random.Generator) -> None:
    """The fused smoother tick: previous acceleration, finite check, one_period_segments, finish_tick."""
    n = 6
    limits = np.array([[0.5, 0.5, 0.4], [2.0, 2.0, 3.0], [30.0, 30.0, 40.0]])
    asked = 0
    for _ in range(random_count(200)):
        state = np.zeros((6, n, 3))
        for j, s in enumerate((0.01, 0.3, 1.0)):
            state[j] = rng.normal(size=(n, 3)) * s
        state[5] = rng.uniform(-0.5, 0.5, (n, 3)) * limits[1]
        p = state[0] + rng.normal(size=(n, 3)) * rng.choice([1e-7, 1e-3])      # near: shortcuts; far: Ruckig
        v = rng.uniform(-1.1, 1.1, (n, 3)) * limits[0]
        a = rng.uniform(-1.1, 1.1, (n, 3)) * limits[1]
        have = bool(rng.integers(2))
        ref_state, hist, ref_hist = state.copy(), np.full((1, n, 3), np.nan), np.full((1, n, 3), np.nan)
        blocks = (np.zeros((5, n, 3)), np.zeros((3, n), dtype=bool), np.zeros((2, n), dtype=np.int64))
        ref_blocks = tuple(b.copy() for b in blocks)
        got = kernels.one_period_tick(state, p, v, a, have, 5e-4, limits, 60.0, *blocks, 5e-4, hist, 0, 0)
        ref_state[4] = ref_state[2]
        counts = kernels.one_period_segments(ref_state, p, v, a, have, 5e-4, limits, 60.0, *ref_blocks)
        ref_state[5] = a
        dev = kernels.finish_tick(ref_state, 5e-4, ref_hist, 0, p, True, 0) if counts[0] == 0 else (-1.0, 0)
        assert got == (True, *counts, *dev)
        assert np.array_equal(state, ref_state, equal_nan=True) and np.array_equal(hist, ref_hist, equal_nan=True)
        assert all(np.array_equal(x, y) for x, y in zip(blocks, ref_blocks, strict=True))
        asked += counts[0] > 0
    assert 0 < asked < random_count(200)             # both ends drawn: all shortcuts, and feet left to Ruckig
    bad = np.zeros((n, 3))
    bad[2, 1] = np.nan
    state = np.zeros((6, n, 3))
    state[2] = 1.0
    blocks = (np.zeros((5, n, 3)), np.zeros((3, n), dtype=bool), np.zeros((2, n), dtype=np.int64))
    assert kernels.one_period_tick(state, bad, bad, bad, False, 5e-4, limits, 60.0, *blocks, 5e-4,
                                   np.zeros((1, n, 3)), 0, 0)[0] is False
    assert np.all(state[4] == 1.0)                   # the previous acceleration is kept before the check
