"""Robot model: placement, masses, frame transforms, and bad configs refused by name."""

from __future__ import annotations

import numpy as np
import pytest

from legs.errors import ConfigError
from robot.config import RobotConfig
from robot.frames import foot_leg_from_world, foot_leg_rate_from_world, foot_world_from_leg


def test_defaults_are_consistent() -> None:
    robot = RobotConfig()
    assert robot.n_legs == 6
    assert robot.total_mass_kg() == pytest.approx(250.0 + 6 * (6.422 + 6 * 2.8 + 8.0))
    # the standing height puts the wheels on the ground at the neutral foot pose
    assert robot.standing_height_m() > 1.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"body_mass_kg": -10.0}, "body_mass_kg must be > 0, got -10.0"),
        ({"payload_kg": 500.0}, r"payload_kg must be in \[0, 400.0\] kg"),
        ({"hip_positions_m": ((0, 0, 0), (0.3, 0, 0), (1, 1, 0)), "hip_yaw_rad": (0.0, 0.0, 0.0)},
         "legs 0 and 1 overlap"),
        ({"hip_yaw_rad": (0.0,)}, "hip_yaw_rad must have 6 entries"),
    ],
)
def test_bad_configs_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        RobotConfig(**kwargs)


def test_unknown_keys_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"unknown robot config keys \['body_mas'\]"):
        RobotConfig.from_mapping({"body_mas": 1.0})
    cfg = RobotConfig.from_mapping({"leg": {"platform_mass_kg": 7.0}, "payload_kg": 100})
    assert cfg.leg.platform_mass_kg == 7.0 and cfg.payload_kg == 100


def test_frames_round_trip_and_rates(rng: np.random.Generator) -> None:
    robot = RobotConfig(hip_yaw_rad=(0.1, 0.2, 0.3, -0.1, -0.2, -0.3))
    for _ in range(50):
        body = np.concatenate([rng.normal(size=3), rng.uniform(-0.3, 0.3, 3)])
        foot_leg = np.array([0.05, -0.02, -0.95, 0.02, -0.03, 0.04]) + rng.normal(size=6) * 0.01
        i = int(rng.integers(6))
        world = foot_world_from_leg(robot, i, body, foot_leg)
        assert np.allclose(foot_leg_from_world(robot, i, body, world), foot_leg, atol=1e-12)
        # rate: finite difference of the position map along a body twist and a foot velocity
        twist = rng.normal(size=6)
        v_foot = rng.normal(size=3)
        h = 1e-6
        from legs.rotation import exp_so3, matrix_to_rpy, rpy_to_matrix

        def moved(s: float) -> np.ndarray:
            b = body.copy()
            b[:3] += s * twist[:3]
            b[3:] = matrix_to_rpy(exp_so3(s * twist[3:]) @ rpy_to_matrix(*body[3:]))
            w = world.copy()
            w[:3] += s * v_foot
            return foot_leg_from_world(robot, i, b, w)[:3]

        fd = (moved(h) - moved(-h)) / (2 * h)
        assert np.allclose(foot_leg_rate_from_world(robot, i, body, twist, world, v_foot), fd, atol=1e-7)
