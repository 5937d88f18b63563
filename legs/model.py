"""The paper's Newton-Euler leg model, discretised into leg-velocity state space.

Corrected equations (docs/leg-model.md, after MODEL-NOTES):

    xi = [rdot; omega] (N frame), I_N = R J R^T, M_p = blockdiag(m I3, I_N)
    xi(k+1) = A_s xi(k) + Ts M_p^-1 J_p f(k) + Ts [g; 0]
    A_s = blockdiag(I3, I3 - Ts I_N^-1 Omega I_N)
    x = ldot = J_p^T xi:
    x(k+1) = A_sk x(k) + B_sk u(k) + B_vk v(k)
    A_sk = J_p^T A_s J_p^-T,  B_sk = Ts J_p^T M_p^-1 J_p,  B_vk = Ts J_p^T,  v = [g; 0] + d

R, Omega and J_p are frozen over one sample and over the prediction horizon; the model is
rebuilt every control cycle (linear time-varying). ``d`` is the disturbance acceleration
estimate of the offset-free MPC (zero in the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from legs import kernels
from legs.config import GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError, SingularJacobianError


@dataclass(frozen=True)
class LegStateSpace:
    """Discrete leg-velocity model valid at one control cycle.

    Attributes:
        a: A_sk ``(6, 6)``.
        b: B_sk ``(6, 6)`` (per N of thrust).
        bv: B_vk ``(6, 6)`` (per m/s^2 of twist acceleration).
        v: nominal disturbance v = [g; 0] ``(6,)`` (m/s^2 and rad/s^2).
        jacobian: J_p used ``(6, 6)``.
        condition: 1-norm condition number of J_p.
        jacobian_t_inv: J_p^-T ``(6, 6)``.
    """

    a: np.ndarray
    b: np.ndarray
    bv: np.ndarray
    v: np.ndarray
    jacobian: np.ndarray
    condition: float
    jacobian_t_inv: np.ndarray

    def predict(self, x: np.ndarray, u: np.ndarray, dv: np.ndarray | None = None) -> np.ndarray:
        """One-step prediction x(k+1) ``(6,)`` from x(k), thrusts u(k) and extra disturbance dv."""
        out = np.empty(self.a.shape[0])
        kernels.predict(self.a, self.b, self.bv, self.v, np.zeros(self.v.shape[0]) if dv is None else
                        np.asarray(dv, dtype=float), np.asarray(x, dtype=float), np.asarray(u, dtype=float), out)
        return out


class LegModel:
    """Builds :class:`LegStateSpace` from the current pose and angular velocity.

    Args:
        config: leg configuration (mass, inertia, condition limit).
        sample_time_s: Ts of the discretisation.
        mass_kg: moving mass the model assumes (default: the config's platform mass, plus
            the lumped actuator masses when ``actuator_masses``).
        leg_name: quoted in error messages.
        actuator_masses: include the lumped actuator masses in mass and inertia (beyond the
            paper, whose model ignores them; False gives the paper's model).
        inertia_kgm2: inertia ``(3, 3)`` about the centroid in frame B, overriding the config's
            (a robot leg adds its wheel).
    """

    def __init__(self, config: LegConfig, sample_time_s: float, mass_kg: float | None = None,
                 leg_name: str = "leg", actuator_masses: bool = False,
                 inertia_kgm2: np.ndarray | None = None) -> None:
        if not sample_time_s > 0.0:
            raise ConfigError(f"sample_time_s must be > 0, got {sample_time_s!r}")
        self.config = config
        self.sample_time_s = float(sample_time_s)
        self.mass_kg = config.moving_mass_kg(actuator_masses) if mass_kg is None else float(mass_kg)
        if not self.mass_kg > 0.0:
            raise ConfigError(f"model mass_kg must be > 0, got {mass_kg!r}")
        self.leg_name = leg_name
        self._j_body = (config.moving_inertia_kgm2(actuator_masses) if inertia_kgm2 is None
                        else np.array(inertia_kgm2, dtype=float))
        if self._j_body.shape != (3, 3) or not np.all(np.linalg.eigvalsh(self._j_body) > 0):
            raise ConfigError(f"model inertia must be a (3, 3) positive definite matrix, got {self._j_body!r}")
        self._j_body = np.ascontiguousarray(self._j_body)
        self._j_body_inv = np.ascontiguousarray(np.linalg.inv(self._j_body))
        self._v = np.array([0.0, 0.0, -GRAVITY_MPS2, 0.0, 0.0, 0.0])

    @property
    def inertia_kgm2(self) -> np.ndarray:
        """The inertia J the model assumes ``(3, 3)`` (frame B, kg m^2)."""
        return self._j_body

    @property
    def inertia_inv(self) -> np.ndarray:
        """J^-1 ``(3, 3)``."""
        return self._j_body_inv

    @property
    def v_nominal(self) -> np.ndarray:
        """The nominal disturbance v = [g; 0] ``(6,)`` (m/s^2, rad/s^2)."""
        return self._v

    def build(self, jacobian: np.ndarray, rotation: np.ndarray, omega_radps: np.ndarray,
              jacobian_t_inv: np.ndarray | None = None,
              external_wrench_n: np.ndarray | None = None) -> LegStateSpace:
        """Model at the current J_p ``(6, 6)``, R ``(3, 3)`` and omega ``(3,)`` (N frame).

        ``jacobian_t_inv`` (J_p^-T), when the caller has it already, saves an inversion; the
        conditioning check is made either way. ``external_wrench_n`` (a measured wrench on the
        platform, N and N m, frame N) is added to v as the accelerations it causes,
        [F / m; I_N^-1 tau].

        Raises:
            SingularJacobianError: cond(J_p) above the config's condition_limit.
        """
        jac = np.ascontiguousarray(jacobian, dtype=float)
        if jacobian_t_inv is None:
            jt_inv = np.empty((6, 6))
            if not kernels.inverse(jac.T, jt_inv, np.empty((6, 12))):
                raise SingularJacobianError(f"{self.leg_name}: J_p is singular; refusing to invert it")
        else:
            jt_inv = jacobian_t_inv
        cond = kernels.condition_1norm(jac.T, jt_inv)
        if not cond <= self.config.condition_limit:
            raise SingularJacobianError(
                f"{self.leg_name}: J_p condition number {cond:.3g} exceeds "
                f"condition_limit={self.config.condition_limit}; refusing to invert it"
            )
        a, b, bv, v = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6)), np.empty(6)
        has_wrench = external_wrench_n is not None
        kernels.leg_model(jac, jt_inv, np.ascontiguousarray(rotation, dtype=float),
                          np.asarray(omega_radps, dtype=float), self._j_body, self._j_body_inv, self.mass_kg,
                          self.sample_time_s, self._v,
                          np.asarray(external_wrench_n, dtype=float) if has_wrench else self._v,
                          has_wrench, a, b, bv, v)
        return LegStateSpace(a, b, bv, v, jacobian, cond, jt_inv)
