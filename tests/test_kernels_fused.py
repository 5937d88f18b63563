"""The fused leg cycle (legs.cycle.leg_cycle, one compiled call per controller cycle) against references.

* Closed-loop runs replayed against recorded ones (tests/leg_reference.py says how the data was
  written; first recorded at commit 2d6a5c3, where a cycle was a chain of small compiled calls and
  numpy glue, and matched bit for bit by the fused cycle; re-recorded when the OSQP iteration cap
  went from 200 to 1000): every branch (dense path, OSQP, fallback, stance, velocity reference, no
  feedforward, input delay, PI) to the round-off a closed loop carries across CPUs (see the test).
* The new small kernels (one-step prediction, R to roll-pitch-yaw) against numpy on random inputs.
* The flat workspaces: their views tile the buffer exactly (no two arrays share memory).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from legs import cycle, kernels
from legs.config import LegConfig
from legs.controller import ControllerConfig, LegController
from legs.interfaces import LegReference, LegSensors
from legs.kinematics import Kinematics
from legs.model import LegModel
from legs.mpc import MpcConfig, VelocityMpc
from legs.rotation import matrix_to_rpy, rpy_to_matrix
from tests.conftest import random_count, random_workspace_poses
from tests.leg_reference import cases, run_case

REFERENCE = Path(__file__).parent / "data" / "leg_controller_reference.npz"
REL = 1e-12
TS = 5e-4


REPLAY_REL = 1e-7
"""Largest difference from the recording, per quantity, relative to its scale in the recording.

The recording is bit for bit on the CPU that made it, not across CPUs: the libraries below the
controller (BLAS, libm, OSQP's linear algebra) round differently, and a closed loop carries that
along. Measured by perturbing each case's first thrust by 1e-15 relative: the runs move by at most
1e-8 of a quantity's scale (the velocity case's thrusts; 3e-9 with OSQP on every cycle), and the
Xeon's recording replayed on an AMD EPYC moved by 1.5e-10. The bound is ten times the largest
growth; any change of the arithmetic measured so far moved a case by 4e-3 or more (the OSQP
iteration cap: 1.4). The counters (QP and FK iterations, ok, dense) must match exactly."""


@pytest.mark.parametrize("name", list(cases()))
def test_closed_loop_runs_repeat_the_recorded_ones(name: str) -> None:
    config, mode = cases()[name]
    got = run_case(config, mode)
    with np.load(REFERENCE) as ref:
        want = ref[name]
    assert got.shape == want.shape
    assert np.array_equal(np.isnan(got), np.isnan(want))
    assert np.array_equal(got[:, 24:], want[:, 24:]), "QP or FK iterations, ok or dense differ"
    # scales per quantity (a pose axis that stays near zero is measured against the others)
    for cols in (slice(0, 6), slice(6, 9), slice(9, 12), slice(12, 18), slice(18, 24)):
        scale = max(float(np.nanmax(np.abs(want[:, cols]))), 1e-300)
        diff = float(np.nanmax(np.abs(got[:, cols] - want[:, cols])))
        assert diff <= REPLAY_REL * scale, (cols, diff / scale)


def test_predict_and_rpy_match_numpy(leg: LegConfig, rng: np.random.Generator) -> None:
    kin, model = Kinematics(leg), LegModel(leg, TS, actuator_masses=True)
    for pose in random_workspace_poses(leg, rng, random_count(100)):
        ik = kin.inverse(pose)
        ss = model.build(kin.jacobian(ik), ik.rotation, rng.normal(size=3))
        x, u, dv = rng.normal(size=6) * 0.1, rng.uniform(-700.0, 700.0, 6), rng.normal(size=6)
        want = ss.a @ x + ss.b @ u + ss.bv @ (ss.v + dv)
        got = np.empty(6)
        kernels.predict(ss.a, ss.b, ss.bv, ss.v, dv, x, u, got)
        assert np.max(np.abs(got - want)) <= REL * np.max(np.abs(want))
        assert np.array_equal(ss.predict(x, u, dv), got)
        rpy = np.empty(3)
        kernels.matrix_to_rpy(rpy_to_matrix(*pose[3:]), rpy)
        assert np.array_equal(rpy, matrix_to_rpy(rpy_to_matrix(*pose[3:])))


def _tiles(buffer: np.ndarray, views: tuple[np.ndarray, ...]) -> bool:
    """The views lie in ``buffer`` back to back, in order, and cover it whole."""
    start = buffer.__array_interface__["data"][0]
    offset = 0
    for v in views:
        if v.__array_interface__["data"][0] != start + offset * 8 or not v.flags.c_contiguous:
            return False
        offset += v.size
    return offset == buffer.size


@pytest.mark.parametrize("steps", [2, None])
def test_the_workspaces_are_tiled_by_their_views(leg: LegConfig, steps: int | None) -> None:
    mpc = VelocityMpc(leg, MpcConfig(output_constraint_steps=steps), TS)
    assert _tiles(mpc.work, cycle.mpc_views(mpc.work, mpc._n, mpc._p, mpc._m, mpc._n_rows))
    for delay in (0, 3):
        ctl = LegController(leg, ControllerConfig(input_delay_ticks=delay))
        assert _tiles(ctl.work, cycle.leg_views(ctl.work, leg.n_actuators, ctl._p, delay))


def test_a_cycle_writes_a_fresh_command(leg: LegConfig) -> None:
    """Each command owns its arrays: a later cycle does not rewrite an earlier command."""
    ctl = LegController(leg)
    pose = leg.neutral_pose()
    lengths = ctl.kin.inverse(pose).lengths_m
    s = LegSensors(0.0, lengths, np.zeros(6))
    ctl.reset(0.0, s)
    first = ctl.update(0.0, LegReference(pose), s)
    kept = [first.thrust_n.copy(), first.pose_estimate.copy(), first.length_ref_m.copy()]
    moved = pose.copy()
    moved[2] += 0.01
    ctl.update(TS, LegReference(moved), s)
    assert all(np.array_equal(a, b) for a, b in zip(kept, [first.thrust_n, first.pose_estimate,
                                                           first.length_ref_m], strict=True))
