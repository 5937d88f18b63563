"""Compiled kernels of the leg's hot loop: IK, J_p, FK Newton, 6x6 solves, model, MPC condensing, dense QP.

The one implementation of this maths: :class:`legs.kinematics.Kinematics`,
:class:`legs.model.LegModel`, :class:`legs.mpc.VelocityMpc` and
:class:`legs.controller.LegController` call these kernels (no second numpy path);
tests/test_kernels.py checks each against plain numpy on seeded random poses. :mod:`legs.cycle`
composes them into one compiled call per controller cycle.

Plain loops compiled by numba (``cache=True``: compiled once per machine, then loaded),
IEEE arithmetic (no fastmath), so every run on a machine gives the same bits. Outputs are
written into arrays the caller owns (allocated once at setup in the control loop).

Shapes: per-actuator rows ``(n, 3)`` (row i = actuator i), poses as in :mod:`legs.kinematics`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FK_CONVERGED, FK_DIVERGED, FK_MAX_ITERATIONS, FK_SINGULAR = 0, 1, 2, 3
"""Status codes of :func:`forward` (mapped to :class:`legs.kinematics.FKStatus`)."""


# ---- small dense linear algebra -----------------------------------------------------------
@njit(cache=True)
def _pivot(work: np.ndarray, k: int, n: int, j0: int, j1: int) -> bool:
    """Partial pivoting of column ``k``; False on an exactly zero pivot.

    The row of the largest ``|work[i, k]|``, ``i >= k``, is swapped into row ``k`` (columns ``j0:j1``).
    """
    piv, big = k, abs(work[k, k])
    for i in range(k + 1, n):
        v = abs(work[i, k])
        if v > big:
            piv, big = i, v
    if big == 0.0:
        return False
    if piv != k:
        for j in range(j0, j1):
            t = work[k, j]
            work[k, j] = work[piv, j]
            work[piv, j] = t
    return True


@njit(cache=True)
def solve(a: np.ndarray, rhs: np.ndarray, out: np.ndarray, work: np.ndarray) -> bool:
    """Solve a x = rhs ``(n, n)``, ``(n,)`` by LU with partial pivoting into ``out``.

    ``work`` ``(n, n + 1)`` is scratch. Returns False (``out`` undefined) on an exactly zero
    pivot, the case in which LAPACK's gesv (numpy.linalg.solve) reports a singular matrix.
    """
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = a[i, j]
        work[i, n] = rhs[i]
    for k in range(n):
        if not _pivot(work, k, n, k, n + 1):
            return False
        inv_p = 1.0 / work[k, k]
        for i in range(k + 1, n):
            f = work[i, k] * inv_p
            if f != 0.0:
                for j in range(k + 1, n + 1):
                    work[i, j] -= f * work[k, j]
    for i in range(n - 1, -1, -1):
        s = work[i, n]
        for j in range(i + 1, n):
            s -= work[i, j] * out[j]
        out[i] = s / work[i, i]
    return True


@njit(cache=True)
def inverse(a: np.ndarray, out: np.ndarray, work: np.ndarray) -> bool:
    """Inverse of ``a`` ``(n, n)`` into ``out`` by Gauss-Jordan with partial pivoting.

    ``work`` ``(n, 2 n)`` is scratch. Returns False on an exactly zero pivot (numpy.linalg.inv
    raises LinAlgError there).
    """
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = a[i, j]
            work[i, n + j] = 1.0 if i == j else 0.0
    for k in range(n):
        if not _pivot(work, k, n, 0, 2 * n):
            return False
        inv_p = 1.0 / work[k, k]
        for j in range(2 * n):
            work[k, j] *= inv_p
        for i in range(n):
            if i != k:
                f = work[i, k]
                if f != 0.0:
                    for j in range(2 * n):
                        work[i, j] -= f * work[k, j]
    for i in range(n):
        for j in range(n):
            out[i, j] = work[i, n + j]
    return True


@njit(cache=True)
def condition_1norm(m: np.ndarray, m_inv: np.ndarray) -> float:
    """1-norm condition number ||M||_1 ||M^-1||_1 ``(n, n)`` (NaN propagates)."""
    n = m.shape[0]
    c1 = -1.0
    c2 = -1.0
    for j in range(n):
        s1 = 0.0
        s2 = 0.0
        for i in range(n):
            s1 += abs(m[i, j])
            s2 += abs(m_inv[i, j])
        if not s1 <= c1:
            c1 = s1
        if not s2 <= c2:
            c2 = s2
    return c1 * c2


# ---- rotations ------------------------------------------------------------------------------
@njit(cache=True)
def exp_so3(x: float, y: float, z: float, out: np.ndarray) -> None:
    """Rodrigues' formula into ``out`` ``(3, 3)``: the rotation of the vector (x, y, z) (rad)."""
    t2 = x * x + y * y + z * z
    if t2 < 1e-12:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0          # Taylor: sin t / t, (1 - cos t) / t^2
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    out[0, 0] = 1.0 + b * (x * x - t2)
    out[0, 1] = b * x * y - a * z
    out[0, 2] = b * x * z + a * y
    out[1, 0] = b * x * y + a * z
    out[1, 1] = 1.0 + b * (y * y - t2)
    out[1, 2] = b * y * z - a * x
    out[2, 0] = b * x * z - a * y
    out[2, 1] = b * y * z + a * x
    out[2, 2] = 1.0 + b * (z * z - t2)


