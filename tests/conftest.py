"""Shared fixtures: seeded random generators with an adjustable count (NAZA_TEST_COUNT)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from legs.config import LegConfig
from legs.kinematics import Kinematics


def random_count(default: int) -> int:
    """Number of random cases, scaled by the environment variable NAZA_TEST_COUNT (a factor)."""
    return max(1, int(default * float(os.environ.get("NAZA_TEST_COUNT", "1"))))


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: every run draws the same cases."""
    return np.random.default_rng(20201230)


@pytest.fixture
def leg() -> LegConfig:
    """The default BIT-NAZA leg."""
    return LegConfig()


def random_workspace_poses(leg: LegConfig, rng: np.random.Generator, count: int) -> np.ndarray:
    """``(count, 6)`` poses drawn in a box around neutral, kept only if inside the workspace."""
    kin = Kinematics(leg)
    span = np.array([0.16, 0.16, 0.10, 0.15, 0.15, 0.15])
    out = []
    while len(out) < count:
        pose = leg.neutral_pose() + rng.uniform(-span, span)
        if kin.in_workspace(pose):
            out.append(pose)
    return np.array(out)
