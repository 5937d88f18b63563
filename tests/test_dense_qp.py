"""The MPC's dense path: the QP's unconstrained minimiser answers a cycle only when it meets every bound.

For a convex QP a feasible unconstrained minimiser is the optimum, so the dense path must agree
with OSQP (the solver of record) to OSQP's own tolerance where no bound is active, and must be
refused where one is. Problems are the MPC's own: condensed by :class:`legs.mpc.VelocityMpc`
from random leg models, read back from its workspace after a cycle.
"""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from legs import kernels
from legs.config import LegConfig
from legs.kinematics import Kinematics
from legs.model import LegModel
from legs.mpc import DENSE_STATUS, QP_PATH_DENSE, QP_PATH_NONE, QP_PATH_OSQP, MpcConfig, VelocityMpc, qp_path
from tests.conftest import random_count, random_workspace_poses

TS = 5e-4


def _model(leg: LegConfig, rng: np.random.Generator):
    kin = Kinematics(leg)
    ik = kin.inverse(random_workspace_poses(leg, rng, 1)[0])
    return LegModel(leg, TS).build(kin.jacobian(ik), ik.rotation, rng.normal(size=3) * 0.1)


def _gentle(mpc: VelocityMpc, leg: LegConfig, rng: np.random.Generator):
    """A cycle near the hold thrusts with a small reference: no bound active (the dense path's case).

    Poses whose hold thrusts are within half the thrust limit (away from the thrust box).
    """
    while True:
        model = _model(leg, rng)
        hold = np.linalg.solve(model.b, -model.bv @ model.v)
        if np.max(np.abs(hold)) < 0.5 * leg.thrust_limit_n:
            break
    mpc.reset(hold + rng.normal(size=6) * 20.0)
    return model, rng.normal(size=6) * 0.002, np.tile(rng.normal(size=6) * 0.002, (mpc._p, 1))


def _hard(mpc: VelocityMpc, leg: LegConfig, rng: np.random.Generator):
    """A cycle whose reference needs more than one rate limit of thrust change: a bound is active."""
    model = _model(leg, rng)
    mpc.reset(np.linalg.solve(model.b, -model.bv @ model.v))
    return model, np.zeros(6), np.tile(rng.choice([-1.0, 1.0], 6) * 0.3, (mpc._p, 1))