@njit(cache=True)
def rpy_to_matrix(roll: float, pitch: float, yaw: float, out: np.ndarray) -> None:
    """R = Rz(yaw) Ry(pitch) Rx(roll) into ``out`` ``(3, 3)``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    out[0, 0] = cp * cy
    out[0, 1] = sr * sp * cy - cr * sy
    out[0, 2] = cr * sp * cy + sr * sy
    out[1, 0] = cp * sy
    out[1, 1] = sr * sp * sy + cr * cy
    out[1, 2] = cr * sp * sy - sr * cy
    out[2, 0] = -sp
    out[2, 1] = sr * cp
    out[2, 2] = cr * cp


@njit(cache=True)
def matmul3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """Out = a @ b for ``(3, 3)`` matrices (``out`` must not alias ``a`` or ``b``)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


# ---- kinematics -----------------------------------------------------------------------------
@njit(cache=True)
def inverse_kinematics(base: np.ndarray, platform: np.ndarray, pos: np.ndarray, rot: np.ndarray,
                       lengths: np.ndarray, unit: np.ndarray, rho: np.ndarray) -> None:
    """IK: rho_i = R b_i, legs l_i = r + rho_i - a_i, lengths |l_i|, unit n_i = l_i / |l_i|."""
    for i in range(base.shape[0]):
        lx = 0.0
        for c in range(3):
            rc = platform[i, 0] * rot[c, 0] + platform[i, 1] * rot[c, 1] + platform[i, 2] * rot[c, 2]
            rho[i, c] = rc
            unit[i, c] = pos[c] + rc - base[i, c]
        lx = unit[i, 0] * unit[i, 0] + unit[i, 1] * unit[i, 1] + unit[i, 2] * unit[i, 2]
        s = math.sqrt(lx)
        lengths[i] = s
        for c in range(3):
            unit[i, c] = unit[i, c] / s


@njit(cache=True)
def jacobian(unit: np.ndarray, rho: np.ndarray, jac: np.ndarray) -> None:
    """J_p ``(6, n)`` = [n_i; rho_i x n_i] column by actuator."""
    for i in range(unit.shape[0]):
        jac[0, i] = unit[i, 0]
        jac[1, i] = unit[i, 1]
        jac[2, i] = unit[i, 2]
        jac[3, i] = rho[i, 1] * unit[i, 2] - rho[i, 2] * unit[i, 1]
        jac[4, i] = rho[i, 2] * unit[i, 0] - rho[i, 0] * unit[i, 2]
        jac[5, i] = rho[i, 0] * unit[i, 1] - rho[i, 1] * unit[i, 0]


