"""The MPC velocity loop: constraints honoured, failures caught, offset-free behaviour."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from legs.config import LegConfig
from legs.errors import ConfigError
from legs.kinematics import Kinematics
from legs.model import LegModel, LegStateSpace
from legs.mpc import MpcConfig, VelocityMpc
from tests.conftest import random_count, random_workspace_poses

TS = 5e-4


def _random_problem(leg: LegConfig, rng: np.random.Generator):
    kin = Kinematics(leg)
    pose = random_workspace_poses(leg, rng, 1)[0]
    ik = kin.inverse(pose)
    model = LegModel(leg, TS).build(kin.jacobian(ik), ik.rotation, rng.normal(size=3))
    x = rng.normal(size=6) * 0.2
    y_ref = np.tile(rng.normal(size=6) * 0.3, (5, 1))
    return model, x, y_ref


@pytest.mark.parametrize("rate_limit_n", [700.0, 50.0])
def test_every_constraint_is_respected(leg: LegConfig, rng: np.random.Generator, rate_limit_n: float) -> None:
    cfg = MpcConfig(thrust_rate_limit_n=rate_limit_n, osqp_max_iter=4000)
    mpc = VelocityMpc(leg, cfg, TS)
    # numerical slack: OSQP meets constraints to eps_abs (1e-6 normalised = 7e-4 N)
    tol_n = 10 * cfg.osqp_eps_abs * leg.thrust_limit_n
    for _ in range(random_count(100)):
        model, x, y_ref = _random_problem(leg, rng)
        u_prev = rng.uniform(-leg.thrust_limit_n, leg.thrust_limit_n, 6)
        mpc.reset(u_prev)
        res = mpc.update(model, x, y_ref)
        assert np.all(np.isfinite(res.thrust_n))
        assert np.all(np.abs(res.thrust_n) <= leg.thrust_limit_n)
        assert np.all(np.abs(res.thrust_n - u_prev) <= rate_limit_n + tol_n)
        if res.ok:
            assert res.slack >= -1e-6


def test_soft_output_bound_uses_the_slack(leg: LegConfig, rng: np.random.Generator) -> None:
    """A reference far above the speed limit: the bound is soft, the slack takes the excess."""
    mpc = VelocityMpc(leg, MpcConfig(osqp_max_iter=4000), TS)
    model, x, _ = _random_problem(leg, rng)
    res = mpc.update(model, np.zeros(6), np.full((5, 6), 3.0 * leg.leg_speed_limit_mps))
    assert res.ok and res.slack > 1e-3


def test_a_failed_solve_never_reaches_the_actuators(leg: LegConfig, rng: np.random.Generator) -> None:
    """With a 1-iteration budget OSQP cannot converge: the status is read, the closed-form
    fallback is applied (within limits) and the failure is counted.
    """
    mpc = VelocityMpc(leg, MpcConfig(osqp_max_iter=1), TS)
    failures = 0
    for _ in range(20):
        model, x, y_ref = _random_problem(leg, rng)
        res = mpc.update(model, x, y_ref)
        if not res.ok:
            failures += 1
            assert res.status.startswith("fallback:")
        assert np.all(np.isfinite(res.thrust_n)) and np.all(np.abs(res.thrust_n) <= leg.thrust_limit_n)
    assert failures > 0 and mpc.failures == failures


def _mpc(leg: LegConfig, cfg: MpcConfig, public_api: bool, thrust_n: np.ndarray | None = None) -> VelocityMpc:
    """A VelocityMpc on OSQP's compiled core (the fast path) or, forced, on osqp.OSQP's public update/solve.

    The fast path is taken only when the compiled solver has every method of ``_OSQP_CORE``;
    asking for one it lacks makes the controller fall back to the public API, as it would on
    an osqp without that core.
    """
    import legs.mpc

    with pytest.MonkeyPatch.context() as mp:
        if public_api:
            mp.setattr(legs.mpc, "_OSQP_CORE", (*legs.mpc._OSQP_CORE, "no_such_core_method"))
        mpc = VelocityMpc(leg, cfg, TS)
        mpc.reset(thrust_n)             # the workspace (and the path) is chosen at every reset
    assert (mpc._core is None) == public_api
    return mpc


def test_the_public_api_path_gives_the_fast_paths_solutions(leg: LegConfig, rng: np.random.Generator) -> None:
    """Random feasible problems, three warm-started cycles each: same status, thrust to solver tolerance."""
    cfg = MpcConfig(osqp_max_iter=4000)
    tol_n = 10 * cfg.osqp_eps_abs * leg.thrust_limit_n
    for _ in range(random_count(20)):
        u_prev = rng.uniform(-leg.thrust_limit_n, leg.thrust_limit_n, 6)
        fast, public = _mpc(leg, cfg, False, u_prev), _mpc(leg, cfg, True, u_prev)
        for _ in range(3):
            model, x, y_ref = _random_problem(leg, rng)
            a, b = fast.update(model, x, y_ref), public.update(model, x, y_ref)
            assert a.ok and b.ok and a.status == b.status == "solved"
            assert np.max(np.abs(a.thrust_n - b.thrust_n)) <= tol_n
            assert abs(a.slack - b.slack) <= 10 * cfg.osqp_eps_abs
    assert fast.failures == public.failures == 0


@pytest.mark.parametrize("public_api", [False, True], ids=["fast", "public-api"])
def test_an_infeasible_qp_gives_a_clear_status_and_is_counted(leg: LegConfig, rng: np.random.Generator,
                                                             public_api: bool) -> None:
    """A last thrust two rate limits beyond the thrust limit (set directly: reset() clips it): reaching
    the thrust box needs a first move of two rate limits, the rate box allows one: no feasible point.
    """
    cfg = MpcConfig(osqp_max_iter=4000)
    mpc = _mpc(leg, cfg, public_api)
    model, x, y_ref = _random_problem(leg, rng)
    mpc.u_prev = np.full(6, leg.thrust_limit_n + 2.0 * cfg.thrust_rate_limit_n)
    res = mpc.update(model, x, y_ref)
    assert not res.ok and res.status == "fallback:primal infeasible" and mpc.failures == 1
    assert np.all(np.isfinite(res.thrust_n)) and np.all(np.abs(res.thrust_n) <= leg.thrust_limit_n)
    model, x, y_ref = _random_problem(leg, rng)   # feasible again: solved, nothing more counted
    res = mpc.update(model, x, y_ref)
    assert res.ok and mpc.failures == 1


def test_unconstrained_first_move_matches_the_closed_form(leg: LegConfig, rng: np.random.Generator) -> None:
    """P = m = 1, no rate weight, bounds inactive: the QP's answer is B^-1 (y_r - A x - B_v v)."""
    cfg = MpcConfig(prediction_horizon=1, control_horizon=1, input_rate_weight=0.0, disturbance_observer=False,
                    output_constraint_steps=None, osqp_eps_abs=1e-9, osqp_eps_rel=1e-9, osqp_max_iter=10000)
    mpc = VelocityMpc(leg, cfg, TS)
    model, _, _ = _random_problem(leg, rng)
    hold = np.linalg.solve(model.b, -model.bv @ model.v)
    mpc.reset(hold)
    x = np.zeros(6)
    y_ref = np.full((1, 6), 0.01)   # needs a few N: far from every bound
    res = mpc.update(model, x, y_ref)
    expected = np.linalg.solve(model.b, y_ref[0] - model.a @ x - model.bv @ model.v)
    assert res.ok
    # the cost is flat in thrust (a thrust error d moves the velocity by only Ts d / m_eff), so
    # compare what the QP minimises: the predicted velocity, to 2e-6 of the 0.5 m/s speed limit
    assert np.max(np.abs(model.b @ (res.thrust_n - expected))) <= 1e-6
    assert np.allclose(res.thrust_n, expected, rtol=1e-3, atol=0.05)


