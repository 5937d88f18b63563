"""The compiled statics (robot/host_kernels.py: least_norm_forces, stance_wrenches) against the numpy they replaced.

Each reference below is the numpy the project solved the statics with before the kernels
(``numpy.linalg.lstsq`` on the scaled equilibrium matrix, then the wrench of each force about
its foot in the leg frame), on seeded random stances: support weights with zeros, fractions and
ones, and the rank-deficient layouts (one contact, two contacts, collinear contacts) where the
least-squares solution is not an equilibrium. The kernels call the same LAPACK routine with
numpy's rcond, so the two agree to round-off (1e-12 relative; on this machine they are equal).
"""

from __future__ import annotations

import numpy as np
import pytest

from legs.config import GRAVITY_MPS2
from legs.rotation import rpy_to_matrix, skew
from robot import host_kernels as hk
from robot.config import RobotConfig
from robot.host_common import StanceStatics
from robot.statics import centre_of_mass_body_m, centre_of_mass_m, least_norm_ground_forces_n
from tests.conftest import random_count

REL = 1e-12
N = 6


def _close(got: np.ndarray, ref: np.ndarray) -> bool:
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    return float(np.max(np.abs(got - ref), initial=0.0)) <= REL * max(float(np.max(np.abs(ref), initial=0.0)), 1e-300)


def _lstsq_forces(contacts: np.ndarray, com: np.ndarray, weight_n: float, support: np.ndarray) -> np.ndarray:
    """robot.statics.least_norm_ground_forces_n as numpy solved it."""
    weights = np.asarray(support, dtype=float)
    idx = np.flatnonzero(weights > 0)
    out = np.zeros((len(contacts), 3))
    if idx.size == 0:
        return out
    a = np.zeros((6, 3 * idx.size))
    for j, k in enumerate(idx):
        a[:3, 3 * j:3 * j + 3] = np.eye(3)
        a[3:, 3 * j:3 * j + 3] = skew(contacts[k] - com)
    b = np.array([0.0, 0.0, weight_n, 0.0, 0.0, 0.0])
    scale = np.repeat(np.sqrt(weights[idx]), 3)
    sol, *_ = np.linalg.lstsq(a * scale, b, rcond=None)
    out[idx] = (scale * sol).reshape(idx.size, 3)
    return out


def _wrench(robot: RobotConfig, i: int, body: np.ndarray, feet: np.ndarray, force: np.ndarray) -> np.ndarray:
    """robot.statics.foot_wrench_in_leg_n as numpy computed it."""
    r_n = rpy_to_matrix(*body[3:]) @ robot.hip_rotation(i)
    contact = feet[i, :3].copy()
    contact[2] -= robot.foot_to_wheel_contact_m()
    f = r_n.T @ force
    arm = r_n.T @ (contact - feet[i, :3])
    return np.concatenate([f, np.cross(arm, f)])


def _support(rng: np.random.Generator) -> np.ndarray:
    w = np.where(rng.uniform(size=N) < 0.3, 0.0, rng.uniform(size=N))
    w[rng.uniform(size=N) < 0.4] = 1.0
    return w


def test_least_norm_forces_are_numpys_lstsq(rng: np.random.Generator) -> None:
    out = np.empty((N, 3))
    for _ in range(random_count(400)):
        contacts = rng.normal(size=(N, 3))
        com = rng.normal(size=3)
        weight = rng.uniform(100.0, 10000.0)
        w = _support(rng)
        hk.least_norm_forces(contacts, com, weight, w, out)
        assert _close(out, _lstsq_forces(contacts, com, weight, w))


def test_least_norm_forces_on_rank_deficient_layouts_are_numpys_lstsq(rng: np.random.Generator) -> None:
    out = np.empty((N, 3))
    for _ in range(random_count(100)):
        contacts = rng.normal(size=(N, 3))
        com = rng.normal(size=3)
        # contacts 0, 1, 2 on one line through the first two
        contacts[2] = contacts[0] + rng.uniform(-2.0, 2.0) * (contacts[1] - contacts[0])
        for w in (np.eye(N)[rng.integers(N)], np.array([1.0, 0.5, 0, 0, 0, 0]), np.array([1.0, 1.0, 0.3, 0, 0, 0]),
                  np.zeros(N)):
            hk.least_norm_forces(contacts, com, 4000.0, w, out)
            assert _close(out, _lstsq_forces(contacts, com, 4000.0, w))