@njit(cache=True)
def forward_kinematics(base: np.ndarray, platform: np.ndarray, lengths_meas: np.ndarray, pos: np.ndarray,
                       rot: np.ndarray, tol_m: float, max_iterations: int, lengths: np.ndarray, unit: np.ndarray,
                       rho: np.ndarray, jac: np.ndarray) -> tuple[int, int, float]:
    """FK by Newton on SO(3): J_p^T [dr; dphi] = l_meas - l(r, R); r += dr, R = exp(dphi) R.

    ``pos`` ``(3,)`` and ``rot`` ``(3, 3)`` hold the warm start and are advanced in place; on
    return the IK buffers (lengths, unit, rho) and ``jac`` (scratch) belong to the returned
    pose. Returns (status code, iterations, max |l - l_meas|) as
    :meth:`legs.kinematics.Kinematics.forward_rt` documents.
    """
    n = base.shape[0]
    residual = np.empty(n)
    step = np.empty(n)
    jt = np.empty((n, n))
    work = np.empty((n, n + 1))
    e = np.empty((3, 3))
    rot_new = np.empty((3, 3))
    prev = math.inf
    err = math.inf
    for it in range(max_iterations + 1):
        inverse_kinematics(base, platform, pos, rot, lengths, unit, rho)
        err = 0.0
        nan = False
        for i in range(n):
            r = lengths_meas[i] - lengths[i]
            residual[i] = r
            v = abs(r)
            if v != v:
                nan = True
            elif v > err:
                err = v
        if nan:
            err = math.nan
        if err <= tol_m:
            return FK_CONVERGED, it, err
        if it == max_iterations:
            break
        if not math.isfinite(err) or (it >= 3 and err > 10.0 * prev):
            return FK_DIVERGED, it, err
        prev = err
        jacobian(unit, rho, jac)
        for i in range(n):
            for j in range(n):
                jt[i, j] = jac[j, i]
        if not solve(jt, residual, step, work):
            return FK_SINGULAR, it, err
        for c in range(3):
            pos[c] = pos[c] + step[c]
        exp_so3(step[3], step[4], step[5], e)
        matmul3(e, rot, rot_new)
        rot[:, :] = rot_new
    return FK_MAX_ITERATIONS, max_iterations, err


@njit(cache=True)
def workspace_violation(lengths: np.ndarray, unit: np.ndarray, rot: np.ndarray, length_min_m: float,
                        length_max_m: float, cos_base: float, cos_platform: float) -> tuple[int, int, float]:
    """The first workspace violation as (kind, actuator, value).

    Kind 0 none, 1 stroke low, 2 stroke high, 3 base cone, 4 platform cone (value: the length, or
    the cosine of the angle).

    Checked in that order, as :meth:`legs.kinematics.Kinematics.check_workspace` reports them.
    """
    n = lengths.shape[0]
    for i in range(n):
        if lengths[i] < length_min_m:
            return 1, i, lengths[i]
    for i in range(n):
        if lengths[i] > length_max_m:
            return 2, i, lengths[i]
    for i in range(n):
        c = -unit[i, 2]
        if c < cos_base:
            return 3, i, c
    for i in range(n):
        c = -(unit[i, 0] * rot[0, 2] + unit[i, 1] * rot[1, 2] + unit[i, 2] * rot[2, 2])
        if c < cos_platform:
            return 4, i, c
    return 0, -1, 0.0


