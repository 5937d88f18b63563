"""A numpy rigid-body plant of one Stewart leg, independent of the controller's model.

The platform is a 6-DoF rigid body integrated with ``substeps`` semi-implicit Euler
sub-steps per control period (rotation by the exact SO(3) exponential). Actuator forces act
along the *current* leg directions. Differences from the controller's model (on purpose):

* actuator friction (Table 1), per actuator, opposing its velocity:
  F_fr = (F_preload + mu(v) |f|) tanh(v / v_eps),
  mu(v) = mu_d + (mu_s - mu_d) exp(-(v / v_stribeck)^2)  (a smooth Stribeck law);
* optional actuator masses: each piston plus a third of its cylinder (the swinging rod
  approximation) lumped at its platform joint, adding mass and inertia the model lacks;
* an optional payload (kg) carried at the centroid;
* sub-stepping: the plant sees the force along the legs as they move within a sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legs.config import CONTROL_PERIOD_S, GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError, require_finite
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics
from legs.rotation import exp_so3, matrix_to_rpy, rpy_rate_matrix, rpy_to_matrix


@dataclass(frozen=True)
class LegPlantConfig:
    """Options of the numpy leg plant."""

    sample_time_s: float = CONTROL_PERIOD_S
    """Control period per :meth:`NumpyLegPlant.step` (s)."""
    substeps: int = 10
    """Integration sub-steps per control period."""
    friction: bool = True
    """Actuator friction after Table 1."""
    actuator_masses: bool = True
    """Lump piston + cylinder/3 masses at the platform joints."""
    payload_kg: float = 0.0
    """Extra mass carried at the platform centroid (kg)."""
    stribeck_velocity_mps: float = 0.01
    """Velocity scale of the static-to-dynamic friction transition (m/s)."""

    def __post_init__(self) -> None:
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise ConfigError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        if not self.sample_time_s > 0:
            raise ConfigError(f"sample_time_s must be > 0, got {self.sample_time_s!r}")
        if not (math.isfinite(self.payload_kg) and self.payload_kg >= 0):
            raise ConfigError(f"payload_kg must be a finite number >= 0, got {self.payload_kg!r}")
        if not self.stribeck_velocity_mps > 0:
            raise ConfigError(f"stribeck_velocity_mps must be > 0, got {self.stribeck_velocity_mps!r}")


class NumpyLegPlant:
    """Rigid-body simulation of one leg's platform (implements :class:`legs.interfaces.LegPlant`).

    Args:
        leg: geometry, inertia and friction parameters.
        config: plant options.
    """

    def __init__(self, leg: LegConfig, config: LegPlantConfig = LegPlantConfig()) -> None:
        self.leg = leg
        self.config = config
        self.sample_time_s = config.sample_time_s
        self.kin = Kinematics(leg, "plant")
        self.mass_kg = leg.moving_mass_kg(config.actuator_masses, config.payload_kg)
        self.inertia_body = leg.moving_inertia_kgm2(config.actuator_masses)
        self.inertia_body_inv = np.linalg.inv(self.inertia_body)
        self.external_wrench_n = np.zeros(6)
        """Extra wrench [force; torque about C] in N (and N m), N frame, applied every sub-step."""
        self.reset(0.0, leg.neutral_pose())

    # State ------------------------------------------------------------------------
    def reset(self, t_s: float, pose: np.ndarray, twist: np.ndarray | None = None) -> LegSensors:
        """Place the platform at ``pose`` ``(6,)`` with ``twist`` ``(6,)`` (default at rest)."""
        require_finite("plant reset pose", pose)
        self.t_s = float(t_s)
        self.position_m = np.array(pose[:3], dtype=float)
        self.rotation = rpy_to_matrix(*pose[3:])
        tw = np.zeros(6) if twist is None else np.asarray(twist, dtype=float)
        self.velocity_mps = tw[:3].copy()
        self.omega_radps = tw[3:].copy()
        self.last_friction_n = np.zeros(self.leg.n_actuators)
        return self.sensors()

    @property
    def pose(self) -> np.ndarray:
        """Platform pose ``(6,)``."""
        return np.concatenate([self.position_m, matrix_to_rpy(self.rotation)])

    @property
    def twist(self) -> np.ndarray:
        """Platform twist [rdot; omega] ``(6,)`` in N."""
        return np.concatenate([self.velocity_mps, self.omega_radps])

    def pose_rate(self) -> np.ndarray:
        """Time derivative of the pose ``(6,)`` (Euler-angle rates)."""
        rpy = matrix_to_rpy(self.rotation)
        return np.concatenate([self.velocity_mps, np.linalg.solve(rpy_rate_matrix(*rpy), self.omega_radps)])

    def sensors(self) -> LegSensors:
        """The encoders' reading plus ground truth."""
        ik = self.kin.inverse_rt(self.position_m, self.rotation)
        jac = self.kin.jacobian(ik)
        rates = jac.T @ self.twist
        return LegSensors(self.t_s, ik.lengths_m, rates, self.pose, self.twist)

    def energy_j(self) -> float:
        """Kinetic plus gravitational potential energy (J)."""
        inertia_n = self.rotation @ self.inertia_body @ self.rotation.T
        kin = 0.5 * self.mass_kg * self.velocity_mps @ self.velocity_mps
        kin += 0.5 * self.omega_radps @ inertia_n @ self.omega_radps
        return float(kin + self.mass_kg * GRAVITY_MPS2 * self.position_m[2])

    # Dynamics ---------------------------------------------------------------------
    def _friction(self, rates: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        leg = self.leg
        mu = leg.dynamic_friction_coeff + (leg.static_friction_coeff - leg.dynamic_friction_coeff) * np.exp(
            -((rates / self.config.stribeck_velocity_mps) ** 2)
        )
        return -(leg.friction_preload_n + mu * np.abs(thrust)) * np.tanh(rates / leg.friction_velocity_mps)

    def step(self, thrust_n: np.ndarray) -> LegSensors:
        """Apply thrusts ``(6,)`` (N, along each leg, positive extends) for one period."""
        thrust = np.asarray(thrust_n, dtype=float)
        require_finite("plant thrust_n", thrust)
        if thrust.shape != (self.leg.n_actuators,):
            raise ValueError(f"thrust_n must have shape ({self.leg.n_actuators},), got {thrust.shape}")
        dt = self.sample_time_s / self.config.substeps
        m = self.mass_kg
        gravity = np.array([0.0, 0.0, -GRAVITY_MPS2])
        for _ in range(self.config.substeps):
            ik = self.kin.inverse_rt(self.position_m, self.rotation)
            jac = self.kin.jacobian(ik)
            force = thrust
            if self.config.friction:
                rates = jac.T @ self.twist
                fr = self._friction(rates, thrust)
                self.last_friction_n = fr
                force = thrust + fr
            wrench = jac @ force + self.external_wrench_n
            rot = self.rotation
            inertia_n = rot @ self.inertia_body @ rot.T
            inertia_n_inv = rot @ self.inertia_body_inv @ rot.T
            w = self.omega_radps
            acc = wrench[:3] / m + gravity
            hw = inertia_n @ w
            gyro = np.array([w[1] * hw[2] - w[2] * hw[1], w[2] * hw[0] - w[0] * hw[2], w[0] * hw[1] - w[1] * hw[0]])
            alpha = inertia_n_inv @ (wrench[3:] - gyro)
            self.velocity_mps = self.velocity_mps + dt * acc
            self.omega_radps = w + dt * alpha
            self.position_m = self.position_m + dt * self.velocity_mps
            self.rotation = exp_so3(dt * self.omega_radps) @ rot
        self.t_s += self.sample_time_s
        return self.sensors()
