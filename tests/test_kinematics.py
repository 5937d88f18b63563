"""Kinematics: IK/FK round trips, the Jacobian against finite differences, workspace errors."""

from __future__ import annotations

import numpy as np
import pytest

from legs.config import LegConfig
from legs.errors import NonFiniteInputError, SingularJacobianError, WorkspaceError
from legs.kinematics import FKStatus, Kinematics, checked_solve_transpose
from legs.rotation import exp_so3, matrix_to_rpy, rpy_rate_matrix, rpy_to_matrix
from tests.conftest import random_count, random_workspace_poses


def test_rotation_helpers_round_trip(rng: np.random.Generator) -> None:
    for _ in range(random_count(200)):
        rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        rot = rpy_to_matrix(*rpy)
        assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-14)
        assert np.allclose(matrix_to_rpy(rot), rpy, atol=1e-12)
        phi = rng.normal(size=3)
        # exp(phi) rotates phi onto itself and is orthonormal
        e = exp_so3(phi)
        assert np.allclose(e @ phi, phi, atol=1e-12) and np.allclose(e @ e.T, np.eye(3), atol=1e-14)
        # E maps Euler rates to omega: compare with the finite difference of R
        rate = rng.normal(size=3)
        h = 1e-7
        dr = (rpy_to_matrix(*(rpy + h * rate)) - rpy_to_matrix(*(rpy - h * rate))) / (2 * h)
        w = dr @ rot.T
        omega = np.array([w[2, 1], w[0, 2], w[1, 0]])
        assert np.allclose(rpy_rate_matrix(*rpy) @ rate, omega, atol=1e-7)


def test_ik_fk_round_trip(leg: LegConfig, rng: np.random.Generator) -> None:
    kin = Kinematics(leg)
    for pose in random_workspace_poses(leg, rng, random_count(200)):
        lengths = kin.inverse(pose).lengths_m
        fk = kin.forward(lengths)  # cold start from neutral
        assert fk.status is FKStatus.CONVERGED, fk
        # 1e-9 m / 1e-9 rad: the residual tolerance is 1e-10 m on the lengths; with
        # cond(J_p) ~ 50 that bounds the pose error near 5e-9 in the worst direction,
        # and in practice Newton's last step lands far below it.
        assert np.max(np.abs(fk.pose[:3] - pose[:3])) <= 1e-9
        assert np.max(np.abs(fk.pose[3:] - pose[3:])) <= 1e-9


def test_fk_warm_start_at_control_rate_needs_at_most_three_iterations(leg: LegConfig) -> None:
    kin = Kinematics(leg)
    prev = leg.neutral_pose()
    worst = 0
    for k in range(2000):  # 1 s of a 4 Hz pitch sine sampled at 2 kHz
        pose = leg.neutral_pose()
        pose[4] += 0.0873 * np.sin(2 * np.pi * 4.0 * k * 5e-4)
        pose[0] += 0.05 * np.sin(2 * np.pi * 1.0 * k * 5e-4)
        fk = kin.forward(kin.inverse(pose).lengths_m, prev, tol_m=1e-10)
        assert fk.converged and fk.residual_m <= 1e-10
        worst = max(worst, fk.iterations)
        prev = fk.pose
    assert worst <= 3


def test_jacobian_matches_finite_differences(leg: LegConfig, rng: np.random.Generator) -> None:
    kin = Kinematics(leg)
    h = 1e-6
    for pose in random_workspace_poses(leg, rng, random_count(50)):
        ik = kin.inverse(pose)
        jac = kin.jacobian(ik)
        xi = rng.normal(size=6)  # twist [rdot; omega] in N
        plus = kin.inverse_rt(ik.position_m + h * xi[:3], exp_so3(h * xi[3:]) @ ik.rotation).lengths_m
        minus = kin.inverse_rt(ik.position_m - h * xi[:3], exp_so3(-h * xi[3:]) @ ik.rotation).lengths_m
        # central difference: truncation O(h^2 |l'''|) ~ 1e-12, rounding ~ 1e-16 / h = 1e-10
        assert np.allclose((plus - minus) / (2 * h), jac.T @ xi, atol=1e-8)


def test_jacobian_maps_thrusts_to_the_platform_wrench(leg: LegConfig, rng: np.random.Generator) -> None:
    kin = Kinematics(leg)
    ik = kin.inverse(random_workspace_poses(leg, rng, 1)[0])
    f = rng.normal(size=6) * 100
    force = (ik.unit * f[:, None]).sum(axis=0)
    torque = np.cross(ik.rho_m, ik.unit * f[:, None]).sum(axis=0)
    assert np.allclose(kin.jacobian(ik) @ f, np.concatenate([force, torque]), atol=1e-10)


@pytest.mark.parametrize(
    ("delta", "match"),
    [
        ([0, 0, 0.35, 0, 0, 0], r"leg 2: actuator \d length .* below the stroke limit length_min_m=0.85"),
        ([0, 0, -0.30, 0, 0, 0], r"leg 2: actuator \d length .* above the stroke limit length_max_m=1.25"),
        ([0.6, 0, 0.15, 0, 0, 0], r"leg 2: actuator \d base joint angle .* exceeds base_cone_limit_deg=35"),
        ([0, 0, 0, 0.7, 0, 0], r"leg 2: actuator \d platform joint angle .* exceeds platform_cone_limit_deg=35"),
    ],
)
def test_workspace_errors_name_leg_quantity_and_limit(leg: LegConfig, delta: list, match: str) -> None:
    kin = Kinematics(leg, "leg 2")
    with pytest.raises(WorkspaceError, match=match):
        kin.inverse_checked(leg.neutral_pose() + np.array(delta))


def test_condition_limit_is_checked() -> None:
    tight = LegConfig(condition_limit=20.0)  # neutral 1-norm condition is about 51
    with pytest.raises(WorkspaceError, match=r"Jacobian condition number .* exceeds condition_limit=20"):
        Kinematics(tight, "leg 0").inverse_checked(tight.neutral_pose())


def test_singular_jacobian_is_refused() -> None:
    jac = np.eye(6)
    jac[:, 5] = jac[:, 4]  # two identical columns: exactly singular
    with pytest.raises(SingularJacobianError, match="refusing to invert"):
        checked_solve_transpose(jac, np.ones(6), 400.0, "leg 1")


def test_nan_is_refused(leg: LegConfig) -> None:
    kin = Kinematics(leg, "leg 4")
    with pytest.raises(NonFiniteInputError, match="leg 4 pose holds non-finite values at flat index \\[3\\]"):
        kin.inverse(np.array([0, 0, -0.9, np.nan, 0, 0]))
    with pytest.raises(NonFiniteInputError, match="leg 4 lengths"):
        kin.forward(np.full(6, np.inf))


def test_fk_reports_unreachable_lengths(leg: LegConfig) -> None:
    kin = Kinematics(leg)
    # legs 0 and 1 share nearly the same base joint region; asking 0.2 m vs 3 m cannot close
    lengths = np.array([0.2, 3.0, 0.2, 3.0, 0.2, 3.0])
    fk = kin.forward(lengths, max_iterations=30)
    assert not fk.converged
    assert fk.status in (FKStatus.DIVERGED, FKStatus.MAX_ITERATIONS, FKStatus.SINGULAR)
    assert fk.residual_m > 1e-3
