"""The leg controller's cycle as one compiled call: its flat workspaces and the kernels that run a cycle.

:func:`leg_cycle` is the whole of :meth:`legs.controller.LegController.update` but OSQP and the PI
loop (state estimate, position loop, model, commands in flight, the MPC to its dense path), and
:func:`mpc_cycle` the MPC's part of it for :meth:`legs.mpc.VelocityMpc.update`. They compose the
small kernels of :mod:`legs.kernels` (the same arithmetic, so the same bits as calling those one by
one) on arrays that live in one flat float64 buffer per controller and per MPC, whose layouts are
written once here (:func:`leg_views`, :func:`mpc_views`; the Python side takes its views from the
same functions at setup). Settings, state and counters are small integer and float arrays indexed
by the constants below. A numba call costs about 0.1 us per argument: one call per cycle instead
of eight is most of the gain.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from legs.kernels import (
    FK_CONVERGED,
    apply_move,
    condense,
    condition_1norm,
    dense_qp,
    leg_model,
    matrix_to_rpy,
    measure,
    observe_disturbance,
    position_reference,
    predict,
    workspace_violation,
)

# ---- the MPC's workspace and cycle ----------------------------------------------------------
MS_X_PRED, MS_PREV, MS_WARM_FROM_DENSE, MS_CYCLES, MS_DENSE, MS_OSQP, MS_FAILURES = 0, 1, 2, 3, 4, 5, 6
"""Indices of an MPC's integer state: x_pred valid, the previous cycle's J_p^-T valid, OSQP to be
warm started from the last dense answer, cycles, dense-path cycles, OSQP cycles, fallbacks."""
MS_SIZE = 7
MP_US, MP_YS, MP_SLACK, MP_GAIN, MP_TS = 0, 1, 2, 3, 4
"""Indices of an MPC's float settings: thrust and speed normalisation, slack weight, observer gain, Ts."""
MI_M, MI_NYC, MI_RU, MI_RYHI, MI_RYLO, MI_OBSERVER, MI_ROWS = 0, 1, 2, 3, 4, 5, 6
"""Indices of an MPC's integer settings: m, output-constrained steps, the row offsets of the thrust,
upper and lower output rows, the disturbance observer on, the constraint rows."""


@njit(cache=True)
def mpc_size(n: int, p: int, m: int, n_rows: int) -> int:
    """Length of the flat workspace of :func:`mpc_views`."""
    nm = n * m
    nz = nm + 1
    return (2 * (p + 1) * n * n + n * p * nm + nz * nz + n_rows * nz + nz + 2 * n_rows + p * n + n * p + nm
            + 2 * nz + nm * nm + 3 * n + 2 * 6 + 6 * n + 1)


@njit(cache=True)
def mpc_views(w: np.ndarray, n: int, p: int, m: int, n_rows: int):  # noqa: ANN201 - a tuple of views
    """The MPC's arrays as views of its flat workspace ``w`` (layout written once, here).

    Returns (ap (p+1, n, n), g (p+1, n, n), theta (n p, n m), pd (nz, nz), ad (rows, nz), q (nz,),
    l (rows,), u (rows,), free (p, n), qdiag (n p,), rdiag (n m,), z_try (nz,), z_last (nz,),
    chol (n m, n m), u_prev (n,), thrust (n,), x_pred (n,), disturbance (6,), v_total (6,),
    jt_prev (6, n), last_osqp_us (1,)).
    """
    nm = n * m
    nz = nm + 1
    o = 0
    ap = w[o:o + (p + 1) * n * n].reshape((p + 1, n, n))
    o += (p + 1) * n * n
    g = w[o:o + (p + 1) * n * n].reshape((p + 1, n, n))
    o += (p + 1) * n * n
    theta = w[o:o + n * p * nm].reshape((n * p, nm))
    o += n * p * nm
    pd = w[o:o + nz * nz].reshape((nz, nz))
    o += nz * nz
    ad = w[o:o + n_rows * nz].reshape((n_rows, nz))
    o += n_rows * nz
    q = w[o:o + nz]
    o += nz
    lo = w[o:o + n_rows]
    o += n_rows
    hi = w[o:o + n_rows]
    o += n_rows
    free = w[o:o + p * n].reshape((p, n))
    o += p * n
    qdiag = w[o:o + n * p]
    o += n * p
    rdiag = w[o:o + nm]
    o += nm
    z_try = w[o:o + nz]
    o += nz
    z_last = w[o:o + nz]
    o += nz
    chol = w[o:o + nm * nm].reshape((nm, nm))
    o += nm * nm
    u_prev = w[o:o + n]
    o += n
    thrust = w[o:o + n]
    o += n
    x_pred = w[o:o + n]
    o += n
    disturbance = w[o:o + 6]
    o += 6
    v_total = w[o:o + 6]
    o += 6
    jt_prev = w[o:o + 6 * n].reshape((6, n))
    o += 6 * n
    last_osqp_us = w[o:o + 1]
    return (ap, g, theta, pd, ad, q, lo, hi, free, qdiag, rdiag, z_try, z_last, chol, u_prev, thrust, x_pred,
            disturbance, v_total, jt_prev, last_osqp_us)