def test_config_errors() -> None:
    with pytest.raises(ConfigError, match=r"control_horizon \(6\) must be <= prediction_horizon \(5\)"):
        MpcConfig(control_horizon=6)
    with pytest.raises(ConfigError, match="prediction_horizon must be an integer >= 1"):
        MpcConfig(prediction_horizon=0)
    with pytest.raises(ConfigError, match="slack_weight must be a finite number > 0"):
        MpcConfig(slack_weight=-1.0)
    with pytest.raises(ConfigError, match="output_constraint_steps"):
        MpcConfig(output_constraint_steps=9)


def test_a_non_finite_external_wrench_is_refused(leg: LegConfig) -> None:
    """A stance leg's measured ground wrench must be finite: NaN would reach the thrusts."""
    from legs.controller import LegController
    from legs.errors import NonFiniteInputError
    from legs.interfaces import LegReference
    from sim.leg_plant import NumpyLegPlant

    plant = NumpyLegPlant(leg)
    sensors = plant.reset(0.0, leg.neutral_pose())
    ctl = LegController(leg, leg_name="leg 2")
    ctl.reset(0.0, sensors)
    wrench = np.array([0.0, 0.0, np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(NonFiniteInputError, match="leg 2: external wrench holds NaN/inf"):
        ctl.update(0.0, LegReference(leg.neutral_pose(), external_wrench_n=wrench), sensors)


TOUCHDOWN_QPS = (
    # (what the cycle was; legs.config.LegConfig() with the terrain scenarios' 1500 N thrust limit)
    "step-down-10, 3.4665 s, leg 0: the first tripod's touchdown on flat ground",
    "rough, 3.1415 s, leg 0: an early touchdown 5.9 mm above the aimed ground, the wheel bounced",
    "rough, 3.4725 s, leg 4: the first tripod's load transfer",
)
"""MPC cycles recorded on the terrain walks (realistic sensors, 400 kg) that reached OSQP: the model
(A, B, B_v, v + the disturbance estimate), the measured velocities, the reference and the last thrust
(tests/data/touchdown_qps.npz, index k of each ``name_k``)."""


@pytest.mark.parametrize("k", range(len(TOUCHDOWN_QPS)), ids=[t.split(":")[0] for t in TOUCHDOWN_QPS])
def test_touchdown_qps_converge_within_the_iteration_cap(k: int) -> None:
    """At an impact the thrust moves sit at their rate bound and the moves block of P has a condition of
    about 1.2e4: from a cold start OSQP needs 425-735 iterations to its own 1e-6 convergence on these
    cycles. The default cap (1000) lets it converge; the former 200 stopped it and the fallback ran.
    """
    leg = LegConfig(thrust_limit_n=1500.0)
    with np.load(Path(__file__).parent / "data" / "touchdown_qps.npz") as data:
        a, b, bv, v, x, y_ref, u_prev = (data[f"{name}_{k}"] for name in ("a", "b", "bv", "v", "x", "y_ref", "u_prev"))
    model = LegStateSpace(a, b, bv, v, np.eye(6), 1.0, np.eye(6))
    cfg = MpcConfig()
    results = {}
    for cap in (200, cfg.osqp_max_iter):
        mpc = VelocityMpc(leg, MpcConfig(osqp_max_iter=cap), TS)
        mpc.reset(u_prev)
        results[cap] = mpc.update(model, x, y_ref, observe=False)
    old, res = results[200], results[cfg.osqp_max_iter]
    assert old.status == "fallback:maximum iterations reached"
    assert res.ok and res.status == "solved" and 200 < res.iterations < cfg.osqp_max_iter
    # the QP's bounds, to OSQP's tolerance (eps_abs 1e-6 of the normalised thrust, 10 times for slack)
    tol_n = 10 * cfg.osqp_eps_abs * leg.thrust_limit_n
    assert np.all(np.abs(res.thrust_n) <= leg.thrust_limit_n)
    assert np.all(np.abs(res.thrust_n - u_prev) <= cfg.thrust_rate_limit_n + tol_n)
    # a bound is active (why the cycle reached OSQP): some move at the rate limit
    assert np.max(np.abs(res.thrust_n - u_prev)) == pytest.approx(cfg.thrust_rate_limit_n, abs=tol_n)
