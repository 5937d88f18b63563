"""The compiled kernels of legs/kernels.py against plain numpy references, on seeded random poses.

Each reference below is the numpy form of the maths (the code the kernels replaced); agreement
is asserted to 1e-12 relative to the size of the reference (max-norm), i.e. round-off.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from legs import kernels
from legs.config import GRAVITY_MPS2, LegConfig
from legs.kinematics import Kinematics
from legs.model import LegModel
from legs.mpc import MpcConfig, VelocityMpc
from legs.rotation import exp_so3, rpy_rate_matrix, rpy_to_matrix, skew
from tests.conftest import random_count, random_workspace_poses

REL = 1e-12
TS = 5e-4


def close(a: np.ndarray, b: np.ndarray, rel: float = REL) -> bool:
    """Max |a - b| <= rel max |b| (max-norm relative agreement)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and float(np.max(np.abs(a - b))) <= rel * max(float(np.max(np.abs(b))), 1e-300)


# ---- numpy references ---------------------------------------------------------------------
def ref_ik(kin: Kinematics, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rho = kin.platform_m @ rot.T
    legs = pos + rho - kin.base_m
    lengths = np.linalg.norm(legs, axis=1)
    return lengths, legs / lengths[:, None], rho


def ref_jacobian(unit: np.ndarray, rho: np.ndarray) -> np.ndarray:
    return np.vstack([unit.T, np.cross(rho, unit).T])


def ref_fk(kin: Kinematics, lengths_m: np.ndarray, pos: np.ndarray, rot: np.ndarray, iterations: int):
    for _ in range(iterations):
        lengths, unit, rho = ref_ik(kin, pos, rot)
        step = np.linalg.solve(ref_jacobian(unit, rho).T, lengths_m - lengths)
        pos, rot = pos + step[:3], exp_so3(step[3:]) @ rot
    return pos, rot


def ref_model(model: LegModel, jac: np.ndarray, rot: np.ndarray, omega: np.ndarray, wrench: np.ndarray | None):
    j_body = model._j_body
    jt = jac.T
    jt_inv = np.linalg.inv(jt)
    i_n = rot @ j_body @ rot.T
    i_n_inv = rot @ np.linalg.inv(j_body) @ rot.T
    a_s = np.eye(6)
    a_s[3:, 3:] -= TS * i_n_inv @ skew(omega) @ i_n
    minv = np.zeros((6, 6))
    minv[:3, :3] = np.eye(3) / model.mass_kg
    minv[3:, 3:] = i_n_inv
    v = np.array([0.0, 0.0, -GRAVITY_MPS2, 0.0, 0.0, 0.0])
    if wrench is not None:
        v = v + minv @ wrench
    return jt @ a_s @ jt_inv, TS * jt @ minv @ jac, TS * jt, v


def ref_condense(mpc: VelocityMpc, a, b, bv, v_total, u_prev, x, y_ref):
    """The condensed QP written out: Theta from the stacked prediction, then P, q, A's rows, l, u."""
    n, p, m, us, ys = mpc._n, mpc._p, mpc._m, mpc._us, mpc._ys
    cfg = mpc.config
    w = b @ u_prev + bv @ v_total
    powers = [np.linalg.matrix_power(a, j) for j in range(p + 1)]
    sums = [sum((powers[k] for k in range(j)), np.zeros((n, n))) for j in range(p + 1)]
    free = np.array([powers[i + 1] @ x + sums[i + 1] @ w for i in range(p)])
    theta = np.zeros((n * p, n * m))
    for i in range(p):
        for l_ in range(m):
            if i + 1 > l_:
                theta[n * i: n * (i + 1), n * l_: n * (l_ + 1)] = sums[i + 1 - l_] @ b * (us / ys)
    qd = np.diag(np.full(n * p, cfg.output_weight))
    p_mat = 2.0 * theta.T @ qd @ theta + 2.0 * cfg.input_rate_weight * np.eye(n * m)
    q = 2.0 * theta.T @ qd @ ((free - y_ref).ravel() / ys)
    ny = n * mpc._n_yc
    return free, theta, p_mat, q, theta[:ny], 1.0 - free.ravel()[:ny] / ys, -1.0 - free.ravel()[:ny] / ys


# ---- tests --------------------------------------------------------------------------------
@pytest.fixture
def kin(leg: LegConfig) -> Kinematics:
    return Kinematics(leg)


def test_ik_and_jacobian(kin: Kinematics, leg: LegConfig, rng: np.random.Generator) -> None:
    for pose in random_workspace_poses(leg, rng, random_count(200)):
        pos, rot = pose[:3].copy(), rpy_to_matrix(*pose[3:])
        ik = kin.inverse_rt(pos, rot)
        lengths, unit, rho = ref_ik(kin, pos, rot)
        assert close(ik.lengths_m, lengths) and close(ik.unit, unit) and close(ik.rho_m, rho)
        assert close(kin.jacobian(ik), ref_jacobian(unit, rho))
        out = np.empty((3, 3))
        kernels.rpy_to_matrix(*pose[3:], out)
        assert close(out, rot)


def test_fk_newton_steps_match_the_reference(kin: Kinematics, leg: LegConfig, rng: np.random.Generator) -> None:
    """From a perturbed guess: the same Newton iterates, and the converged pose of the true lengths."""
    for pose in random_workspace_poses(leg, rng, random_count(100)):
        lengths_m = ref_ik(kin, pose[:3], rpy_to_matrix(*pose[3:]))[0]
        guess = pose + rng.normal(size=6) * np.array([3e-3, 3e-3, 3e-3, 1e-2, 1e-2, 1e-2])
        g_pos, g_rot = guess[:3].copy(), rpy_to_matrix(*guess[3:])
        for iterations in (1, 2):
            fk = kin.forward_rt(lengths_m, g_pos, g_rot, tol_m=0.0, max_iterations=iterations)
            r_pos, r_rot = ref_fk(kin, lengths_m, g_pos, g_rot, iterations)
            assert close(fk.ik.position_m, r_pos) and close(fk.ik.rotation, r_rot)
        fk = kin.forward_rt(lengths_m, g_pos, g_rot)
        assert fk.converged and np.max(np.abs(fk.pose - pose)) <= 1e-9


def test_solve_inverse_condition(rng: np.random.Generator) -> None:
    for _ in range(random_count(200)):
        a = rng.normal(size=(6, 6))
        rhs = rng.normal(size=6)
        x, inv = np.empty(6), np.empty((6, 6))
        assert kernels.solve(a, rhs, x, np.empty((6, 7))) and kernels.inverse(a, inv, np.empty((6, 12)))
        ref_inv = np.linalg.inv(a)
        cond = np.linalg.cond(a, 1)
        # the forward error of any backward-stable solve is ~ cond * eps: scale the bound by it
        assert close(x, np.linalg.solve(a, rhs), REL * max(1.0, cond / 1e3))
        assert close(inv, ref_inv, REL * max(1.0, cond / 1e3))
        assert math.isclose(kernels.condition_1norm(a, ref_inv), cond, rel_tol=REL)
    singular = np.eye(6)
    singular[:, 5] = singular[:, 4]
    assert not kernels.solve(singular.T, np.ones(6), np.empty(6), np.empty((6, 7)))
    assert not kernels.inverse(singular.T, np.empty((6, 6)), np.empty((6, 12)))


@pytest.mark.parametrize("with_wrench", [False, True])
def test_leg_model(kin: Kinematics, leg: LegConfig, rng: np.random.Generator, with_wrench: bool) -> None:
    model = LegModel(leg, TS, actuator_masses=True)
    for pose in random_workspace_poses(leg, rng, random_count(100)):
        ik = kin.inverse(pose)
        jac = ref_jacobian(ik.unit, ik.rho_m)
        omega = rng.normal(size=3) * 2.0
        wrench = rng.normal(size=6) * 100.0 if with_wrench else None
        ss = model.build(jac, ik.rotation, omega, external_wrench_n=wrench)
        a, b, bv, v = ref_model(model, jac, ik.rotation, omega, wrench)
        assert close(ss.a, a) and close(ss.b, b) and close(ss.bv, bv) and close(ss.v, v)
        assert close(ss.jacobian_t_inv, np.linalg.inv(jac.T), REL * max(1.0, ss.condition / 1e3))


@pytest.mark.parametrize("constraint_steps", [2, None])
def test_condensing(kin: Kinematics, leg: LegConfig, rng: np.random.Generator, constraint_steps: int | None) -> None:
    mpc = VelocityMpc(leg, MpcConfig(output_constraint_steps=constraint_steps), TS)
    model = LegModel(leg, TS)
    n, m = mpc._n, mpc._m
    for pose in random_workspace_poses(leg, rng, random_count(50)):
        ik = kin.inverse(pose)
        ss = model.build(kin.jacobian(ik), ik.rotation, rng.normal(size=3) * 2.0)
        v_total = ss.v + rng.normal(size=6)
        u_prev = rng.uniform(-leg.thrust_limit_n, leg.thrust_limit_n, 6)
        x = rng.normal(size=6) * 0.2
        y_ref = rng.normal(size=(mpc._p, 6)) * 0.3
        kernels.condense(ss.a, ss.b, ss.bv, v_total, u_prev, x, y_ref, m, mpc._n_yc, mpc._us, mpc._ys,
                         mpc._qdiag, mpc._rdiag, mpc.config.slack_weight, mpc._theta_idx, mpc._ap, mpc._g,
                         mpc._theta, mpc._p_dense, mpc._a_dense, mpc._r_u, mpc._r_yhi, mpc._r_ylo, mpc._q,
                         mpc._l, mpc._u, mpc._free)
        free, theta, p_mat, q, a_rows, u_hi, l_lo = ref_condense(mpc, ss.a, ss.b, ss.bv, v_total, u_prev, x, y_ref)
        assert close(mpc._free, free) and close(mpc._theta, theta)
        assert close(np.triu(mpc._p_dense[: n * m, : n * m]), np.triu(p_mat))
        assert mpc._p_dense[-1, -1] == 2.0 * mpc.config.slack_weight
        assert close(mpc._q[: n * m], q)
        assert close(mpc._a_dense[mpc._r_yhi: mpc._r_ylo, : n * m], a_rows)
        assert close(mpc._a_dense[mpc._r_ylo: mpc._r_eps, : n * m], a_rows)
        assert close(mpc._u[mpc._r_yhi: mpc._r_ylo], u_hi) and close(mpc._l[mpc._r_ylo: mpc._r_eps], l_lo)
        us = mpc._us
        assert close(mpc._l[mpc._r_u: mpc._r_yhi], np.tile((-us - u_prev) / us, m))
        assert close(mpc._u[mpc._r_u: mpc._r_yhi], np.tile((us - u_prev) / us, m))
        p_x = np.empty(mpc._p_rows.size)
        kernels.gather(mpc._p_dense, mpc._p_rows, mpc._p_cols, p_x)
        assert np.array_equal(p_x, mpc._p_dense[mpc._p_rows, mpc._p_cols])


def test_observer_and_move(rng: np.random.Generator) -> None:
    for _ in range(random_count(100)):
        jt_inv, b = rng.normal(size=(6, 6)), rng.normal(size=(6, 6)) * 1e-4
        x, x_pred, d = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
        got = d.copy()
        kernels.observe_disturbance(jt_inv, x, x_pred, TS, 0.2, got)
        assert close(got, d + 0.2 * (jt_inv @ (x - x_pred)) / TS)
        du, u_prev, free0 = rng.normal(size=13), rng.uniform(-700, 700, 6), rng.normal(size=6)
        thrust, pred = np.empty(6), np.empty(6)
        kernels.apply_move(du, u_prev, 700.0, free0, b, thrust, pred)
        ref = np.clip(u_prev + du[:6] * 700.0, -700.0, 700.0)
        assert close(thrust, ref) and close(pred, free0 + b @ (ref - u_prev))


def test_measure_and_position_reference(kin: Kinematics, leg: LegConfig, rng: np.random.Generator) -> None:
    """The controller's fused steps against their numpy composition."""
    n = leg.n_actuators
    for pose in random_workspace_poses(leg, rng, random_count(50)):
        lengths_m = ref_ik(kin, pose[:3], rpy_to_matrix(*pose[3:]))[0]
        rates = rng.normal(size=6) * 0.1
        pos = pose[:3] + rng.normal(size=3) * 1e-4
        rot = exp_so3(rng.normal(size=3) * 1e-4) @ rpy_to_matrix(*pose[3:])
        xi = rng.normal(size=6) * 0.1
        # tolerance inf: converged at the advanced guess itself (the Newton steps are tested above)
        r_pos, r_rot = pos + TS * xi[:3], exp_so3(TS * xi[3:]) @ rot
        lengths, unit, rho = ref_ik(kin, r_pos, r_rot)
        jt_inv_ref = np.linalg.inv(ref_jacobian(unit, rho).T)
        buf = [np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty((6, n))]
        p_, r_, x_, jt_inv = pos.copy(), rot.copy(), xi.copy(), np.empty((6, 6))
        code, its, _, ok = kernels.measure(kin.base_m, kin.platform_m, lengths_m, rates, TS, math.inf, 8,
                                           p_, r_, x_, *buf, jt_inv)
        assert code == kernels.FK_CONVERGED and its == 0 and ok
        # and a failed FK leaves the estimate untouched
        p2, r2, x2 = pos.copy(), rot.copy(), xi.copy()
        code, _, _, _ = kernels.measure(kin.base_m, kin.platform_m, lengths_m, rates, TS, 0.0, 1, p2, r2, x2,
                                        *[np.empty_like(b) for b in buf], np.empty((6, 6)))
        assert code == kernels.FK_MAX_ITERATIONS
        assert np.array_equal(p2, pos) and np.array_equal(r2, rot) and np.array_equal(x2, xi)
        assert close(p_, r_pos) and close(r_, r_rot) and close(buf[0], lengths)
        assert close(jt_inv, jt_inv_ref, REL * 10) and close(x_, jt_inv_ref @ rates, REL * 10)
        # outer loop
        pose_d = pose + rng.normal(size=6) * 1e-3
        rate = rng.normal(size=6) * 0.1
        prev = rng.normal(size=n) * 0.01
        lengths_d, unit_d, rho_d = ref_ik(kin, pose_d[:3], rpy_to_matrix(*pose_d[3:]))
        twist = np.concatenate([rate[:3], rpy_rate_matrix(*pose_d[3:]) @ rate[3:]])
        ldot_ref = ref_jacobian(unit_d, rho_d).T @ twist
        out = [np.empty(3), np.empty((3, 3)), np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty((6, n)),
               np.empty(n), np.empty(n), np.empty((5, n))]
        kernels.position_reference(kin.base_m, kin.platform_m, pose_d, rate, lengths_m, 240.0, True, True, True,
                                   prev, *out)
        assert close(out[2], lengths_d) and close(out[6], ldot_ref)
        # Kp (l_d - l) cancels digits: compared from the kernel's own l_d (checked just above)
        y_now_ref = 240.0 * (out[2] - lengths_m) + ldot_ref
        change = ldot_ref - prev
        assert close(out[7], y_now_ref) and close(out[8], y_now_ref + np.arange(5.0)[:, None] * change + change)


def test_dense_qp_solves_and_checks_the_bounds(rng: np.random.Generator) -> None:
    """The unconstrained minimiser against numpy's solve of P z = -q, and its bound check against numpy's.

    Random block-diagonal P (moves block plus one slack entry) with a condition number near 10, so
    that two backward-stable solves agree to round-off (1e-12 relative); bounds drawn at least 1e-3
    from A z (met or violated, never within round-off of equality).
    """
    nm, nz, rows = 12, 13, 49
    chol, z = np.empty((nm, nm)), np.empty(nz)
    met = violated = 0
    for _ in range(random_count(50)):
        m = rng.normal(size=(nm, nm))
        p = np.zeros((nz, nz))
        p[:nm, :nm] = m @ m.T / nm + np.eye(nm)
        p[nm, nm] = rng.uniform(0.5, 2.0)
        q = rng.normal(size=nz)
        a = rng.normal(size=(rows, nz))
        expected = np.linalg.solve(p, -q)
        az = a @ expected
        margin = rng.uniform(1e-3, 1.0, rows)
        lo, hi = az - margin, az + margin
        if rng.uniform() < 0.5:                       # one bound violated
            r = int(rng.integers(rows))
            hi[r] = az[r] - margin[r]
            lo[r] = hi[r] - 1.0
        feasible = bool(np.all((lo <= az) & (az <= hi)))
        got = kernels.dense_qp(np.triu(p), q, a, lo, hi, nm, z, chol)
        assert got == feasible
        assert close(z, expected)
        assert close(np.tril(chol), np.linalg.cholesky(p[:nm, :nm]))
        met += feasible
        violated += not feasible
    assert met > 0 and violated > 0
    # an indefinite moves block is refused (no minimiser), and a NaN never passes the bound check
    p = np.eye(nz)
    p[3, 3] = -1.0
    assert not kernels.dense_qp(p, np.ones(nz), np.eye(nz), -np.full(nz, 10.0), np.full(nz, 10.0), nm, z, chol)
    q = np.ones(nz)
    q[0] = math.nan
    assert not kernels.dense_qp(np.eye(nz), q, np.eye(nz), -np.full(nz, 10.0), np.full(nz, 10.0), nm, z, chol)