@njit(cache=True)
def mpc_cycle(mpar: np.ndarray, mipar: np.ndarray, mstate: np.ndarray, w: np.ndarray, theta_idx: np.ndarray,
              a: np.ndarray, b: np.ndarray, bv: np.ndarray, v: np.ndarray, jt_inv: np.ndarray, x: np.ndarray,
              y_ref: np.ndarray, observe: bool) -> bool:
    """One MPC cycle up to the QP (observer, condensing, the dense path); True when that answered it.

    The disturbance estimate is updated from the last one-step residual (with ``observe``, the
    observer on and a previous prediction), v_total = v + d, the QP condensed (:func:`condense`)
    and its unconstrained minimiser tried (:func:`dense_qp`). When that meets every bound the
    cycle is done here: thrust = clip(u_prev + du), the next prediction, u_prev, J_p^-T of this
    cycle and the counters are written. False: the QP (P, q, A, l, u in the workspace) goes to
    OSQP (the caller, :meth:`legs.mpc.VelocityMpc._finish_osqp`).
    """
    n = x.shape[0]
    p = y_ref.shape[0]
    m = mipar[MI_M]
    (ap, g, theta, pd, ad, q, lo, hi, free, qdiag, rdiag, z_try, z_last, chol, u_prev, thrust, x_pred,
     disturbance, v_total, jt_prev, last_osqp_us) = mpc_views(w, n, p, m, mipar[MI_ROWS])
    ts = mpar[MP_TS]
    mstate[MS_CYCLES] += 1
    if observe and mipar[MI_OBSERVER] != 0 and mstate[MS_X_PRED] != 0 and mstate[MS_PREV] != 0:
        observe_disturbance(jt_prev, x, x_pred, ts, mpar[MP_GAIN], disturbance)
    for i in range(6):
        v_total[i] = v[i] + disturbance[i]
    us = mpar[MP_US]
    condense(a, b, bv, v_total, u_prev, x, y_ref, m, mipar[MI_NYC], us, mpar[MP_YS], qdiag, rdiag,
             mpar[MP_SLACK], theta_idx, ap, g, theta, pd, ad, mipar[MI_RU], mipar[MI_RYHI], mipar[MI_RYLO], q, lo,
             hi, free)
    if not dense_qp(pd, q, ad, lo, hi, n * m, z_try, chol):
        return False
    mstate[MS_DENSE] += 1
    mstate[MS_WARM_FROM_DENSE] = 1
    last_osqp_us[0] = math.nan
    for i in range(z_try.shape[0]):
        z_last[i] = z_try[i]
    apply_move(z_last, u_prev, us, free[0], b, thrust, x_pred)
    mpc_commit(mstate, w, n, p, m, mipar[MI_ROWS], jt_inv)
    return True


