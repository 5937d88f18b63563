"""The numpy leg plant obeys rigid-body physics."""

from __future__ import annotations

import numpy as np
import pytest

from legs.config import GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError, NonFiniteInputError
from sim.leg_plant import LegPlantConfig, NumpyLegPlant


def test_free_fall(leg: LegConfig) -> None:
    plant = NumpyLegPlant(leg, LegPlantConfig(friction=False))
    plant.reset(0.0, leg.neutral_pose())
    for _ in range(200):
        s = plant.step(np.zeros(6))
    t = 200 * 5e-4
    # semi-implicit Euler: exact velocity, position within g t dt / 2
    assert s.true_twist[2] == pytest.approx(-GRAVITY_MPS2 * t, rel=1e-12)
    dt = 5e-4 / plant.config.substeps
    assert s.true_pose[2] == pytest.approx(leg.neutral_pose()[2] - 0.5 * GRAVITY_MPS2 * t**2,
                                           abs=GRAVITY_MPS2 * t * dt)


def test_torque_free_spin_conserves_angular_momentum_and_energy(leg: LegConfig) -> None:
    """No thrust, no gravity effect on rotation: L = I_N omega is constant; so is the kinetic
    energy (to the integrator's O(dt) error, 1e-6 relative over this run).
    """
    plant = NumpyLegPlant(leg, LegPlantConfig(friction=False))
    plant.reset(0.0, leg.neutral_pose(), np.array([0, 0, 0, 1.5, -0.7, 2.0]))

    def momentum_and_energy() -> tuple[np.ndarray, float]:
        inertia_n = plant.rotation @ plant.inertia_body @ plant.rotation.T
        w = plant.omega_radps
        return inertia_n @ w, 0.5 * w @ inertia_n @ w

    l0, e0 = momentum_and_energy()
    for _ in range(400):
        plant.step(np.zeros(6))
    l1, e1 = momentum_and_energy()
    assert np.allclose(l1, l0, rtol=2e-3, atol=1e-9)   # first-order integrator, dt = 50 us, |w| dt ~ 1e-4
    assert e1 == pytest.approx(e0, rel=2e-3)


def test_static_hold_thrusts_hold_the_platform(leg: LegConfig) -> None:
    from legs.kinematics import Kinematics

    plant = NumpyLegPlant(leg, LegPlantConfig(friction=False))
    plant.reset(0.0, leg.neutral_pose())
    kin = Kinematics(leg)
    jac = kin.jacobian(kin.inverse(leg.neutral_pose()))
    hold = np.linalg.solve(jac, np.array([0, 0, plant.mass_kg * GRAVITY_MPS2, 0, 0, 0]))
    for _ in range(400):
        s = plant.step(hold)
    assert np.max(np.abs(s.true_pose - leg.neutral_pose())) < 1e-12


def test_friction_dissipates_energy(leg: LegConfig) -> None:
    plant = NumpyLegPlant(leg, LegPlantConfig(friction=True))
    plant.reset(0.0, leg.neutral_pose(), np.array([0.1, 0, 0.05, 0, 0.3, 0]))
    from legs.kinematics import Kinematics

    kin = Kinematics(leg)
    jac = kin.jacobian(kin.inverse(leg.neutral_pose()))
    hold = np.linalg.solve(jac, np.array([0, 0, plant.mass_kg * GRAVITY_MPS2, 0, 0, 0]))
    energies = []
    for _ in range(200):
        plant.step(hold)
        energies.append(plant.energy_j() - (hold @ plant.sensors().lengths_m))  # work of constant thrusts
    # friction only ever removes energy (to the integrator's noise)
    assert energies[-1] < energies[0]
    assert np.all(np.diff(energies) < 1e-6)


def test_bad_input(leg: LegConfig) -> None:
    plant = NumpyLegPlant(leg)
    with pytest.raises(NonFiniteInputError, match="plant thrust_n"):
        plant.step(np.array([0, 0, np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match=r"thrust_n must have shape \(6,\)"):
        plant.step(np.zeros(5))
    with pytest.raises(ConfigError, match="payload_kg must be a finite number >= 0"):
        LegPlantConfig(payload_kg=-3.0)
