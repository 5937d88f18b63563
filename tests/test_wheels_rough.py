"""Wheel drive over rolling ground on the compliant tyre: no QP fallback, thrust within 90 % of the limit."""

from __future__ import annotations

import tomllib

import pytest

from sim.scenario import parse_scenario, scenario_path
from sim.walk import run_walk

THRUST_MARGIN = 0.9
"""Largest thrust a wheel run may reach, as a share of the cylinders' limit (docs/walking.md)."""


def _uneven(sensors: str, duration_s: float):
    path = scenario_path("uneven")
    data = tomllib.loads(path.read_text())
    # the rolling ground begins 1 m from the start (the shipped run starts 2 m from it and needs
    # ~8 s to reach it): 6 s carry the front wheels onto the faded-in slopes at full speed
    data["world"]["terrain"]["flat_radius_m"] = 1.0
    data["timeline"] = [step for step in data["timeline"] if step["t_s"] < duration_s]
    data["sensors"] = {"profile": sensors}
    data["record"] = {"plots": False}
    return parse_scenario(data, str(path)).with_overrides(duration_s=duration_s)


@pytest.mark.slow
@pytest.mark.parametrize("sensors", ["ideal", "realistic"])
def test_wheels_roll_over_the_rolling_ground_without_fallback_within_the_thrust_margin(sensors: str) -> None:
    scenario = _uneven(sensors, 6.0)
    assert scenario.world.wheel_contact_stiffness_npm > 0.0          # the shipped scenario has its tyre
    metrics, _ = run_walk(scenario, keep_trace=False)
    assert not metrics["fell"]
    assert metrics["qp_failures"] == 0
    assert metrics["force_max_n"] <= THRUST_MARGIN * metrics["force_limit_n"]