@njit(cache=True)
def mpc_commit(mstate: np.ndarray, w: np.ndarray, n: int, p: int, m: int, n_rows: int, jt_inv: np.ndarray) -> None:
    """End of an MPC cycle (either path): u_prev = thrust, the prediction and this cycle's J_p^-T kept."""
    views = mpc_views(w, n, p, m, n_rows)
    u_prev, thrust, jt_prev = views[14], views[15], views[19]
    for i in range(n):
        u_prev[i] = thrust[i]
    for i in range(6):
        for j in range(n):
            jt_prev[i, j] = jt_inv[i, j]
    mstate[MS_X_PRED] = 1
    mstate[MS_PREV] = 1


# ---- one leg controller's cycle -------------------------------------------------------------
LC_OK, LC_OSQP, LC_OUTER, LC_SENSORS, LC_FK, LC_SINGULAR, LC_VELOCITY_REF, LC_POSE_REF, LC_WORKSPACE, \
    LC_WRENCH, LC_CONDITION = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10
"""Return codes of :func:`leg_cycle`: answered by the dense path; the QP goes to OSQP; the outer loop
done (a PI loop runs next); NaN/inf in the sensors; FK did not converge (the hold); J_p singular;
NaN/inf in the velocity reference, the pose reference; the desired pose outside the workspace;
NaN/inf in the wrench; cond(J_p) above the limit."""
CP_TS, CP_FK_TOL, CP_KP, CP_COND, CP_LMIN, CP_LMAX, CP_COS_BASE, CP_COS_PLATFORM, CP_MASS = range(9)
"""Indices of a controller's float settings."""
CI_FK_ITER, CI_FF, CI_PREVIEW, CI_MPC, CI_STANCE_OBS, CI_DELAY, CI_HORIZON = range(7)
"""Indices of a controller's integer settings: FK iterations, feedforward, preview, MPC loop and
stance observer (flags 0 or 1), input delay (ticks), prediction horizon p."""
CS_HAS_PREV, CS_STANCE = 0, 1
"""Indices of a controller's integer state: a previous dl_d/dt, the last cycle's stance."""
IO_FK_CODE, IO_FK_ITER, IO_WS_KIND, IO_WS_ACTUATOR = 0, 1, 2, 3
"""Indices of :func:`leg_cycle`'s integer outputs."""
FO_WS_VALUE, FO_CONDITION = 0, 1
"""Indices of :func:`leg_cycle`'s float outputs."""


@njit(cache=True)
def leg_size(n: int, p: int, delay: int) -> int:
    """Length of the flat workspace of :func:`leg_views`."""
    return 60 + 47 * n + p * n + 2 * n * n + delay * n


