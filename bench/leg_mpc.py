"""Benchmark: one leg's full control step (FK + position loop + model rebuild + QP).

Runs the Table 3 case (pitch sine 0.0873 rad, 2 Hz) in closed loop on the numpy plant and
times every control step of the project's MPC (OSQP set up once, updated in place) and, in
the same run, of the same MPC problem written in cvxpy (solved by OSQP through cvxpy's
parameters), interleaved block by block so that machine noise hits both alike. The cvxpy
side (:class:`CvxpyLegController`) runs the project's step too and then cvxpy's QP on its model,
so its time includes the project's: the ratio printed is a lower bound.

    python bench/leg_mpc.py [--cycles N] [--json]

Needs the bench extra (cvxpy): pip install -e ".[bench]".
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np

from legs.config import LegConfig
from legs.controller import ControllerConfig, LegController
from legs.interfaces import LegCommand, LegReference, LegSensors
from legs.model import LegStateSpace
from legs.mpc import MpcConfig, MpcResult
from sim.leg_plant import NumpyLegPlant


class CvxpyVelocityMpc:
    """The same QP as legs.mpc.VelocityMpc, written in cvxpy with parameters (DPP)."""

    name = "mpc-cvxpy"

    def __init__(self, leg: LegConfig, config: MpcConfig, sample_time_s: float) -> None:
        import cvxpy as cp

        self.cp = cp
        n, p, m = leg.n_actuators, config.prediction_horizon, config.control_horizon
        self.n, self.p, self.m = n, p, m
        us, ys = leg.thrust_limit_n, leg.leg_speed_limit_mps
        self.us, self.ys = us, ys
        self.config = config
        self.a = cp.Parameter((n, n))
        self.b = cp.Parameter((n, n))        # normalised: B us / ys
        self.w = cp.Parameter(n)             # (B u_prev + Bv v) / ys
        self.x0 = cp.Parameter(n)            # x / ys
        self.yr = cp.Parameter((p, n))       # y_ref / ys
        self.up = cp.Parameter(n)            # u_prev / us
        du = cp.Variable((m, n))
        xs = cp.Variable((p + 1, n))         # predicted states: keeps the problem DPP
        eps = cp.Variable(nonneg=True)
        cost = 0
        cons = [xs[0] == self.x0]
        u_off = 0
        for i in range(p):
            if i < m:
                u_off = u_off + du[i]
                cons += [cp.abs(self.up + u_off) <= 1.0]
            cons += [xs[i + 1] == self.a @ xs[i] + self.b @ u_off + self.w]
            cost += config.output_weight * cp.sum_squares(xs[i + 1] - self.yr[i])
            cons += [xs[i + 1] <= 1.0 + eps, xs[i + 1] >= -1.0 - eps]
        cost += config.input_rate_weight * cp.sum_squares(du) + config.slack_weight * cp.square(eps)
        cons += [cp.abs(du) <= config.thrust_rate_limit_n / us]
        self.du = du
        self.prob = cp.Problem(cp.Minimize(cost), cons)
        self.u_prev = np.zeros(n)
        self.failures = 0

    def reset(self, thrust_n: np.ndarray | None = None) -> None:
        self.u_prev = np.zeros(self.n) if thrust_n is None else np.asarray(thrust_n, float).copy()

    def update(self, model: LegStateSpace, x: np.ndarray, y_ref: np.ndarray, observe: bool = True) -> MpcResult:
        self.a.value = model.a
        self.b.value = model.b * (self.us / self.ys)
        self.w.value = (model.b @ self.u_prev + model.bv @ model.v) / self.ys
        self.x0.value = x / self.ys
        self.yr.value = np.asarray(y_ref) / self.ys
        self.up.value = self.u_prev / self.us
        self.prob.solve(solver="OSQP", warm_start=True, eps_abs=self.config.osqp_eps_abs,
                        eps_rel=self.config.osqp_eps_rel, max_iter=self.config.osqp_max_iter)
        ok = self.prob.status in ("optimal", "optimal_inaccurate") and self.du.value is not None
        if ok:
            thrust = np.clip(self.u_prev + self.du.value[0] * self.us, -self.us, self.us)
        else:
            self.failures += 1
            thrust = self.u_prev.copy()
        self.u_prev = thrust
        return MpcResult(thrust, str(self.prob.status), ok, 0, math.nan, 0.0)


class CvxpyLegController:
    """The leg controller with its velocity loop's QP solved by :class:`CvxpyVelocityMpc` instead.

    A cycle runs the project's whole step first (FK, position loop, model: the one compiled
    call, and its own QP), then the cvxpy QP on that cycle's model, whose thrust is applied and
    becomes the project MPC's last thrust. The cvxpy side's time therefore includes the project's
    step: the ratio it gives is a lower bound of cvxpy's cost over the project's.
    """

    name = "mpc-cvxpy"

    def __init__(self, leg: LegConfig, config: ControllerConfig) -> None:
        self.front = LegController(leg, config)
        self.config = config
        self.qp = CvxpyVelocityMpc(leg, config.mpc, config.sample_time_s)

    def reset(self, t_s: float, sensors: LegSensors) -> None:
        self.front.reset(t_s, sensors)
        self.qp.reset(self.front.mpc.u_prev)  # type: ignore[union-attr]

    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> LegCommand:
        cmd = self.front.update(t_s, reference, sensors)
        model = self.front.model_now()
        res = self.qp.update(model, np.asarray(sensors.rates_mps, dtype=float), self.front._y_ref)
        self.front.mpc.u_prev = res.thrust_n  # type: ignore[union-attr]
        return dataclasses.replace(cmd, thrust_n=res.thrust_n, status=res.status, ok=res.ok)


def _loop(ctl: LegController | CvxpyLegController, leg: LegConfig, cycles: int, freq_hz: float = 2.0,
          amp: float = 0.0873, osqp_us: list[float] | None = None, paths: list[int] | None = None) -> np.ndarray:
    """Closed-loop run; returns the wall time of each control step (us).

    With ``osqp_us`` given, the OSQP share of each step that called OSQP (update + solve) is
    appended to it; with ``paths`` given, the block's dense-path and OSQP cycle counts are added
    to ``paths[0]`` and ``paths[1]``.
    """
    plant = NumpyLegPlant(leg)
    neutral = leg.neutral_pose()
    s = plant.reset(0.0, neutral)
    ctl.reset(0.0, s)
    times = np.empty(cycles)
    w = 2 * math.pi * freq_hz
    ts = ctl.config.sample_time_s
    for k in range(cycles):
        t = k * ts
        pose = neutral.copy()
        rate = np.zeros(6)
        pose[4] += amp * math.sin(w * t)
        rate[4] = amp * w * math.cos(w * t)
        t0 = time.perf_counter()
        cmd = ctl.update(t, LegReference(pose, rate), s)
        times[k] = (time.perf_counter() - t0) * 1e6
        if osqp_us is not None and k >= 10 and math.isfinite(ctl.mpc.last_osqp_us):  # type: ignore[union-attr]
            osqp_us.append(ctl.mpc.last_osqp_us)  # type: ignore[union-attr]
        s = plant.step(cmd.thrust_n)
    if paths is not None:
        paths[0] += ctl.mpc.dense_steps  # type: ignore[union-attr]
        paths[1] += ctl.mpc.osqp_steps  # type: ignore[union-attr]
    return times


def _fk_iterations(leg: LegConfig, cycles: int) -> tuple[int, float]:
    """Max FK iterations and residual when warm-started at control rate along the sine."""
    from legs.kinematics import Kinematics

    kin = Kinematics(leg)
    neutral = leg.neutral_pose()
    prev = neutral.copy()
    worst_it, worst_res = 0, 0.0
    for k in range(cycles):
        pose = neutral.copy()
        pose[4] += 0.0873 * math.sin(2 * math.pi * 4.0 * k * 5e-4)
        fk = kin.forward(kin.inverse(pose).lengths_m, prev, tol_m=1e-10)
        worst_it = max(worst_it, fk.iterations)
        worst_res = max(worst_res, fk.residual_m)
        prev = fk.pose
    return worst_it, worst_res


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a table (or JSON)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=4000, help="control cycles of the project's MPC (default 4000)")
    ap.add_argument("--cvxpy-cycles", type=int, default=400, help="control cycles of the cvxpy MPC (default 400)")
    ap.add_argument("--json", action="store_true", help="print JSON with median_us, p99_us, cvxpy_median_us, ratio")
    args = ap.parse_args(argv)
    leg = LegConfig()
    ours = LegController(leg, ControllerConfig())
    try:
        theirs = CvxpyLegController(leg, ControllerConfig())
    except ImportError:
        print("cvxpy is not installed: pip install -e '.[bench]'", file=sys.stderr)
        return 2
    # interleave blocks so that load on the shared machine hits both alike
    blocks = 4
    t_ours, t_cvx = [], []
    t_osqp: list[float] = []
    paths = [0, 0]
    try:
        from tqdm import tqdm

        it = tqdm(range(blocks), desc="bench blocks", disable=args.json)
    except ImportError:  # pragma: no cover
        it = range(blocks)
    for _ in it:
        t_ours.append(_loop(ours, leg, args.cycles // blocks, osqp_us=t_osqp, paths=paths)[10:])
        t_cvx.append(_loop(theirs, leg, max(20, args.cvxpy_cycles // blocks))[10:])
    a, b = np.concatenate(t_ours), np.concatenate(t_cvx)
    fk_it, fk_res = _fk_iterations(leg, 2000)
    out = {
        "median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)),
        "cvxpy_median_us": float(np.median(b)), "cvxpy_p99_us": float(np.percentile(b, 99)),
        "ratio": float(np.median(b) / np.median(a)),
        "osqp_median_us": float(np.median(t_osqp)) if t_osqp else math.nan,
        "dense_steps": paths[0], "osqp_steps": paths[1],
        "dense_share": paths[0] / max(1, paths[0] + paths[1]),
        "fk_max_iterations_warm": fk_it, "fk_max_residual_m": fk_res,
        "cycles": int(a.size), "cvxpy_cycles": int(b.size),
        "targets": {"median_us": 50.0, "p99_us": 200.0, "ratio": 10.0, "fk_max_iterations_warm": 3},
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{'':28s}{'median (us)':>14s}{'p99 (us)':>12s}")
        print(f"{'project MPC (OSQP direct)':28s}{out['median_us']:14.1f}{out['p99_us']:12.1f}")
        print(f"{'cvxpy MPC (OSQP via cvxpy)':28s}{out['cvxpy_median_us']:14.1f}{out['cvxpy_p99_us']:12.1f}")
        print(f"ratio cvxpy/project (medians): {out['ratio']:.1f}x   [targets: median <= 50 us, p99 <= 200 us, >= 10x]")
        print(f"QP path: {out['dense_steps']} cycles dense (unconstrained minimiser feasible), {out['osqp_steps']} "
              f"by OSQP ({100 * out['dense_share']:.1f} % dense)")
        print(f"of the project's step, OSQP (in-place update + solve) where it ran: "
              f"median {out['osqp_median_us']:.1f} us")
        print(f"FK warm-started at 2 kHz (4 Hz pitch sine): max {fk_it} iterations to {fk_res:.1e} m [target <= 3]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
