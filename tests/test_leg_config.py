"""Leg configuration: defaults from Table 1, every bad value named in its error."""

from __future__ import annotations

import numpy as np
import pytest

from legs.config import LegConfig
from legs.errors import ConfigError


def test_defaults_are_table1(leg: LegConfig) -> None:
    assert leg.base_diameter_m == 0.488 and leg.platform_diameter_m == 0.340
    assert leg.joint_plane_height_m == 0.976 and leg.platform_mass_kg == 6.422
    assert leg.platform_inertia_kgm2 == (0.3246, 0.3246, 0.6439) and leg.thrust_limit_n == 700.0
    # the joints lie on the two circles, platform below the base by the plane distance
    assert np.allclose(np.linalg.norm(leg.base_joints_m(), axis=1), 0.244)
    assert np.allclose(np.linalg.norm(leg.platform_joints_m(), axis=1), 0.170)
    assert leg.neutral_pose()[2] == -0.976


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"platform_mass_kg": -1.0}, "platform_mass_kg must be > 0"),
        ({"thrust_limit_n": float("nan")}, "thrust_limit_n must be a finite number"),
        ({"length_min_m": 1.3}, r"length_min_m \(1.3\) must be < length_max_m"),
        ({"base_half_angle_deg": 61.0}, "joint half angles must be < 60 deg"),
        ({"platform_inertia_kgm2": (0.1, 0.1, 0.5)}, "triangle inequality"),
        ({"dynamic_friction_coeff": 0.2}, "dynamic_friction_coeff"),
        ({"length_max_m": 0.95}, "neutral actuator length"),
        ({"base_cone_limit_deg": 95.0}, "base_cone_limit_deg must be < 90"),
    ],
)
def test_bad_values_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        LegConfig(**kwargs)


def test_unknown_keys_refused() -> None:
    with pytest.raises(ConfigError, match=r"unknown leg config keys \['platform_mas'\]"):
        LegConfig.from_mapping({"platform_mas": 6.0})
    assert LegConfig.from_mapping({"platform_inertia_kgm2": [0.3, 0.3, 0.6]}).platform_inertia_kgm2 == (0.3, 0.3, 0.6)


def test_config_is_frozen(leg: LegConfig) -> None:
    with pytest.raises(AttributeError):
        leg.platform_mass_kg = 1.0  # type: ignore[misc]