@njit(cache=True)
def leg_views(w: np.ndarray, n: int, p: int, delay: int):  # noqa: ANN201 - a tuple of views
    """A leg controller's arrays as views of its flat workspace ``w`` (layout written once, here).

    Returns (base (n, 3), platform (n, 3), pos (3,), rot (3, 3), xi (6,), lengths (n,), unit (n, 3),
    rho (n, 3), jac (6, n), jt_inv (6, n), pos_d (3,), rot_d (3, 3), unit_d (n, 3), rho_d (n, 3),
    jac_d (6, n), ldot_prev (n,), ldot_new (n,), y_ref (p, n), a (n, n), b (n, n), bv (n, 6), v (6,),
    x (n,), in_flight (delay, n), j_body (3, 3), j_body_inv (3, 3), v_nominal (6,), thrust_hold (n,)).
    """
    o = 0
    base = w[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    platform = w[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    pos = w[o:o + 3]
    o += 3
    rot = w[o:o + 9].reshape((3, 3))
    o += 9
    xi = w[o:o + 6]
    o += 6
    lengths = w[o:o + n]
    o += n
    unit = w[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    rho = w[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    jac = w[o:o + 6 * n].reshape((6, n))
    o += 6 * n
    jt_inv = w[o:o + 6 * n].reshape((6, n))
    o += 6 * n
    pos_d = w[o:o + 3]
    o += 3
    rot_d = w[o:o + 9].reshape((3, 3))
    o += 9
    unit_d = w[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    rho_d = w[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    jac_d = w[o:o + 6 * n].reshape((6, n))
    o += 6 * n
    ldot_prev = w[o:o + n]
    o += n
    ldot_new = w[o:o + n]
    o += n
    y_ref = w[o:o + p * n].reshape((p, n))
    o += p * n
    a = w[o:o + n * n].reshape((n, n))
    o += n * n
    b = w[o:o + n * n].reshape((n, n))
    o += n * n
    bv = w[o:o + n * 6].reshape((n, 6))
    o += n * 6
    v = w[o:o + 6]
    o += 6
    x = w[o:o + n]
    o += n
    in_flight = w[o:o + delay * n].reshape((delay, n))
    o += delay * n
    j_body = w[o:o + 9].reshape((3, 3))
    o += 9
    j_body_inv = w[o:o + 9].reshape((3, 3))
    o += 9
    v_nominal = w[o:o + 6]
    o += 6
    thrust_hold = w[o:o + n]
    return (base, platform, pos, rot, xi, lengths, unit, rho, jac, jt_inv, pos_d, rot_d, unit_d, rho_d, jac_d,
            ldot_prev, ldot_new, y_ref, a, b, bv, v, x, in_flight, j_body, j_body_inv, v_nominal, thrust_hold)


@njit(cache=True)
def _all_finite(x: np.ndarray) -> bool:
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@njit(cache=True)
def leg_cycle(cpar: np.ndarray, cipar: np.ndarray, cstate: np.ndarray, w: np.ndarray, lengths_meas: np.ndarray,
              rates: np.ndarray, pose_d: np.ndarray, pose_rate: np.ndarray, velocity_ref: np.ndarray,
              has_velocity_ref: bool, wrench: np.ndarray, has_wrench: bool, out: np.ndarray, iout: np.ndarray,
              fout: np.ndarray, mpar: np.ndarray, mipar: np.ndarray, mstate: np.ndarray, mw: np.ndarray,
              theta_idx: np.ndarray) -> int:
    """One leg controller cycle, FK to thrust, in one call.

    The whole of :meth:`legs.controller.LegController.update` but OSQP and the PI loop.

    State estimate (:func:`measure`), outer loop (a velocity reference, or :func:`position_reference`
    and :func:`workspace_violation` of the desired pose), the model (:func:`condition_1norm`,
    :func:`leg_model`), the commands in flight (:func:`predict`), the MPC to its dense path
    (:func:`mpc_cycle`). ``out`` ``(4, n)`` receives the rows thrust (when answered), the pose
    estimate [x, y, z, roll, pitch, yaw], the length reference and the velocity reference y_now.
    Returns an ``LC_*`` code; ``iout`` and ``fout`` (``IO_*``, ``FO_*``) hold the FK status and
    iterations, the workspace violation and the condition number for the caller's messages.
    """
    n = lengths_meas.shape[0]
    p = cipar[CI_HORIZON]
    (base, platform, pos, rot, xi, lengths, unit, rho, jac, jt_inv, pos_d, rot_d, unit_d, rho_d, jac_d,
     ldot_prev, ldot_new, y_ref, a, b, bv, v, x, in_flight, j_body, j_body_inv, v_nominal,
     thrust_hold) = leg_views(w, n, p, cipar[CI_DELAY])
    if not (_all_finite(lengths_meas) and _all_finite(rates)):
        return LC_SENSORS
    # ---- state estimate
    code, its, err, invertible = measure(base, platform, lengths_meas, rates, cpar[CP_TS], cpar[CP_FK_TOL],
                                         cipar[CI_FK_ITER], pos, rot, xi, lengths, unit, rho, jac, jt_inv)
    iout[IO_FK_CODE] = code
    iout[IO_FK_ITER] = its
    if code != FK_CONVERGED:
        return LC_FK
    if not invertible:
        return LC_SINGULAR
    for c in range(3):
        out[1, c] = pos[c]
    matrix_to_rpy(rot, out[1, 3:6])
    # ---- outer loop
    if has_velocity_ref:
        if not _all_finite(velocity_ref):
            return LC_VELOCITY_REF
        for i in range(n):
            out[2, i] = lengths_meas[i]
            out[3, i] = velocity_ref[i]
        for k in range(p):
            for i in range(n):
                y_ref[k, i] = velocity_ref[i]
    else:
        if not (_all_finite(pose_d) and _all_finite(pose_rate)):
            return LC_POSE_REF
        feedforward = cipar[CI_FF] != 0
        position_reference(base, platform, pose_d, pose_rate, lengths_meas, cpar[CP_KP], feedforward,
                           cipar[CI_PREVIEW] != 0, cstate[CS_HAS_PREV] != 0, ldot_prev, pos_d, rot_d, out[2],
                           unit_d, rho_d, jac_d, ldot_new, out[3], y_ref)
        kind, i_ws, value = workspace_violation(out[2], unit_d, rot_d, cpar[CP_LMIN], cpar[CP_LMAX],
                                                cpar[CP_COS_BASE], cpar[CP_COS_PLATFORM])
        if kind != 0:
            iout[IO_WS_KIND] = kind
            iout[IO_WS_ACTUATOR] = i_ws
            fout[FO_WS_VALUE] = value
            return LC_WORKSPACE
        if feedforward:
            for i in range(n):
                ldot_prev[i] = ldot_new[i]
            cstate[CS_HAS_PREV] = 1
    if cipar[CI_MPC] == 0:
        return LC_OUTER
    # ---- the model and the MPC
    if has_wrench and not _all_finite(wrench):
        return LC_WRENCH
    stance = 1 if has_wrench else 0
    mviews = mpc_views(mw, n, p, mipar[MI_M], mipar[MI_ROWS])
    disturbance = mviews[17]
    if stance != cstate[CS_STANCE]:
        for i in range(6):
            disturbance[i] = 0.0
        mstate[MS_X_PRED] = 0
        cstate[CS_STANCE] = stance
    cond = condition_1norm(jac.T, jt_inv)
    fout[FO_CONDITION] = cond
    if not cond <= cpar[CP_COND]:
        return LC_CONDITION
    leg_model(jac, jt_inv, rot, xi[3:], j_body, j_body_inv, cpar[CP_MASS], cpar[CP_TS], v_nominal,
              wrench if has_wrench else v_nominal, has_wrench, a, b, bv, v)
    for i in range(n):
        x[i] = rates[i]
    delay = cipar[CI_DELAY]
    if delay > 0:
        nxt = np.empty(n)
        for k in range(delay):
            predict(a, b, bv, v, disturbance, x, in_flight[k], nxt)
            for i in range(n):
                x[i] = nxt[i]
    observe = stance == 0 or cipar[CI_STANCE_OBS] != 0
    if not mpc_cycle(mpar, mipar, mstate, mw, theta_idx, a, b, bv, v, jt_inv, x, y_ref, observe):
        return LC_OSQP
    leg_commit(cipar, w, n, p, mviews[15], out)
    return LC_OK


@njit(cache=True)
def leg_commit(cipar: np.ndarray, w: np.ndarray, n: int, p: int, thrust: np.ndarray, out: np.ndarray) -> None:
    """End of a controller cycle with a new thrust: the command's row 0, the hold value, the commands in flight."""
    views = leg_views(w, n, p, cipar[CI_DELAY])
    in_flight, thrust_hold = views[23], views[27]
    for i in range(n):
        out[0, i] = thrust[i]
        thrust_hold[i] = thrust[i]
    delay = cipar[CI_DELAY]
    for k in range(delay - 1):
        for i in range(n):
            in_flight[k, i] = in_flight[k + 1, i]
    if delay > 0:
        for i in range(n):
            in_flight[delay - 1, i] = thrust[i]
