"""The corrected leg model (MODEL-NOTES eqs. 1-14) against the numpy plant."""

from __future__ import annotations

import numpy as np
import pytest

from legs.config import GRAVITY_MPS2, LegConfig
from legs.errors import SingularJacobianError
from legs.kinematics import Kinematics
from legs.model import LegModel
from sim.leg_plant import LegPlantConfig, NumpyLegPlant
from tests.conftest import random_count, random_workspace_poses

TS = 5e-4


def _one_step_cases(leg: LegConfig, rng: np.random.Generator, count: int, model_masses: bool):
    kin = Kinematics(leg)
    plant = NumpyLegPlant(leg, LegPlantConfig(friction=False, actuator_masses=True, substeps=20))
    model = LegModel(leg, TS, actuator_masses=model_masses)
    for pose in random_workspace_poses(leg, rng, count):
        twist = rng.normal(size=6) * np.array([0.2, 0.2, 0.2, 1.0, 1.0, 1.0])
        s0 = plant.reset(0.0, pose, twist)
        ik = kin.inverse(pose)
        jac = kin.jacobian(ik)
        ss = model.build(jac, ik.rotation, twist[3:])
        thrust = rng.uniform(-300.0, 300.0, 6)
        predicted = ss.predict(s0.rates_mps, thrust)
        s1 = plant.step(thrust)
        jac1 = kin.jacobian(kin.inverse(s1.true_pose))
        yield jac, jac1, twist, s0, s1, predicted


def test_one_step_prediction_matches_the_plant(leg: LegConfig, rng: np.random.Generator) -> None:
    """The model freezes J_p over a sample (the paper's assumption), so it misses the
    convective term (J_p(k+1) - J_p(k))^T xi(k) of ldot = J_p^T xi. With that term added
    back, what remains is second order: (J_p(k+1) - J_p(k))^T (xi(k+1) - xi(k)) plus the
    Euler discretisation of the gyroscopic term, bounded by |dJ| |dxi| (+ 1e-6 m/s).
    """
    for jac, jac1, twist, _s0, s1, predicted in _one_step_cases(leg, rng, random_count(100), model_masses=True):
        convective = (jac1 - jac).T @ twist
        second_order = np.linalg.norm(jac1 - jac, 2) * np.linalg.norm(s1.true_twist - twist) + 1e-6
        assert np.max(np.abs(predicted + convective - s1.rates_mps)) <= second_order
        # and the convective term itself is small: |dJ| |xi|, ~1e-4 m/s at these speeds
        convective_bound = np.linalg.norm(jac1 - jac, 2) * np.linalg.norm(twist)
        assert np.max(np.abs(predicted - s1.rates_mps)) <= convective_bound + second_order


def test_the_papers_model_misses_the_actuator_masses(leg: LegConfig, rng: np.random.Generator) -> None:
    """Without the lumped actuator masses the model overestimates the acceleration: its
    predicted velocity change is larger than the plant's, consistently.
    """
    errs_paper, errs_ours = [], []
    cases = list(_one_step_cases(leg, np.random.default_rng(7), random_count(30), model_masses=False))
    ours = list(_one_step_cases(leg, np.random.default_rng(7), random_count(30), model_masses=True))
    for (_, _, _, s0, s1, pred_paper), (_, _, _, _, _, pred_ours) in zip(cases, ours, strict=True):
        errs_paper.append(np.linalg.norm(pred_paper - s1.rates_mps))
        errs_ours.append(np.linalg.norm(pred_ours - s1.rates_mps))
        dv_model = np.linalg.norm(pred_paper - s0.rates_mps)
        dv_plant = np.linalg.norm(s1.rates_mps - s0.rates_mps)
        assert dv_model > dv_plant
    assert np.median(errs_paper) > 10 * np.median(errs_ours)


def test_gravity_enters_through_v(leg: LegConfig) -> None:
    """With zero thrust at rest the model predicts free fall: ldot(k+1) = Ts J^T [g; 0]."""
    kin = Kinematics(leg)
    ik = kin.inverse(leg.neutral_pose())
    jac = kin.jacobian(ik)
    ss = LegModel(leg, TS).build(jac, ik.rotation, np.zeros(3))
    expected = TS * jac.T @ np.array([0, 0, -GRAVITY_MPS2, 0, 0, 0])
    assert np.allclose(ss.predict(np.zeros(6), np.zeros(6)), expected, atol=1e-15)
    # static hold: the thrusts J^-1 [m g; 0] keep the platform still
    hold = np.linalg.solve(jac, np.array([0, 0, LegModel(leg, TS).mass_kg * GRAVITY_MPS2, 0, 0, 0]))
    assert np.allclose(ss.predict(np.zeros(6), hold), 0.0, atol=1e-14)


def test_singular_jacobian_is_refused(leg: LegConfig) -> None:
    model = LegModel(leg, TS, leg_name="leg 5")
    jac = np.eye(6)
    jac[:, 2] = jac[:, 1]
    with pytest.raises(SingularJacobianError, match="leg 5: J_p"):
        model.build(jac, np.eye(3), np.zeros(3))
    nearly = np.diag([1, 1, 1, 1, 1, 1e-6])
    with pytest.raises(SingularJacobianError, match=r"leg 5: J_p condition number 1e\+06 exceeds condition_limit=400"):
        model.build(nearly, np.eye(3), np.zeros(3))


def test_model_structure(leg: LegConfig, rng: np.random.Generator) -> None:
    """A_sk = J^T A_s J^-T reduces to I without rotation; B_sk is symmetric positive definite."""
    kin = Kinematics(leg)
    pose = random_workspace_poses(leg, rng, 1)[0]
    ik = kin.inverse(pose)
    jac = kin.jacobian(ik)
    ss = LegModel(leg, TS).build(jac, ik.rotation, np.zeros(3))
    assert np.allclose(ss.a, np.eye(6), atol=1e-12)
    assert np.allclose(ss.b, ss.b.T, atol=1e-14) and np.all(np.linalg.eigvalsh(ss.b) > 0)
    spin = LegModel(leg, TS).build(jac, ik.rotation, np.array([0.0, 0.0, 2.0]))
    assert not np.allclose(spin.a, np.eye(6))