# ---- model ----------------------------------------------------------------------------------
@njit(cache=True)
def leg_model(jac: np.ndarray, jt_inv: np.ndarray, rot: np.ndarray, omega: np.ndarray, j_body: np.ndarray,
              j_body_inv: np.ndarray, mass_kg: float, ts: float, v_nominal: np.ndarray, wrench: np.ndarray,
              has_wrench: bool, a: np.ndarray, b: np.ndarray, bv: np.ndarray, v: np.ndarray) -> None:
    """The discrete leg model of :class:`legs.model.LegModel` into a, b, bv ``(6, 6)`` and v ``(6,)``.

    A_sk = J^T A_s J^-T, A_s = blockdiag(I3, I3 - Ts I_N^-1 Omega I_N), B_sk = Ts J^T M_p^-1 J,
    B_vk = Ts J^T, v = [g; 0] (+ [F / m; I_N^-1 tau] of a measured wrench).
    """
    n = jac.shape[1]
    tmp = np.empty((3, 3))
    i_n = np.empty((3, 3))
    i_n_inv = np.empty((3, 3))
    om = np.empty((3, 3))
    k = np.empty((3, 3))
    # I_N = R J R^T, I_N^-1 = R J^-1 R^T
    matmul3(rot, j_body, tmp)
    for i in range(3):
        for j in range(3):
            i_n[i, j] = tmp[i, 0] * rot[j, 0] + tmp[i, 1] * rot[j, 1] + tmp[i, 2] * rot[j, 2]
    matmul3(rot, j_body_inv, tmp)
    for i in range(3):
        for j in range(3):
            i_n_inv[i, j] = tmp[i, 0] * rot[j, 0] + tmp[i, 1] * rot[j, 1] + tmp[i, 2] * rot[j, 2]
    # K = (Ts I_N^-1) Omega I_N
    wx, wy, wz = omega[0], omega[1], omega[2]
    om[0, 0], om[0, 1], om[0, 2] = 0.0, -wz, wy
    om[1, 0], om[1, 1], om[1, 2] = wz, 0.0, -wx
    om[2, 0], om[2, 1], om[2, 2] = -wy, wx, 0.0
    for i in range(3):
        for j in range(3):
            k[i, j] = ts * i_n_inv[i, j]
    matmul3(k, om, tmp)
    matmul3(tmp, i_n, k)
    # J^T A_s: the first three rows of A_s are the identity's, the last three I - K
    jta = np.empty((n, 6))
    for i in range(n):
        for j in range(3):
            jta[i, j] = jac[j, i]
        for j in range(3):
            s = 0.0
            for q in range(3):
                s += jac[3 + q, i] * ((1.0 if q == j else 0.0) - k[q, j])
            jta[i, 3 + j] = s
    for i in range(n):
        for j in range(n):
            s = 0.0
            for q in range(6):
                s += jta[i, q] * jt_inv[q, j]
            a[i, j] = s
    # M_p^-1 J: [J_top / m; I_N^-1 J_bottom]
    minv_j = np.empty((6, n))
    for j in range(n):
        for q in range(3):
            minv_j[q, j] = jac[q, j] / mass_kg
            minv_j[3 + q, j] = i_n_inv[q, 0] * jac[3, j] + i_n_inv[q, 1] * jac[4, j] + i_n_inv[q, 2] * jac[5, j]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for q in range(6):
                s += jac[q, i] * minv_j[q, j]
            b[i, j] = ts * s
        for q in range(6):
            bv[i, q] = ts * jac[q, i]
    for q in range(6):
        v[q] = v_nominal[q]
    if has_wrench:
        for q in range(3):
            v[q] = v[q] + wrench[q] / mass_kg
            v[3 + q] = v[3 + q] + (i_n_inv[q, 0] * wrench[3] + i_n_inv[q, 1] * wrench[4] + i_n_inv[q, 2] * wrench[5])