def _qp(mpc: VelocityMpc) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The last cycle's QP from the MPC's workspace: full P, q, dense A, l, u."""
    up = np.triu(mpc._p_dense)
    return up + np.triu(up, 1).T, mpc._q.copy(), mpc._a_dense.copy(), mpc._l.copy(), mpc._u.copy()


def _osqp(p, q, a, lo, hi, **settings):  # noqa: ANN001, ANN003, ANN202 - numpy arrays, OSQP settings
    solver = osqp.OSQP()
    solver.setup(sp.csc_matrix(np.triu(p)), q, sp.csc_matrix(a), lo, hi, verbose=False, **settings)
    return solver.solve(raise_error=False)


def test_the_dense_path_is_osqps_optimum_where_no_bound_is_active(leg: LegConfig, rng: np.random.Generator) -> None:
    """Against OSQP polished at 1e-10, and against OSQP at the controller's own settings.

    Strong convexity bounds the distance of any point x to the unconstrained minimiser x*:
    |x - x*|_2 <= |P x + q|_2 / lambda_min(P). OSQP's answer, put in that bound, must contain the
    dense answer (plus the dense solve's own round-off, cond(P) 1e-16 |z|): an exact statement of
    "the same optimum to OSQP's accuracy", whatever P's conditioning (cond ~1e8 here: R = 1e-4
    against Q = 1 in normalised units). At the controller's eps_abs = eps_rel = 1e-6, the dense
    answer passes OSQP's own termination test (primal residual 0, dual residual |P z + q|_inf <=
    eps_abs + eps_rel max(|P z|_inf, |q|_inf)) and its cost is no higher than OSQP's answer's.
    """
    cfg = MpcConfig()
    mpc = VelocityMpc(leg, cfg, TS)
    checked = 0
    for _ in range(random_count(30)):
        model, x, y_ref = _gentle(mpc, leg, rng)
        u_before = mpc.u_prev.copy()
        res = mpc.update(model, x, y_ref)
        assert res.ok and res.status == DENSE_STATUS and res.iterations == 0
        z = mpc._z_last.copy()
        p, q, a, lo, hi = _qp(mpc)
        eig = np.linalg.eigvalsh(p)
        cond = eig[-1] / eig[0]
        # polished: the reduced KKT system of the (empty) active set, refined
        ref = _osqp(p, q, a, lo, hi, eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=100000)
        assert ref.info.status == "solved" and ref.info.status_polish == 1
        bound = np.linalg.norm(p @ ref.x + q) / eig[0] + 1e-16 * cond * np.linalg.norm(z)
        assert np.linalg.norm(ref.x - z) <= bound
        # the controller's settings: the dense answer is a point OSQP itself would accept, and no worse
        own = _osqp(p, q, a, lo, hi, eps_abs=cfg.osqp_eps_abs, eps_rel=cfg.osqp_eps_rel, polishing=False,
                    max_iter=cfg.osqp_max_iter, check_termination=5)
        assert own.info.status == "solved"
        az = a @ z
        assert np.all(lo <= az) and np.all(az <= hi)
        dual = np.max(np.abs(p @ z + q))
        assert dual <= cfg.osqp_eps_abs + cfg.osqp_eps_rel * max(np.max(np.abs(p @ z)), np.max(np.abs(q)))

        def cost(v: np.ndarray) -> float:
            return 0.5 * v @ p @ v + q @ v

        assert cost(z) <= cost(own.x) + 1e-15 * abs(cost(z))
        # the applied thrust is the dense first move's (within the thrust box: no clipping)
        assert np.allclose(res.thrust_n, u_before + z[:6] * leg.thrust_limit_n, rtol=0.0, atol=1e-9)
        checked += 1
    assert checked == random_count(30) and mpc.dense_steps == 1 and mpc.osqp_steps == 0   # reset every cycle


def test_the_dense_path_is_refused_when_a_bound_is_active(leg: LegConfig, rng: np.random.Generator) -> None:
    """A reference the rate limit cannot follow: the unconstrained minimiser breaks a bound, OSQP answers,
    and OSQP's optimum sits on a bound (a rate or thrust row at its limit, to OSQP's tolerance).
    """
    cfg = MpcConfig(osqp_max_iter=4000)
    mpc = VelocityMpc(leg, cfg, TS)
    nm = mpc._n * mpc._m
    for _ in range(random_count(20)):
        model, x, y_ref = _hard(mpc, leg, rng)
        res = mpc.update(model, x, y_ref)
        assert res.ok and res.status == "solved" and res.iterations > 0
        p, q, a, lo, hi = _qp(mpc)
        unconstrained = np.linalg.solve(p, -q)
        au = a @ unconstrained
        assert np.any((au < lo) | (au > hi))                 # why the dense path was refused
        z, chol = np.empty(nm + 1), np.empty((nm, nm))
        assert not kernels.dense_qp(np.triu(p), q, a, lo, hi, nm, z, chol)
        sol = _osqp(p, q, a, lo, hi, eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=100000).x
        az = a @ sol
        tol = 1e-6                                           # well above the 1e-9 solve, far below the bounds' 0.47
        at_bound = (np.abs(az - lo) <= tol) | (np.abs(az - hi) <= tol)
        assert np.any(at_bound[: 2 * nm])                    # a rate or thrust row is active
        assert mpc.dense_steps == 0 and mpc.osqp_steps == 1


def test_the_path_counts_add_up_to_the_cycles(leg: LegConfig, rng: np.random.Generator) -> None:
    """Mixed cycles without resets (OSQP warm started after dense cycles): every cycle counted once."""
    mpc = VelocityMpc(leg, MpcConfig(osqp_max_iter=4000), TS)
    model, x, y_ref = _gentle(mpc, leg, rng)
    start = mpc.u_prev.copy()
    statuses = []
    for k in range(random_count(60)):
        if k % 3 == 2:
            y = np.tile(rng.choice([-1.0, 1.0], 6) * 0.3, (mpc._p, 1))   # a bound active
        else:
            y = y_ref
            mpc.u_prev = start.copy()          # back near the hold thrusts (no reset: warm start kept)
        res = mpc.update(model, x, y)
        statuses.append(res.status)
        assert res.ok
    dense = sum(s == DENSE_STATUS for s in statuses)
    assert mpc.dense_steps == dense and mpc.osqp_steps == len(statuses) - dense
    assert mpc.dense_steps + mpc.osqp_steps == mpc.cycles == len(statuses)
    assert 0 < dense < len(statuses)
    assert mpc.failures == 0


def test_qp_path_reads_the_status() -> None:
    assert qp_path(DENSE_STATUS) == QP_PATH_DENSE
    for osqp_status in ("solved", "solved inaccurate", "fallback:maximum iterations reached",
                        "fallback:primal infeasible"):
        assert qp_path(osqp_status) == QP_PATH_OSQP, osqp_status
    for other in ("pi", "pi-tuned", "fk:diverged", "missed", ""):
        assert qp_path(other) == QP_PATH_NONE, other


@pytest.mark.parametrize("velocity_loop", ["mpc", "pi"])
def test_the_leg_controller_reports_its_qp_paths(leg: LegConfig, velocity_loop: str) -> None:
    from legs.controller import ControllerConfig, LegController
    from legs.interfaces import LegReference, LegSensors

    ctl = LegController(leg, ControllerConfig(velocity_loop=velocity_loop))
    pose = leg.neutral_pose()
    lengths = ctl.kin.inverse(pose).lengths_m
    ctl.reset(0.0, LegSensors(0.0, lengths, np.zeros(6)))
    for k in range(10):
        cmd = ctl.update(k * TS, LegReference(pose), LegSensors(k * TS, lengths, np.zeros(6)))
    dense, solved = ctl.qp_steps
    if velocity_loop == "mpc":
        assert dense + solved == 10 and cmd.status in (DENSE_STATUS, "solved")
    else:
        assert (dense, solved) == (0, 0)
