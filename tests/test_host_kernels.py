"""The host's compiled walking maths (robot/host_kernels.py) against the numpy they replaced, on seeded random inputs.

Each reference below is the host's Python as it was written before the kernel (same operations;
numba's IEEE arithmetic without fastmath): equal to 1e-12 relative (round-off).
"""

from __future__ import annotations

import math

import numpy as np

from gait.blends import smoothstep
from legs.rotation import rpy_to_matrix
from robot import host_kernels as hk
from robot.config import RobotConfig
from tests.conftest import random_count

REL = 1e-12
N = 6


def _close(got: np.ndarray, ref: np.ndarray) -> bool:
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    return float(np.max(np.abs(got - ref), initial=0.0)) <= REL * max(float(np.max(np.abs(ref), initial=0.0)), 1e-300)


def test_stance_weights_are_the_walking_modes_loop(rng: np.random.Generator) -> None:
    out = np.empty(N)
    for _ in range(random_count(500)):
        swing = rng.uniform(size=N) < 0.5
        lift, td = rng.uniform(-1.0, 0.0, N), rng.uniform(0.0, 1.0, N)
        t, tr = rng.uniform(-0.2, 0.2), rng.uniform(0.05, 0.3)
        ref = np.where(swing, 0.0, 1.0)
        for i in np.flatnonzero(swing):
            since, until = t - lift[i], td[i] - t
            if since < tr:
                ref[i] = max(ref[i], smoothstep(1.0 - since / tr))
            if until < tr:
                ref[i] = max(ref[i], smoothstep(1.0 - until / tr))
        hk.stance_weights(t, swing, lift, td, tr, out)
        assert _close(out, ref)


def test_feet_in_world_is_the_per_leg_numpy(rng: np.random.Generator) -> None:
    robot = RobotConfig()
    hips = np.ascontiguousarray(robot.hips_m())
    rots = np.array([robot.hip_rotation(i) for i in range(N)])
    out = np.full((N, 6), 7.0)
    for _ in range(random_count(300)):
        body = np.concatenate([rng.normal(size=3), rng.uniform(-0.5, 0.5, 3)])
        feet = rng.normal(size=(N, 3))
        hk.feet_in_world(body, hips, rots, feet, out)
        r_b = rpy_to_matrix(*body[3:])
        for i in range(N):
            assert _close(out[i, :3], body[:3] + r_b @ (hips[i] + rots[i] @ feet[i]))
        assert np.all(out[:, 3:] == 7.0)                       # the attitude columns are left alone


def test_foot_yaw_is_the_walking_modes_loop(rng: np.random.Generator) -> None:
    for _ in range(random_count(300)):
        stance = np.where(rng.uniform(size=N) < 0.5, 0.0, rng.uniform(0.0, 1.0, N))
        lift, td = rng.uniform(-2.0, 0.0, N), rng.uniform(-0.5, 2.0, N)
        t, t_prev, body_yaw, tr = rng.uniform(0.0, 1.0), rng.choice([-math.inf, -1e-3, 0.5]), rng.normal(), 0.1
        yaw, heading, lift_yaw = rng.normal(size=N) * 0.1, rng.normal(size=N), rng.normal(size=N) * 0.1
        in_air = rng.uniform(size=N) < 0.5
        # WalkingMode._update_yaw as it was written
        r_yaw, r_head, r_lift, r_air = yaw.copy(), heading.copy(), lift_yaw.copy(), in_air.copy()
        for i in range(N):
            if stance[i] > 0.0:
                if r_air[i]:
                    r_head[i] = body_yaw + r_yaw[i]
                    r_air[i] = False
                r_yaw[i] = r_head[i] - body_yaw
            else:
                if not r_air[i]:
                    r_lift[i] = r_yaw[i]
                    r_air[i] = True
                t0 = lift[i] + tr
                span = td[i] - tr - t0
                x = (t - t0) / span if span > 0 else 1.0
                r_yaw[i] = r_lift[i] * (1.0 - smoothstep(x))
        dt = t - t_prev
        r_rate = (r_yaw - yaw) / dt if math.isfinite(dt) and dt > 0 else np.zeros(N)
        rate = np.empty(N)
        hk.foot_yaw(t, t_prev, body_yaw, stance, lift, td, tr, yaw, rate, heading, lift_yaw, in_air)
        assert _close(yaw, r_yaw) and _close(rate, r_rate) and _close(heading, r_head) and _close(lift_yaw, r_lift)
        assert np.array_equal(in_air, r_air)


def test_leg_references_and_statics_check(rng: np.random.Generator) -> None:
    pose, rate = np.full((N, 6), 9.0), np.full((N, 6), 9.0)
    feet, vel, yaw, yaw_rate = rng.normal(size=(N, 3)), rng.normal(size=(N, 3)), rng.normal(size=N), rng.normal(size=N)
    hk.leg_references(feet, vel, yaw, yaw_rate, pose, rate)
    assert np.array_equal(pose[:, :3], feet) and np.array_equal(pose[:, 5], yaw) and np.all(pose[:, 3:5] == 0)
    assert np.array_equal(rate[:, :3], vel) and np.array_equal(rate[:, 5], yaw_rate) and np.all(rate[:, 3:5] == 0)
    tol = 1e-4
    for _ in range(random_count(300)):
        stance, body, f = rng.uniform(size=N), rng.normal(size=6), rng.normal(size=(N, 6))
        s2 = stance.copy() if rng.uniform() < 0.7 else stance + rng.choice([0.0, 1e-15])
        b2 = body + rng.normal(size=6) * tol * rng.choice([0.1, 2.0])
        f2 = f + rng.normal(size=(N, 6)) * tol * rng.choice([0.1, 2.0])
        # StanceStatics.wrenches's check as it was written
        ref = (tuple(float(s) for s in s2) == tuple(float(s) for s in stance)
               and np.max(np.abs(b2 - body)) < tol and np.max(np.abs(f2 - f)) < tol)
        assert hk.statics_unchanged(s2, stance, b2, body, f2, f, tol) == bool(ref)
    assert not hk.statics_unchanged(stance, stance, np.full(6, np.nan), body, f, f, tol)
    assert hk.all_finite(np.zeros(6)) and not hk.all_finite(np.array([0.0, np.nan]))