def test_the_statics_entry_point_takes_a_bool_stance_and_names_bad_shapes(rng: np.random.Generator) -> None:
    contacts, com = rng.normal(size=(N, 3)), rng.normal(size=3)
    stance = np.array([False, True, False, True, False, True])
    assert _close(least_norm_ground_forces_n(contacts, com, 5000.0, stance),
                  _lstsq_forces(contacts, com, 5000.0, stance))
    with pytest.raises(ValueError, match=r"\(5,\)"):
        least_norm_ground_forces_n(contacts, com, 5000.0, stance[:5])


def _standing_statics() -> tuple[RobotConfig, StanceStatics, np.ndarray, np.ndarray]:
    """The robot, its stance statics, a level body at standing height and every foot under its hip."""
    robot = RobotConfig()
    body = np.array([0.0, 0.0, robot.standing_height_m(), 0.0, 0.0, 0.0])
    feet = np.zeros((N, 6))
    feet[:, :3] = robot.hips_m()
    return robot, StanceStatics(robot, 1e-3), body, feet


def test_stance_statics_refuses_bad_shapes() -> None:
    """The compiled solve reads its arrays unchecked: a wrong shape is refused first, by name."""
    robot, statics, body, feet = _standing_statics()
    with pytest.raises(ValueError, match=r"feet \(4, 6\)"):
        statics.wrenches(body, np.ones(N), feet[:4])
    with pytest.raises(ValueError, match=r"stance weights \(5,\)"):
        statics.wrenches(body, np.ones(5), feet)
    with pytest.raises(ValueError, match=r"body pose \(3,\)"):
        statics.wrenches(body[:3], np.ones(N), feet)


def test_stance_wrenches_are_the_per_leg_numpy(rng: np.random.Generator) -> None:
    robot = RobotConfig()
    rots = np.ascontiguousarray(np.array([robot.hip_rotation(i) for i in range(N)]))
    com_body = centre_of_mass_body_m(robot)
    weight = robot.total_mass_kg() * GRAVITY_MPS2
    drop = robot.foot_to_wheel_contact_m()
    ground, wrenches = np.empty((N, 3)), np.full((N, 6), 7.0)
    for _ in range(random_count(300)):
        body = np.concatenate([rng.normal(size=3) * 0.3, rng.uniform(-0.4, 0.4, 3)])
        feet = np.zeros((N, 6))
        feet[:, :3] = robot.hips_m() + rng.normal(size=(N, 3)) * 0.2
        feet[:, 3:] = rng.uniform(-0.2, 0.2, (N, 3))           # attitudes: the statics read positions only
        w = _support(rng)
        hk.stance_wrenches(body, feet, w, rots, com_body, drop, weight, ground, wrenches)
        contacts = feet[:, :3].copy()
        contacts[:, 2] -= drop
        ref_ground = _lstsq_forces(contacts, centre_of_mass_m(robot, body), weight, w)
        assert _close(ground, ref_ground)
        for i in range(N):
            ref = _wrench(robot, i, body, feet, ref_ground[i]) if w[i] > 0 else np.zeros(6)
            assert _close(wrenches[i], ref)


def test_stance_statics_hands_out_new_wrenches_on_a_new_solve() -> None:
    """References already handed out keep their wrenches when the statics are solved again."""
    robot, statics, body, feet = _standing_statics()
    first = statics.wrenches(body, np.ones(N), feet)
    kept = first.copy()
    second = statics.wrenches(body, np.array([0.0, 1.0, 0.0, 1.0, 0.0, 1.0]), feet)
    assert np.array_equal(first, kept) and second is not first
    # level body, hips yawed about z only: the tripod's three wheels carry the whole weight upwards
    # (1e-9 relative: round-off of a least-squares solve), the legs in the air nothing
    assert abs(float(second[1::2, 2].sum()) - robot.weight_n()) <= 1e-9 * robot.weight_n()
    assert np.all(second[0::2] == 0.0)
