"""The two-loop leg controller of the paper's Fig. 3 and Fig. 4.

Outer position loop: IK of the desired pose gives l_d; y_r = Kp (l_d - l) + dl_d/dt.
Inner velocity loop: the LTV-MPC of :mod:`legs.mpc` (or a PI of :mod:`legs.pi`).
The platform pose needed by the model comes from forward kinematics of the measured
lengths (warm-started at the last estimate), omega from xi = J_p^-T ldot.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from legs import cycle, kernels
from legs.config import CONTROL_PERIOD_S, GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError, NonFiniteInputError, SingularJacobianError
from legs.interfaces import LegCommand, LegReference, LegSensors, record
from legs.kinematics import FK_STATUSES, Kinematics, LegIK
from legs.model import LegModel, LegStateSpace
from legs.mpc import DENSE_STATUS, MpcConfig, VelocityMpc
from legs.pi import PiConfig, VelocityPi
from legs.rotation import rpy_to_matrix

VELOCITY_LOOPS: tuple[str, ...] = ("mpc", "pi", "pi-tuned")
"""The velocity loops a leg controller can run: the MPC, the PI with the paper's gains, the tuned PI."""


@dataclass(frozen=True)
class PositionLoopConfig:
    """The outer loop y_r = Kp (l_d - l) + dl_d/dt."""

    kp_per_s: float = 240.0
    """Kp in 1/s. The paper's 0.12 read per sample: 0.12 / 0.5 ms = 240 1/s."""
    feedforward: bool = True
    """Add dl_d/dt (the paper's feedforward derivative)."""
    preview: bool = True
    """Extrapolate the feedforward linearly over the MPC horizon (False: hold it constant)."""

    def __post_init__(self) -> None:
        if not isinstance(self.kp_per_s, (int, float)) or not math.isfinite(self.kp_per_s) or self.kp_per_s < 0:
            raise ConfigError(f"kp_per_s must be a finite number >= 0, got {self.kp_per_s!r}")


@dataclass(frozen=True)
class ControllerConfig:
    """Everything one leg controller needs besides the leg geometry."""

    sample_time_s: float = CONTROL_PERIOD_S
    """Control period Ts (s); the robot's ``legs.config.CONTROL_PERIOD_S`` (the paper: 0.5 ms)."""
    velocity_loop: str = "mpc"
    """"mpc", "pi" (paper gains) or "pi-tuned"."""
    position: PositionLoopConfig = PositionLoopConfig()
    """Outer loop settings."""
    mpc: MpcConfig = MpcConfig()
    """MPC settings (used when velocity_loop is "mpc")."""
    pi: PiConfig | None = None
    """PI gains; None picks the paper's or the tuned set from velocity_loop."""
    model_mass_kg: float | None = None
    """Moving mass the model assumes; None: from the leg config (see model_actuator_masses)."""
    stance_observer: bool = False
    """Keep estimating the disturbance in stance (False: hold it; the measured ground
    reaction is the stance disturbance, and an integrator there winds up internal forces)."""
    model_inertia_kgm2: tuple[tuple[float, float, float], ...] | None = None
    """Inertia (3 x 3, frame B, kg m^2) the model assumes; None: from the leg config."""
    model_actuator_masses: bool = True
    """Model the actuators' lumped masses (beyond the paper; False gives the paper's model)."""
    input_delay_ticks: int = 0
    """Ticks between a reading and the thrust computed from it acting (the robot's bus). The MPC
    then acts on the velocities its model predicts once the commands still in flight have acted
    (a Smith predictor on the leg model); 0: no delay, the paper's loop."""

    def __post_init__(self) -> None:
        if (not isinstance(self.input_delay_ticks, int) or isinstance(self.input_delay_ticks, bool)
                or not 0 <= self.input_delay_ticks <= 100):
            raise ConfigError(f"input_delay_ticks must be an integer in [0, 100], got {self.input_delay_ticks!r}")
        if not isinstance(self.sample_time_s, (int, float)) or not self.sample_time_s > 0:
            raise ConfigError(f"sample_time_s must be > 0, got {self.sample_time_s!r}")
        if self.velocity_loop not in VELOCITY_LOOPS:
            raise ConfigError(f"velocity_loop must be one of {', '.join(VELOCITY_LOOPS)}, got {self.velocity_loop!r}")


