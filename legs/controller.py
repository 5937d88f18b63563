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

from legs import kernels
from legs.config import CONTROL_PERIOD_S, GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError, NonFiniteInputError, SingularJacobianError
from legs.interfaces import LegCommand, LegReference, LegSensors
from legs.kinematics import FK_STATUSES, Kinematics, LegIK
from legs.model import LegModel
from legs.mpc import MpcConfig, VelocityMpc
from legs.pi import PiConfig, VelocityPi
from legs.rotation import matrix_to_rpy, rpy_to_matrix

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
        self._y_ref = np.empty((self._p, n))   # velocity references over the horizon
        self._jac_d = np.empty((6, n))          # J_p at the desired pose (scratch)
        # scratch of the measured and the desired pose's IK (the desired lengths are fresh every
        # cycle: they leave in the command); J_p, J_p^-T and dl_d/dt in two alternating sets,
        # because the MPC and the feedforward preview read the previous cycle's
        self._ik = LegIK(np.empty(3), np.empty((3, 3)), np.empty(n), np.empty((n, 3)), np.empty((n, 3)))
        self._ik_d = (np.empty(3), np.empty((3, 3)), np.empty((n, 3)), np.empty((n, 3)))
        self._jac = (np.empty((6, n)), np.empty((6, n)))
        self._jt_inv = (np.empty((6, 6)), np.empty((6, 6)))
        self._ldot_d = (np.empty(n), np.empty(n))
        self._set = 0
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
        self._pos = pose[:3].copy()
        self._rot = rpy_to_matrix(*pose[3:])
        if sensors is not None:
            fk = self.kin.forward(sensors.lengths_m, pose)
            if fk.converged:
                self._pos, self._rot = fk.ik.position_m, fk.ik.rotation
        jac = self.kin.jacobian(self.kin.inverse_rt(self._pos, self._rot))
        hold = np.linalg.solve(jac, self._weight_wrench)
        self._xi = np.zeros(6)
        self._stance = False
        self._ldot_d_prev: np.ndarray | None = None
        self._thrust = np.clip(hold, -self.leg.thrust_limit_n, self.leg.thrust_limit_n)
        self.fk_failures = 0
        self._in_flight = [self._thrust.copy() for _ in range(self.config.input_delay_ticks)]
        if self.mpc is not None:
            self.mpc.reset(self._thrust)
        if self.pi is not None:
            self.pi.reset()

    def seed_thrust(self, thrust_n: np.ndarray) -> None:
        """Start the velocity loop from these thrusts ``(6,)``.

        For example a stance leg's static share of the body's weight, instead of the
        platform's own hold thrusts.
        """
        lim = self.leg.thrust_limit_n
        self._thrust = np.clip(np.asarray(thrust_n, dtype=float), -lim, lim)
        self._in_flight = [self._thrust.copy() for _ in range(self.config.input_delay_ticks)]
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
        lengths, rates = sensors.lengths_m, sensors.rates_mps
        # a sum is finite only if every term is (NaN and inf propagate): one cheap check
        if not math.isfinite(float(lengths.sum() + rates.sum())):
            raise NonFiniteInputError(f"{self.leg_name}: sensor reading holds NaN/inf at t={t_s:.4f} s")
        lengths = np.asarray(lengths, dtype=float)
        rates = np.asarray(rates, dtype=float)
        # ---- state estimate: FK warm-started at the last pose advanced by the last twist; J_p,
        # J_p^-T and xi = J_p^-T ldot (written into the estimate only when FK converged)
        n = self.leg.n_actuators
        k = 1 - self._set                      # not the set the last completed cycle left to the MPC
        ik, jac, jt_inv = self._ik, self._jac[k], self._jt_inv[k]
        code, fk_iterations, _, invertible = kernels.measure(
            self.kin.base_m, self.kin.platform_m, lengths, rates, self.config.sample_time_s, 1e-10, 8,
            self._pos, self._rot, self._xi, ik.lengths_m, ik.unit, ik.rho_m, jac, jt_inv)
        if code != kernels.FK_CONVERGED:
            self.fk_failures += 1
            return self._hold(t0, f"fk:{FK_STATUSES[code].value}", fk_iterations)
        if not invertible:
            raise SingularJacobianError(f"{self.leg_name}: J_p is singular at the measured pose")
        self._set = k
        ik.position_m[:] = self._pos
        ik.rotation[:] = self._rot
        xi = self._xi
        # ---- outer loop
        y_ref = self._y_ref
        if reference.leg_velocity_mps is not None:
            y_now = np.asarray(reference.leg_velocity_mps, dtype=float)
            if not np.all(np.isfinite(y_now)):
                raise NonFiniteInputError(f"{self.leg_name}: leg velocity reference holds NaN/inf")
            l_d = lengths
            y_ref[:] = y_now
        else:
            pose_d = reference.pose
            if not math.isfinite(float(pose_d.sum() + reference.pose_rate.sum())):
                raise NonFiniteInputError(f"{self.leg_name}: pose reference holds NaN/inf at t={t_s:.4f} s")
            pos_d, rot_d, unit_d, rho_d = self._ik_d
            ik_d = LegIK(pos_d, rot_d, np.empty(n), unit_d, rho_d)
            pcfg = self.config.position
            ldot_d = self._ldot_d[0] if self._ldot_d_prev is not self._ldot_d[0] else self._ldot_d[1]
            y_now = np.empty(n)
            has_prev = self._ldot_d_prev is not None
            kernels.position_reference(
                self.kin.base_m, self.kin.platform_m, np.asarray(pose_d, dtype=float),
                np.asarray(reference.pose_rate, dtype=float), lengths, pcfg.kp_per_s, pcfg.feedforward,
                pcfg.preview, has_prev, self._ldot_d_prev if has_prev else ldot_d, ik_d.position_m,
                ik_d.rotation, ik_d.lengths_m, ik_d.unit, ik_d.rho_m, self._jac_d, ldot_d, y_now, y_ref)
            # inverse_checked without its finiteness check (just made on the sum)
            self.kin.check_workspace(ik_d, condition=False)
            l_d = ik_d.lengths_m
            if pcfg.feedforward:
                self._ldot_d_prev = ldot_d
        # ---- inner loop
        if self.mpc is not None:
            wrench = reference.external_wrench_n
            if wrench is not None and not math.isfinite(float(np.sum(wrench))):
                raise NonFiniteInputError(f"{self.leg_name}: external wrench holds NaN/inf at t={t_s:.4f} s: {wrench}")
            stance = wrench is not None
            if stance != self._stance:
                self.mpc.reset_disturbance()
                self._stance = stance
            model = self.model.build(jac, ik.rotation, xi[3:], jt_inv, wrench)
            x = rates
            if self._in_flight:             # the velocities once the commands in flight have acted
                for u in self._in_flight:
                    x = model.predict(x, u, self.mpc.disturbance)
            res = self.mpc.update(model, x, y_ref, observe=not stance or self.config.stance_observer)
            thrust, status, ok, iters = res.thrust_n, res.status, res.ok, res.iterations
            if self._in_flight:
                self._in_flight = [*self._in_flight[1:], thrust.copy()]
        elif self.pi is not None:
            ff = np.linalg.solve(jac, self._weight_wrench) if self.pi.config.gravity_feedforward else 0.0
            thrust = self.pi.update(y_now - rates, ff)
            status, ok, iters = self.pi.name, True, 0
        else:  # pragma: no cover - the constructor always sets one loop
            raise RuntimeError("no velocity loop configured")
        self._thrust = thrust
        pose = np.empty(6)
        pose[:3] = ik.position_m
        pose[3:] = matrix_to_rpy(ik.rotation)
        return LegCommand(thrust, status, ok, (time.perf_counter() - t0) * 1e6, iters, fk_iterations,
                          pose, l_d, y_now)

    def _hold(self, t0: float, status: str, fk_iterations: int) -> LegCommand:
        nan = np.full(self.leg.n_actuators, math.nan)
        return LegCommand(self._thrust.copy(), status, False, (time.perf_counter() - t0) * 1e6, 0,
                          fk_iterations, np.full(6, math.nan), nan, nan)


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