# ---- MPC condensing -------------------------------------------------------------------------
@njit(cache=True)
def condense(a: np.ndarray, b: np.ndarray, bv: np.ndarray, v_total: np.ndarray, u_prev: np.ndarray, x: np.ndarray,
             y_ref: np.ndarray, m: int, n_yc: int, us: float, ys: float, qdiag: np.ndarray, rdiag: np.ndarray,
             slack_weight: float, theta_idx: np.ndarray, ap: np.ndarray, g: np.ndarray, theta: np.ndarray,
             pd: np.ndarray, ad: np.ndarray, r_u: int, r_yhi: int, r_ylo: int, q: np.ndarray, l: np.ndarray,  # noqa: E741 - OSQP's name
             u: np.ndarray, free: np.ndarray) -> None:
    """Condense the MPC of :class:`legs.mpc.VelocityMpc` into its QP's dense P, A and q, l, u.

    With w = B u_prev + B_v v_total, ap[j] = A^j and g[j] = sum_{k<j} A^k: free response
    free[i] = A^{i+1} x + g[i+1] w ``(p, n)``, Theta blocks (i, l) = g[i + 1 - l] B us / ys,
    P = 2 Theta^T Q Theta + 2 R (upper block, and the slack's 2 rho), q = 2 Theta^T Q
    (free - y_ref) / ys; the soft output rows of A = Theta (first n_yc steps) with bounds
    1 - free / ys and -1 - free / ys; thrust-box rows (-us - u_prev) / us .. (us - u_prev) / us.
    ``ap[0]`` must be the identity and ``g[0]`` zero (set at setup, never written here).
    """
    n = a.shape[0]
    p = y_ref.shape[0]
    nm = n * m
    w = np.empty(n)
    for r in range(n):
        s1 = 0.0
        s2 = 0.0
        for t in range(n):
            s1 += b[r, t] * u_prev[t]
            s2 += bv[r, t] * v_total[t]
        w[r] = s1 + s2
    for j in range(1, p + 1):
        for r in range(n):
            for c in range(n):
                s = 0.0
                for t in range(n):
                    s += a[r, t] * ap[j - 1, t, c]
                ap[j, r, c] = s
                g[j, r, c] = g[j - 1, r, c] + ap[j - 1, r, c]
    for i in range(p):
        for r in range(n):
            s1 = 0.0
            s2 = 0.0
            for t in range(n):
                s1 += ap[i + 1, r, t] * x[t]
                s2 += g[i + 1, r, t] * w[t]
            free[i, r] = s1 + s2
    scale = us / ys
    # Theta (n p, n m) from the blocks g[j] B scale (each product g[j] B scale formed once)
    bs = np.empty((n, n))
    for t in range(n):
        for c in range(n):
            bs[t, c] = b[t, c] * scale
    gb = np.empty((p + 1, n, n))
    for j in range(1, p + 1):
        for r in range(n):
            for c in range(n):
                s = 0.0
                for t in range(n):
                    s += g[j, r, t] * bs[t, c]
                gb[j, r, c] = s
    for i in range(p):
        for l_ in range(m):
            j = theta_idx[i, l_]
            for r in range(n):
                for c in range(n):
                    theta[n * i + r, n * l_ + c] = gb[j, r, c] if j > 0 else 0.0
    npr = n * p
    tq = np.empty((npr, nm))                  # Q Theta (Q diagonal)
    for t in range(npr):
        for c in range(nm):
            tq[t, c] = theta[t, c] * qdiag[t]
    err = np.empty(npr)
    for t in range(npr):
        err[t] = (free[t // n, t % n] - y_ref[t // n, t % n]) / ys
    for r in range(nm):
        for c in range(r, nm):
            s = 0.0
            for t in range(npr):
                s += theta[t, r] * tq[t, c]
            pd[r, c] = 2.0 * s + (2.0 * rdiag[r] if r == c else 0.0)
        s = 0.0
        for t in range(npr):
            s += tq[t, r] * err[t]
        q[r] = 2.0 * s
    pd[nm, nm] = 2.0 * slack_weight
    for i in range(m):
        for c in range(n):
            l[r_u + n * i + c] = (-us - u_prev[c]) / us
            u[r_u + n * i + c] = (us - u_prev[c]) / us
    ny = n * n_yc
    for t in range(ny):
        for c in range(nm):
            ad[r_yhi + t, c] = theta[t, c]
            ad[r_ylo + t, c] = theta[t, c]
        f = free[t // n, t % n] / ys
        u[r_yhi + t] = 1.0 - f
        l[r_ylo + t] = -1.0 - f


@njit(cache=True)
def dense_qp(pd: np.ndarray, q: np.ndarray, ad: np.ndarray, l: np.ndarray, u: np.ndarray, nm: int,  # noqa: E741
             z: np.ndarray, chol: np.ndarray) -> bool:
    """The condensed QP's unconstrained minimiser, and whether it satisfies every bound.

    The QP is min 0.5 z^T P z + q^T z s.t. l <= A z <= u with P ``(nz, nz)`` given by its upper
    triangle ``pd`` and block diagonal: the first ``nm`` rows and columns (the input moves) and
    the slack's own diagonal entry. The minimiser without constraints solves P z = -q: a
    Cholesky factorisation of the moves' block into ``chol`` ``(nm, nm)`` (lower), the slack
    z = -q / P. Written into ``z`` ``(nz,)``. Returns True when P's moves block is positive
    definite and l <= A z <= u holds for every row of the dense ``ad`` ``(rows, nz)`` (no
    tolerance: a bound met with equality counts as met, any violation or NaN as not). Then ``z``
    is the QP's optimum: for a convex QP a feasible unconstrained minimiser is optimal, with all
    multipliers zero. False: the caller solves the QP with its constraints.
    """
    nz = z.shape[0]
    # Cholesky P_uu = L L^T from the upper triangle (P[i, j] = pd[j, i] for i > j)
    for j in range(nm):
        s = pd[j, j]
        for k in range(j):
            s -= chol[j, k] * chol[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        chol[j, j] = d
        for i in range(j + 1, nm):
            t = pd[j, i]
            for k in range(j):
                t -= chol[i, k] * chol[j, k]
            chol[i, j] = t / d
    # L w = -q, then L^T z = w
    for i in range(nm):
        s = -q[i]
        for k in range(i):
            s -= chol[i, k] * z[k]
        z[i] = s / chol[i, i]
    for i in range(nm - 1, -1, -1):
        s = z[i]
        for k in range(i + 1, nm):
            s -= chol[k, i] * z[k]
        z[i] = s / chol[i, i]
    for i in range(nm, nz):
        if not pd[i, i] > 0.0:
            return False
        z[i] = -q[i] / pd[i, i]
    for r in range(ad.shape[0]):
        s = 0.0
        for c in range(nz):
            s += ad[r, c] * z[c]
        if not (l[r] <= s and s <= u[r]):
            return False
    return True


@njit(cache=True)
def gather(dense: np.ndarray, rows: np.ndarray, cols: np.ndarray, out: np.ndarray) -> None:
    """out[k] = dense[rows[k], cols[k]]: a matrix's values in its fixed (CSC) pattern."""
    for k in range(rows.shape[0]):
        out[k] = dense[rows[k], cols[k]]


@njit(cache=True)
def observe_disturbance(jt_inv_prev: np.ndarray, x: np.ndarray, x_pred: np.ndarray, ts: float, gain: float,
                        disturbance: np.ndarray) -> None:
    """Offset-free estimate, in place: d += gain J_p^-T (x - x_pred) / Ts (the previous cycle's J_p)."""
    n = x.shape[0]
    residual = np.empty(n)
    for i in range(n):
        residual[i] = x[i] - x_pred[i]
    for r in range(jt_inv_prev.shape[0]):
        s = 0.0
        for t in range(n):
            s += jt_inv_prev[r, t] * residual[t]
        disturbance[r] = disturbance[r] + gain * (s / ts)


@njit(cache=True)
def apply_move(du_normalised: np.ndarray, u_prev: np.ndarray, us: float, free0: np.ndarray, b: np.ndarray,
               thrust: np.ndarray, x_pred: np.ndarray) -> None:
    """Thrust = clip(u_prev + du us, -us, us); x_pred = free0 + B (thrust - u_prev), the next residual's base."""
    n = u_prev.shape[0]
    for i in range(n):
        t = u_prev[i] + du_normalised[i] * us
        thrust[i] = min(max(t, -us), us)
    for r in range(n):
        s = 0.0
        for t in range(n):
            s += b[r, t] * (thrust[t] - u_prev[t])
        x_pred[r] = free0[r] + s


@njit(cache=True)
def measure(base: np.ndarray, platform: np.ndarray, lengths_meas: np.ndarray, rates: np.ndarray, ts: float,
            tol_m: float, max_iterations: int, pos: np.ndarray, rot: np.ndarray, xi: np.ndarray,
            lengths: np.ndarray, unit: np.ndarray, rho: np.ndarray, jac: np.ndarray,
            jt_inv: np.ndarray) -> tuple[int, int, float, bool]:
    """The controller's state estimate: FK warm-started at pose + Ts xi, J_p, J_p^-T, xi = J_p^-T ldot.

    ``pos`` ``(3,)``, ``rot`` ``(3, 3)`` and ``xi`` ``(6,)`` are the estimate, overwritten only when
    FK converges and J_p^T is invertible. Returns (FK status code, FK iterations, FK residual,
    J_p^T invertible).
    """
    n = lengths_meas.shape[0]
    p = np.empty(3)
    r = np.empty((3, 3))
    e = np.empty((3, 3))
    for c in range(3):
        p[c] = pos[c] + ts * xi[c]
    exp_so3(ts * xi[3], ts * xi[4], ts * xi[5], e)
    matmul3(e, rot, r)
    code, it, err = forward_kinematics(base, platform, lengths_meas, p, r, tol_m, max_iterations, lengths, unit,
                                       rho, jac)
    if code != FK_CONVERGED:
        return code, it, err, True
    jacobian(unit, rho, jac)
    jt = np.empty((6, n))
    for i in range(6):
        for j in range(n):
            jt[j, i] = jac[i, j]
    if not inverse(jt, jt_inv, np.empty((n, 2 * n))):
        return code, it, err, False
    for c in range(3):
        pos[c] = p[c]
        for j in range(3):
            rot[c, j] = r[c, j]
    for i in range(6):
        s = 0.0
        for t in range(n):
            s += jt_inv[i, t] * rates[t]
        xi[i] = s
    return code, it, err, True


@njit(cache=True)
def position_reference(base: np.ndarray, platform: np.ndarray, pose_d: np.ndarray, pose_rate: np.ndarray,
                       lengths_meas: np.ndarray, kp_per_s: float, feedforward: bool, preview: bool,
                       has_prev: bool, ldot_d_prev: np.ndarray, pos_d: np.ndarray, rot_d: np.ndarray,
                       lengths_d: np.ndarray, unit_d: np.ndarray, rho_d: np.ndarray, jac_d: np.ndarray,
                       ldot_d: np.ndarray, y_now: np.ndarray, y_ref: np.ndarray) -> None:
    """The outer loop: IK of the desired pose, y = Kp (l_d - l) + dl_d/dt over the horizon ``(p, n)``.

    dl_d/dt = J_p(pose_d)^T [rate_xyz; E(rpy) rate_rpy]; with ``preview`` and a previous
    dl_d/dt, y_ref[i] = y_now + i change + change (change: the last step's change of dl_d/dt),
    else y_ref[i] = y_now. ``ldot_d`` is written only with ``feedforward``.
    """
    n = lengths_meas.shape[0]
    for c in range(3):
        pos_d[c] = pose_d[c]
    rpy_to_matrix(pose_d[3], pose_d[4], pose_d[5], rot_d)
    inverse_kinematics(base, platform, pos_d, rot_d, lengths_d, unit_d, rho_d)
    for i in range(n):
        y_now[i] = kp_per_s * (lengths_d[i] - lengths_meas[i])
    p = y_ref.shape[0]
    if not feedforward:
        for k in range(p):
            for i in range(n):
                y_ref[k, i] = y_now[i]
        return
    jacobian(unit_d, rho_d, jac_d)
    # omega = E(rpy) rpy_rate with E = [[cp cy, -sy, 0], [cp sy, cy, 0], [-sp, 0, 1]] (legs.rotation)
    cp, sp = math.cos(pose_d[4]), math.sin(pose_d[4])
    cy, sy = math.cos(pose_d[5]), math.sin(pose_d[5])
    twist = np.empty(6)
    twist[0], twist[1], twist[2] = pose_rate[0], pose_rate[1], pose_rate[2]
    twist[3] = cp * cy * pose_rate[3] + (-sy) * pose_rate[4] + 0.0 * pose_rate[5]
    twist[4] = cp * sy * pose_rate[3] + cy * pose_rate[4] + 0.0 * pose_rate[5]
    twist[5] = (-sp) * pose_rate[3] + 0.0 * pose_rate[4] + 1.0 * pose_rate[5]
    for i in range(n):
        s = 0.0
        for t in range(6):
            s += jac_d[t, i] * twist[t]
        ldot_d[i] = s
        y_now[i] = y_now[i] + s
    for k in range(p):
        for i in range(n):
            if preview and has_prev:
                change = ldot_d[i] - ldot_d_prev[i]
                y_ref[k, i] = (y_now[i] + k * change) + change
            else:
                y_ref[k, i] = y_now[i]


@njit(cache=True)
def matrix_to_rpy(rot: np.ndarray, out: np.ndarray) -> None:
    """[roll, pitch, yaw] of R into ``out`` ``(3,)``, as :func:`legs.rotation.matrix_to_rpy`."""
    out[1] = math.asin(max(-1.0, min(1.0, -rot[2, 0])))
    out[0] = math.atan2(rot[2, 1], rot[2, 2])
    out[2] = math.atan2(rot[1, 0], rot[0, 0])


@njit(cache=True)
def predict(a: np.ndarray, b: np.ndarray, bv: np.ndarray, v: np.ndarray, dv: np.ndarray, x: np.ndarray,
            u: np.ndarray, out: np.ndarray) -> None:
    """One-step prediction out = A x + B u + B_v (v + dv) ``(n,)``, as :meth:`legs.model.LegStateSpace.predict`."""
    n = x.shape[0]
    for r in range(n):
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        for t in range(n):
            s1 += a[r, t] * x[t]
            s2 += b[r, t] * u[t]
        for t in range(bv.shape[1]):
            s3 += bv[r, t] * (v[t] + dv[t])
        out[r] = (s1 + s2) + s3