class LegController:
    """Position loop + velocity loop for one leg; one instance (and OSQP workspace) per leg.

    A cycle is one compiled call, :func:`legs.cycle.leg_cycle` (FK, the position loop, the model,
    the MPC to its dense path), on arrays allocated here once (``self.work``, layout
    :func:`legs.cycle.leg_views`, and the MPC's own workspace); OSQP is entered only when the
    dense path refuses the cycle, the PI loop after the kernel's outer loop.

    Args:
        leg: leg geometry and limits.
        config: controller settings.
        leg_name: quoted in errors and reports.
    """

    def __init__(self, leg: LegConfig, config: ControllerConfig = ControllerConfig(), leg_name: str = "leg") -> None:
        from legs.pi import PAPER_PI, TUNED_PI

        self.leg = leg
        self.config = config
        self.leg_name = leg_name
        self.name = config.velocity_loop
        self.kin = Kinematics(leg, leg_name)
        self.model = LegModel(leg, config.sample_time_s, config.model_mass_kg, leg_name,
                              actuator_masses=config.model_actuator_masses,
                              inertia_kgm2=None if config.model_inertia_kgm2 is None
                              else np.array(config.model_inertia_kgm2))
        ts = config.sample_time_s
        self._p = config.mpc.prediction_horizon
        if config.velocity_loop == "mpc":
            self.mpc: VelocityMpc | None = VelocityMpc(leg, config.mpc, ts, leg_name)
            self.pi: VelocityPi | None = None
        else:
            gains = config.pi or (PAPER_PI if config.velocity_loop == "pi" else TUNED_PI)
            self.mpc = None
            self.pi = VelocityPi(gains, leg.thrust_limit_n, ts, leg.n_actuators)
        n = leg.n_actuators
        delay = config.input_delay_ticks
        self.work = np.zeros(cycle.leg_size(n, self._p, delay))
        """Every array of a cycle, one flat buffer (layout: :func:`legs.cycle.leg_views`)."""
        (base, platform, self._pos, self._rot, self._xi, lengths, unit, rho, self._jac, self._jt_inv, _, _, _, _, _,
         _, _, self._y_ref, _, _, _, _, _, self._in_flight, j_body, j_body_inv, v_nominal,
         self._thrust) = cycle.leg_views(self.work, n, self._p, delay)
        base[:] = self.kin.base_m
        platform[:] = self.kin.platform_m
        j_body[:] = self.model.inertia_kgm2
        j_body_inv[:] = self.model.inertia_inv
        v_nominal[:] = self.model.v_nominal
        self._ik = LegIK(self._pos, self._rot, lengths, unit, rho)
        pcfg = config.position
        cos_base, cos_platform = self.kin.cone_cosines
        self._cpar = np.array([ts, 1e-10, pcfg.kp_per_s, leg.condition_limit, leg.length_min_m, leg.length_max_m,
                               cos_base, cos_platform, self.model.mass_kg])
        self._cipar = np.array([8, int(pcfg.feedforward), int(pcfg.preview), int(self.mpc is not None),
                                int(config.stance_observer), delay, self._p], dtype=np.int64)
        self._cstate = np.zeros(2, dtype=np.int64)
        self._iout = np.zeros(4, dtype=np.int64)
        self._fout = np.zeros(2)
        mpc = self.mpc if self.mpc is not None else VelocityMpc(leg, config.mpc, ts, leg_name)
        # the kernel's MPC arguments (a PI loop passes a never-used MPC's: one signature)
        self._mpc_args = mpc.cycle_args
        self._none = np.zeros(6)                  # stands for an absent velocity reference or wrench
        self._weight_wrench = np.array([0.0, 0.0, self.model.mass_kg * GRAVITY_MPS2, 0.0, 0.0, 0.0])
        self.fk_failures = 0
        self.reset(0.0, None)
        _warm_up(leg, config)

    @property
    def failures(self) -> int:
        """Cycles in which a fallback was applied (QP rejected or FK failed)."""
        loop = self.mpc or self.pi
        return self.fk_failures + (loop.failures if loop is not None else 0)

    @property
    def qp_steps(self) -> tuple[int, int]:
        """MPC cycles since the last reset answered by the dense path and by OSQP ((0, 0) for a PI loop)."""
        if self.mpc is None:
            return 0, 0
        return self.mpc.dense_steps, self.mpc.osqp_steps

    def reset(self, t_s: float, sensors: LegSensors | None) -> None:
        """Forget history and align with the reading (or the neutral pose when None).

        The velocity loop starts from the static thrusts that hold the modelled platform
        at the measured pose (the leg is holding when control starts), not from zero.
        """
        del t_s
        pose = self.leg.neutral_pose()
        pos, rot = pose[:3].copy(), rpy_to_matrix(*pose[3:])
        if sensors is not None:
            fk = self.kin.forward(sensors.lengths_m, pose)
            if fk.converged:
                pos, rot = fk.ik.position_m, fk.ik.rotation
        self._pos[:] = pos
        self._rot[:] = rot
        jac = self.kin.jacobian(self.kin.inverse_rt(self._pos, self._rot))
        hold = np.linalg.solve(jac, self._weight_wrench)
        self._xi[:] = 0.0
        self._cstate[:] = 0
        self.fk_failures = 0
        self.seed_thrust(hold)
        if self.pi is not None:
            self.pi.reset()

    def seed_thrust(self, thrust_n: np.ndarray) -> None:
        """Start the velocity loop from these thrusts ``(6,)``.

        For example a stance leg's static share of the body's weight, instead of the
        platform's own hold thrusts.
        """
        lim = self.leg.thrust_limit_n
        self._thrust[:] = np.clip(np.asarray(thrust_n, dtype=float), -lim, lim)
        self._in_flight[:] = self._thrust
        if self.mpc is not None:
            self.mpc.reset(self._thrust)

    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> LegCommand:
        """One control cycle: FK, position loop, model rebuild, velocity loop.

        Raises:
            NonFiniteInputError: NaN or inf in the reference or the sensors.
            WorkspaceError: the desired pose is outside the workspace.
            SingularJacobianError: the measured pose has a singular J_p.
        """
        t0 = time.perf_counter()
        vel, wrench = reference.leg_velocity_mps, reference.external_wrench_n
        out = np.empty((4, self.leg.n_actuators))
        code = cycle.leg_cycle(
            self._cpar, self._cipar, self._cstate, self.work, sensors.lengths_m, sensors.rates_mps,
            reference.pose, reference.pose_rate, self._none if vel is None else vel, vel is not None,
            self._none if wrench is None else wrench, wrench is not None, out, self._iout, self._fout,
            *self._mpc_args)
        if code == cycle.LC_OK:
            return record(LegCommand, out[0], DENSE_STATUS, True, (time.perf_counter() - t0) * 1e6, 0,
                          int(self._iout[cycle.IO_FK_ITER]), out[1], out[2], out[3])
        return self._finish(t_s, code, out, t0, sensors, reference)

    def _finish(self, t_s: float, code: int, out: np.ndarray, t0: float, sensors: LegSensors,
                reference: LegReference) -> LegCommand:
        """A cycle the kernel did not answer: OSQP, the PI loop, an FK hold, or the error it found."""
        fk_iterations = int(self._iout[cycle.IO_FK_ITER])
        if code == cycle.LC_OSQP:
            res = self.mpc._finish_osqp(*self._model_arrays(), np.ascontiguousarray(self._y_ref))  # type: ignore[union-attr]
            cycle.leg_commit(self._cipar, self.work, self.leg.n_actuators, self._p, res.thrust_n, out)
            return LegCommand(out[0], res.status, res.ok, (time.perf_counter() - t0) * 1e6, res.iterations,
                              fk_iterations, out[1], out[2], out[3])
        if code == cycle.LC_OUTER and self.pi is not None:
            ff = np.linalg.solve(self._jac, self._weight_wrench) if self.pi.config.gravity_feedforward else 0.0
            thrust = self.pi.update(out[3] - np.asarray(sensors.rates_mps, dtype=float), ff)
            self._thrust[:] = thrust
            return LegCommand(thrust, self.pi.name, True, (time.perf_counter() - t0) * 1e6, 0, fk_iterations,
                              out[1], out[2], out[3])
        if code == cycle.LC_FK:
            self.fk_failures += 1
            nan = np.full(self.leg.n_actuators, math.nan)
            status = f"fk:{FK_STATUSES[int(self._iout[cycle.IO_FK_CODE])].value}"
            return LegCommand(self._thrust.copy(), status, False, (time.perf_counter() - t0) * 1e6, 0,
                              fk_iterations, np.full(6, math.nan), nan, nan.copy())
        name = self.leg_name
        if code == cycle.LC_SENSORS:
            raise NonFiniteInputError(f"{name}: sensor reading holds NaN/inf at t={t_s:.4f} s")
        if code == cycle.LC_SINGULAR:
            raise SingularJacobianError(f"{name}: J_p is singular at the measured pose")
        if code == cycle.LC_VELOCITY_REF:
            raise NonFiniteInputError(f"{name}: leg velocity reference holds NaN/inf")
        if code == cycle.LC_POSE_REF:
            raise NonFiniteInputError(f"{name}: pose reference holds NaN/inf at t={t_s:.4f} s")
        if code == cycle.LC_WORKSPACE:
            views = cycle.leg_views(self.work, self.leg.n_actuators, self._p, self.config.input_delay_ticks)
            self.kin.check_workspace(LegIK(views[10], views[11], out[2], views[12], views[13]), condition=False)
        if code == cycle.LC_WRENCH:
            raise NonFiniteInputError(f"{name}: external wrench holds NaN/inf at t={t_s:.4f} s: "
                                      f"{reference.external_wrench_n}")
        if code == cycle.LC_CONDITION:
            raise SingularJacobianError(
                f"{name}: J_p condition number {self._fout[cycle.FO_CONDITION]:.3g} exceeds "
                f"condition_limit={self.leg.condition_limit}; refusing to invert it")
        raise RuntimeError(f"{name}: leg_cycle returned code {code}")  # pragma: no cover - every code is handled

    def _model_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """This cycle's A, B, B_v, J_p^-T and the velocities x the MPC acted on (views of the workspace)."""
        v = cycle.leg_views(self.work, self.leg.n_actuators, self._p, self.config.input_delay_ticks)
        return v[18], v[19], v[20], v[9], v[22]

    def model_now(self) -> LegStateSpace:
        """The leg model of the last cycle (copies; for benchmarks and inspection)."""
        a, b, bv, jt_inv, _ = self._model_arrays()
        v = cycle.leg_views(self.work, self.leg.n_actuators, self._p, self.config.input_delay_ticks)[21]
        jac = self._jac.copy()
        return LegStateSpace(a.copy(), b.copy(), bv.copy(), v.copy(), jac,
                             float(kernels.condition_1norm(jac.T, jt_inv)), jt_inv.copy())


_WARM: set[tuple[LegConfig, ControllerConfig]] = set()
"""The (leg, controller) settings whose compiled kernels this process has already run."""


def _warm_up(leg: LegConfig, config: ControllerConfig) -> None:
    """Run a throw-away controller of these settings for a few steps, once per process.

    The numba kernels load from their cache (or compile) on their first call, which can take a
    few hundred milliseconds: that belongs in setup, not in a leg's first 0.5 ms ticks (a realtime
    lockstep would count it as late commands). The throw-away controller is its own object (its own
    OSQP workspace): the caller's controller is untouched, so results do not depend on it.
    """
    key = (leg, config)
    if key in _WARM:
        return
    _WARM.add(key)
    ctrl = LegController(leg, config, "warm-up")
    pose = leg.neutral_pose()
    lengths = ctrl.kin.inverse(pose).lengths_m
    sensors = LegSensors(0.0, lengths, np.zeros_like(lengths))
    ctrl.reset(0.0, sensors)
    for k in range(4):
        t = k * config.sample_time_s
        ctrl.update(t, LegReference(pose), LegSensors(t, lengths, np.zeros_like(lengths)))
