"""Linear time-varying MPC of the leg-velocity loop (paper eqs. 15-25), solved by OSQP.

Decision vector z = [du_0 .. du_{m-1} (normalised by thrust_limit_n), eps]; the QP is built
once with a fixed sparsity pattern and updated in place every cycle (P, q, A, l, u), warm
started. Cost (normalised units, errors by the leg speed limit):

    J = sum_{i=1..p} |y(k+i) - y_r(k+i)|_Q^2 + sum_{i=0..m-1} |du(k+i)|_R^2 + rho eps^2

subject to |u| <= thrust limit, |du| <= du limit, y_min - eps <= y <= y_max + eps, eps >= 0.

Every cycle first solves the QP without its constraints, densely (a Cholesky factorisation of
the moves' block of P, :func:`legs.kernels.dense_qp`): when that minimiser meets every bound it
is the QP's optimum (a convex QP; every multiplier zero) and the cycle is answered with status
:data:`DENSE_STATUS`; otherwise OSQP solves the constrained QP as the solver of record. Both
outcomes are counted (``dense_steps``, ``osqp_steps``).

Offset-free: a disturbance acceleration d (twist space, m/s^2 and rad/s^2) is estimated
from the one-step prediction residual, d += gain * J_p^-T (x_meas - x_pred) / Ts, and
added to v(k) = [g; 0] over the horizon, so unmodelled friction, cylinder masses, payload
and ground reaction leave no steady-state bias.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from legs import cycle, kernels
from legs.config import LegConfig
from legs.errors import ConfigError
from legs.model import LegStateSpace


@dataclass(frozen=True)
class MpcConfig:
    """Settings of the velocity-loop MPC."""

    prediction_horizon: int = 5
    """p, prediction steps (the paper's choice: 5)."""
    control_horizon: int = 2
    """m, free input moves; the input is held after them (the paper's choice: 2)."""
    output_weight: float = 1.0
    """Q (diagonal, per actuator) on the velocity error normalised by leg_speed_limit_mps."""
    input_rate_weight: float = 1e-4
    """R (diagonal) on the thrust change normalised by thrust_limit_n."""
    slack_weight: float = 1e4
    """rho on the squared normalised slack of the soft output bounds."""
    output_constraint_steps: int | None = 2
    """Predicted steps 1..k that carry the soft output bounds; the paper's eq. (20) bounds the
    outputs over the control horizon (k = m = 2); None bounds all p steps (a bigger QP)."""
    thrust_rate_limit_n: float = 700.0
    """|du| per control cycle (N per sample): a full-scale swing of the thrust takes two samples."""
    disturbance_observer: bool = True
    """Estimate the disturbance acceleration (offset-free MPC); False gives the paper's MPC."""
    disturbance_time_constant_s: float = 0.002
    """Time constant of the disturbance estimate (first-order filter of the residual)."""
    osqp_eps_abs: float = 1e-6
    """OSQP absolute tolerance (normalised units)."""
    osqp_eps_rel: float = 1e-6
    """OSQP relative tolerance."""
    osqp_max_iter: int = 1000
    """OSQP iteration cap per cycle; hitting it counts as a QP failure. The QPs that reach OSQP at an
    impact (a touchdown, a wheel on the terrain's facets) hold every thrust move at its rate bound and
    have a moves block of condition about 1.2e4: ADMM needs up to a few hundred iterations there. Over
    2557 OSQP cycles of the terrain walks (docs/walking.md) the iterations to OSQP's own 1e-6
    convergence were p50 45, p99 250, p99.9 340, at most 780; the former cap of 200 stopped 74 of them
    (66 accepted as ``solved inaccurate``, 8 fallbacks). A cycle that converges within 200 iterations
    is unchanged by the higher cap."""

    def __post_init__(self) -> None:
        for name in ("prediction_horizon", "control_horizon", "osqp_max_iter"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {v!r}")
        if self.output_constraint_steps is not None and (
            not isinstance(self.output_constraint_steps, int)
            or not 1 <= self.output_constraint_steps <= self.prediction_horizon
        ):
            raise ConfigError(
                f"output_constraint_steps must be None or an integer in 1..prediction_horizon "
                f"({self.prediction_horizon}), got {self.output_constraint_steps!r}"
            )
        if self.control_horizon > self.prediction_horizon:
            raise ConfigError(
                f"control_horizon ({self.control_horizon}) must be <= prediction_horizon "
                f"({self.prediction_horizon})"
            )
        for name in ("output_weight", "slack_weight", "thrust_rate_limit_n", "disturbance_time_constant_s",
                     "osqp_eps_abs", "osqp_eps_rel"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        if not isinstance(self.input_rate_weight, (int, float)) or not self.input_rate_weight >= 0:
            raise ConfigError(f"input_rate_weight must be >= 0, got {self.input_rate_weight!r}")


@dataclass
class MpcResult:
    """Outcome of one MPC cycle.

    Attributes:
        thrust_n: thrust applied ``(6,)`` (always within limits, never garbage).
        status: :data:`DENSE_STATUS` when the unconstrained minimiser met every bound, else
            OSQP's status text, or ``"fallback:<status>"`` when OSQP's plan was rejected and
            the closed-form one-step law of :meth:`VelocityMpc._fallback` was applied.
        ok: True when the QP solution was used.
        iterations: OSQP iterations (0 on the dense path).
        solve_time_us: OSQP's own solve time (microseconds; 0 on the dense path).
        slack: normalised slack eps of the soft output bounds.
    """

    thrust_n: np.ndarray
    status: str
    ok: bool
    iterations: int
    solve_time_us: float
    slack: float


DENSE_STATUS = "dense"
"""Status of a cycle answered by the QP's unconstrained minimiser (it met every bound: the optimum)."""
QP_PATH_NONE, QP_PATH_DENSE, QP_PATH_OSQP = 0, 1, 2
"""Codes of :func:`qp_path`: no QP this cycle (PI loop, FK hold, missed command), the dense path, OSQP."""


def qp_path(status: str) -> int:
    """Which solver answered a leg's cycle, from its status text (:data:`QP_PATH_DENSE` ...).

    OSQP's accepted statuses and every ``fallback:<OSQP status>`` count as OSQP; anything else
    (``pi``, ``fk:...``, ``missed``) as no QP.
    """
    if status == DENSE_STATUS:
        return QP_PATH_DENSE
    if status in _ACCEPTED_TEXT or status.startswith("fallback:"):
        return QP_PATH_OSQP
    return QP_PATH_NONE


_ACCEPTED = {osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE}
_ACCEPTED_TEXT = ("solved", "solved inaccurate")
"""OSQP's status texts of the accepted statuses."""
_OSQP_INFTY = float(osqp.constant("OSQP_INFTY"))
"""OSQP's infinity: the bounds are stored clipped to it, as osqp.OSQP.update would clip them."""
_OSQP_CORE = ("update_data_vec", "update_data_mat", "solve", "info", "solution")
"""What :class:`VelocityMpc` calls on the compiled solver behind ``osqp.OSQP`` (see ``_setup_solver``)."""


class VelocityMpc:
    """The paper's MPC velocity loop for one leg, one OSQP workspace set up at construction.

    Every array of a cycle lives in one flat buffer (``self.work``; its layout is
    :func:`legs.cycle.mpc_views`), so that a cycle is one compiled call
    (:func:`legs.cycle.mpc_cycle`, or :func:`legs.cycle.leg_cycle` for the whole leg controller)
    and OSQP is entered only when the dense path refuses the cycle (:meth:`_finish_osqp`).

    Args:
        leg: leg configuration (thrust and speed limits).
        config: MPC settings.
        sample_time_s: control period Ts.
        leg_name: quoted in messages.
    """

    name = "mpc"

    def __init__(self, leg: LegConfig, config: MpcConfig, sample_time_s: float, leg_name: str = "leg") -> None:
        self.leg = leg
        self.config = config
        self.sample_time_s = float(sample_time_s)
        self.leg_name = leg_name
        n = leg.n_actuators
        p, m = config.prediction_horizon, config.control_horizon
        self._n, self._p, self._m = n, p, m
        self._us = leg.thrust_limit_n              # thrust normalisation (N)
        self._ys = leg.leg_speed_limit_mps         # velocity normalisation (m/s)
        nz = n * m + 1
        self._nz = nz
        # block map of Theta: block (i, l) = G[i + 1 - l] B for i + 1 > l, else the zero block
        idx = np.zeros((p, m), dtype=np.int64)
        for i in range(p):
            for l_ in range(m):
                idx[i, l_] = i + 1 - l_ if i + 1 > l_ else 0
        self._theta_idx = idx
        # ---- constraint matrix template (dense) and its fixed pattern
        rows_du = n * m
        rows_u = n * m
        n_yc = p if config.output_constraint_steps is None else config.output_constraint_steps
        self._n_yc = n_yc
        rows_y = n * n_yc
        n_rows = rows_du + rows_u + 2 * rows_y + 1
        self._r_u = rows_du
        self._r_yhi = rows_du + rows_u
        self._r_ylo = self._r_yhi + rows_y
        self._r_eps = self._r_ylo + rows_y
        self._n_rows = n_rows
        self.work = np.zeros(cycle.mpc_size(n, p, m, n_rows))
        """Every array of a cycle, one flat buffer (layout: :func:`legs.cycle.mpc_views`)."""
        (self._ap, self._g, self._theta, self._p_dense, self._a_dense, self._q, self._l, self._u, self._free,
         self._qdiag, self._rdiag, self._z_try, self._z_last, self._chol, self._u_prev, self._thrust,
         self._x_pred, self._disturbance, self._v_total, self._jt_prev,
         self._last_osqp) = cycle.mpc_views(self.work, n, p, m, n_rows)
        a_dense = self._a_dense
        a_dense[:rows_du, : n * m] = np.eye(n * m)
        for i in range(m):
            for l_ in range(i + 1):
                a_dense[rows_du + n * i: rows_du + n * (i + 1), n * l_: n * (l_ + 1)] = np.eye(n)
        a_dense[self._r_yhi: self._r_ylo, nz - 1] = -1.0
        a_dense[self._r_ylo: self._r_eps, nz - 1] = 1.0
        a_dense[self._r_eps, nz - 1] = 1.0
        a_mask = a_dense != 0.0
        theta_mask = np.kron(idx[:n_yc] > 0, np.ones((n, n), dtype=bool))
        a_mask[self._r_yhi: self._r_ylo, : n * m] |= theta_mask
        a_mask[self._r_ylo: self._r_eps, : n * m] |= theta_mask
        self._a_cols, self._a_rows = np.nonzero(a_mask.T)   # CSC order: by column, then row
        p_mask = np.zeros((nz, nz), dtype=bool)
        p_mask[: n * m, : n * m] = np.triu(np.ones((n * m, n * m), dtype=bool))
        p_mask[nz - 1, nz - 1] = True
        self._p_cols, self._p_rows = np.nonzero(p_mask.T)
        self._l[:] = -_OSQP_INFTY
        self._u[:] = _OSQP_INFTY
        du = config.thrust_rate_limit_n / self._us
        self._l[:rows_du] = -du
        self._u[:rows_du] = du
        self._l[self._r_eps] = 0.0
        self._qdiag[:] = config.output_weight
        self._rdiag[:] = config.input_rate_weight
        self._ap[0] = np.eye(n)
        self._p_x = np.zeros(self._p_rows.size)     # P's and A's values in their CSC patterns
        self._a_x = np.zeros(self._a_rows.size)
        self._a_mask_values = np.where(a_dense != 0.0, a_dense, 1.0)
        self._p_mask = p_mask
        self._y_zero = np.zeros(n_rows)              # the multipliers of a dense answer
        self._ts = self.sample_time_s
        self._obs_gain = 1.0 - math.exp(-self._ts / config.disturbance_time_constant_s)
        self.mpar = np.array([self._us, self._ys, config.slack_weight, self._obs_gain, self._ts])
        """Float settings of the compiled cycle (indices ``legs.cycle.MP_*``)."""
        self.mipar = np.array([m, n_yc, self._r_u, self._r_yhi, self._r_ylo, int(config.disturbance_observer),
                               n_rows], dtype=np.int64)
        """Integer settings of the compiled cycle (indices ``legs.cycle.MI_*``)."""
        self.mstate = np.zeros(cycle.MS_SIZE, dtype=np.int64)
        """Integer state and counters of the compiled cycle (indices ``legs.cycle.MS_*``)."""
        self.reset()

    @property
    def cycle_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(mpar, mipar, mstate, work, theta_idx): the MPC's arguments of the compiled cycle.

        Those of :func:`legs.cycle.mpc_cycle` and of :func:`legs.cycle.leg_cycle`.
        """
        return self.mpar, self.mipar, self.mstate, self.work, self._theta_idx

    # ---- state kept in the workspace, read and written as before ---------------------------
    @property
    def u_prev(self) -> np.ndarray:
        """The last applied thrust ``(6,)`` (N); assigning writes into the workspace."""
        return self._u_prev

    @u_prev.setter
    def u_prev(self, value: np.ndarray) -> None:
        self._u_prev[:] = value

    @property
    def disturbance(self) -> np.ndarray:
        """The disturbance acceleration estimate ``(6,)`` (m/s^2, rad/s^2)."""
        return self._disturbance

    @disturbance.setter
    def disturbance(self, value: np.ndarray) -> None:
        self._disturbance[:] = value

    @property
    def cycles(self) -> int:
        """Cycles since the last reset."""
        return int(self.mstate[cycle.MS_CYCLES])

    @property
    def dense_steps(self) -> int:
        """Cycles answered by the unconstrained minimiser (it met every bound)."""
        return int(self.mstate[cycle.MS_DENSE])

    @property
    def osqp_steps(self) -> int:
        """Cycles solved by OSQP (a bound was active), fallbacks included: dense + osqp = cycles."""
        return int(self.mstate[cycle.MS_OSQP])

    @property
    def failures(self) -> int:
        """Cycles whose OSQP plan was rejected and the fallback applied."""
        return int(self.mstate[cycle.MS_FAILURES])

    @property
    def last_osqp_us(self) -> float:
        """Wall time of the last cycle's OSQP calls, in-place update plus solve (us).

        NaN when the dense path answered the cycle.
        """
        return float(self._last_osqp[0])

    def _setup_solver(self) -> None:
        """Build the OSQP workspace (fixed sparsity pattern) from scratch."""
        cfg = self.config
        nz, n_rows = self._nz, self._n_rows
        self._solver = osqp.OSQP()
        self._solver.setup(
            # placeholder values that are non-zero on the whole pattern (no entry dropped);
            # the first update() writes the real ones
            self._csc(self._p_mask + np.eye(nz), self._p_rows, self._p_cols, nz, nz),
            np.zeros(nz),
            self._csc(self._a_mask_values, self._a_rows, self._a_cols, n_rows, nz),
            self._l,
            self._u,
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=cfg.osqp_eps_abs,
            eps_rel=cfg.osqp_eps_rel,
            max_iter=cfg.osqp_max_iter,
            check_termination=5,
        )
        # The compiled solver behind osqp.OSQP, when this osqp has it: the wrapper's update()
        # and solve() add about 10 us of Python per cycle (bound clipping, a derivative cache,
        # an info namespace) around the same calls. The bounds are kept within +-OSQP_INFTY,
        # so the clipping is a no-op and both paths hand OSQP the same numbers.
        core = getattr(self._solver, "_solver", None)
        self._core = core if all(hasattr(core, name) for name in _OSQP_CORE) else None

    def _solve(self, p_x: np.ndarray, a_x: np.ndarray) -> tuple[Any, np.ndarray | None]:
        """Write this cycle's q, l, u and the values of P and A into the workspace and solve.

        Returns:
            OSQP's info (status, status_val, iter, solve_time) and its solution x (None when
            OSQP gives none); the status is read by the caller, never raised.
        """
        core = self._core
        if core is None:
            self._solver.update(q=self._q, l=self._l, u=self._u, Px=p_x, Ax=a_x)
            res = self._solver.solve(raise_error=False)
            return res.info, res.x
        core.update_data_vec(q=self._q, l=self._l, u=self._u)
        core.update_data_mat(P_x=p_x, P_i=None, A_x=a_x, A_i=None)
        core.solve()
        return core.info, core.solution.x

    @staticmethod
    def _csc(dense: np.ndarray, rows: np.ndarray, cols: np.ndarray, n_rows: int, n_cols: int) -> sp.csc_matrix:
        counts = np.bincount(cols, minlength=n_cols)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        return sp.csc_matrix((dense[rows, cols], rows, indptr), shape=(n_rows, n_cols))

    def _fallback(self, a: np.ndarray, b: np.ndarray, bv: np.ndarray, x: np.ndarray, y_next: np.ndarray,
                  v_total: np.ndarray) -> np.ndarray:
        """Thrust used when the QP is rejected: never the solver's unverified x.

        The unconstrained one-step (p = m = 1) law of the same model, u = B^-1 (y_r - A x - B_v v),
        then limited to the thrust-rate and thrust boxes around the last thrust: bounded,
        model-based and computed in closed form. (B_sk = Ts J^T M^-1 J is invertible
        wherever the model could be built.)
        """
        try:
            u = np.linalg.solve(b, y_next - a @ x - bv @ v_total)
        except np.linalg.LinAlgError:
            u = self.u_prev
        rate = self.config.thrust_rate_limit_n
        u = np.clip(u, self.u_prev - rate, self.u_prev + rate)
        return np.clip(u, -self._us, self._us)

    # ------------------------------------------------------------------------------
    def reset_disturbance(self) -> None:
        """Zero the disturbance estimate (at a stance/swing switch the disturbance changes kind)."""
        self._disturbance[:] = 0.0
        self.mstate[cycle.MS_X_PRED] = 0

    def reset(self, thrust_n: np.ndarray | None = None) -> None:
        """Forget history: last thrust (default zero), disturbance estimate, counters."""
        self._u_prev[:] = 0.0 if thrust_n is None else np.clip(np.asarray(thrust_n, dtype=float), -self._us, self._us)
        self._disturbance[:] = 0.0
        self.mstate[:] = 0
        self._last_osqp[0] = math.nan
        # a fresh OSQP workspace too (warm start and adapted rho): a reset controller repeats a
        # fresh one's trajectory exactly
        self._setup_solver()

    def update(self, model: LegStateSpace, x: np.ndarray, y_ref: np.ndarray, observe: bool = True) -> MpcResult:
        """One receding-horizon step.

        Args:
            model: the leg model rebuilt at this cycle.
            x: measured leg velocities ``(6,)`` (m/s).
            y_ref: velocity references over the horizon ``(p, 6)`` (m/s).
            observe: update the disturbance estimate this cycle (False holds it: a stance leg
                whose foot the ground holds must not integrate internal forces between legs).

        Returns:
            The applied thrust and the solver outcome.
        """
        a, b, bv = (np.ascontiguousarray(model.a, dtype=float), np.ascontiguousarray(model.b, dtype=float),
                    np.ascontiguousarray(model.bv, dtype=float))
        x = np.ascontiguousarray(x, dtype=float)
        jt_inv = np.ascontiguousarray(model.jacobian_t_inv, dtype=float)
        y_ref = np.ascontiguousarray(y_ref, dtype=float)
        if cycle.mpc_cycle(*self.cycle_args, a, b, bv, np.ascontiguousarray(model.v, dtype=float), jt_inv, x,
                           y_ref, observe):
            return MpcResult(self._thrust.copy(), DENSE_STATUS, True, 0, 0.0, float(self._z_last[-1]))
        return self._finish_osqp(a, b, bv, jt_inv, x, y_ref)

    def _finish_osqp(self, a: np.ndarray, b: np.ndarray, bv: np.ndarray, jt_inv: np.ndarray, x: np.ndarray,
                     y_ref: np.ndarray) -> MpcResult:
        """The cycle the dense path refused: OSQP on the condensed QP in the workspace, or the fallback.

        The thrust is left in the workspace (``_thrust``, u_prev) and returned as a fresh array.
        """
        mstate = self.mstate
        mstate[cycle.MS_OSQP] += 1
        kernels.gather(self._p_dense, self._p_rows, self._p_cols, self._p_x)
        kernels.gather(self._a_dense, self._a_rows, self._a_cols, self._a_x)
        t_osqp = time.perf_counter()
        if mstate[cycle.MS_WARM_FROM_DENSE]:
            # OSQP warm starts from its own last solution; the cycles since were answered
            # densely: start from the last of those instead (its multipliers are zero)
            self._solver.warm_start(x=self._z_last, y=self._y_zero)
            mstate[cycle.MS_WARM_FROM_DENSE] = 0
        info, sol = self._solve(self._p_x, self._a_x)
        self._last_osqp[0] = (time.perf_counter() - t_osqp) * 1e6
        status = info.status
        ok = info.status_val in _ACCEPTED and sol is not None and math.isfinite(float(sol.sum()))
        u_prev_used, free0 = self._u_prev, self._free[0]
        if ok:
            # thrust = clip(u_prev + du), and the one-step prediction for the next residual:
            # free[0] was computed with u_prev
            kernels.apply_move(np.ascontiguousarray(sol, dtype=float), u_prev_used, self._us, free0, b,
                               self._thrust, self._x_pred)
            slack = float(sol[-1])
        else:
            mstate[cycle.MS_FAILURES] += 1
            thrust = self._fallback(a, b, bv, x, y_ref[0], self._v_total)
            self._x_pred[:] = free0 + b @ (thrust - u_prev_used)
            self._thrust[:] = thrust
            status = f"fallback:{status}"
            slack = math.nan
        cycle.mpc_commit(mstate, self.work, self._n, self._p, self._m, self._n_rows, jt_inv)
        return MpcResult(self._thrust.copy(), status, ok, int(info.iter), float(info.solve_time) * 1e6, slack)
