"""Generated ground (sim.terrain: slopes, rough ground, the ground height) and the shipped terrain scenarios."""

from __future__ import annotations

import math

import numpy as np
import pytest

from legs.errors import ConfigError
from sim.scenario import ScenarioError, load_scenario, parse_scenario, terrain_from_mapping
from sim.terrain import ground_height_m, rough_heights, slope_heights
from sim.world_config import Terrain, TerrainStep

TERRAIN_SCENARIOS = ("slope-up", "slope-down", "slope-across", "step-up-5", "step-up-10", "step-down-5",
                     "step-down-10", "rough", "obstacle")


@pytest.mark.parametrize("direction", ["up", "down", "across"])
def test_slope_has_its_grade_and_starts_level(direction: str) -> None:
    cell = 0.1
    h = slope_heights(10.0, direction, 1.0, 4.0, (12.0, 4.0), cell)
    assert h.min() >= 0.0
    grade = math.tan(math.radians(10.0))
    ny, nx = h.shape
    x = (np.arange(nx) - (nx - 1) / 2) * cell
    row = h[ny // 2]
    on = (x > 1.05) & (x < 4.95)                                   # strictly on the slope
    if direction == "across":
        col = np.argmin(np.abs(x - 6.0)) if x.max() >= 6.0 else nx - 1
        dy = np.diff(h[:, col]) / cell
        assert np.allclose(dy, grade, rtol=1e-9)                   # rising to the left at the grade
        assert np.allclose(np.diff(row), 0.0)                      # level along the centre line
    else:
        slope = np.diff(row)[on[1:] & on[:-1]] / cell
        assert np.allclose(np.abs(slope), grade, rtol=1e-9)
        assert np.sign(slope[0]) == (1 if direction == "up" else -1)
    assert np.ptp(row[x < 0.95]) == 0.0                           # the start is level


def test_rough_ground_stays_within_its_amplitude_and_is_level_at_the_start() -> None:
    amp = 0.03
    h = rough_heights(amp, 0.3, (12.0, 4.0), 0.05, 1.0, seed=3)
    dev = h - amp
    assert np.max(np.abs(dev)) == pytest.approx(amp, rel=1e-9)    # the peak deviation is the amplitude
    assert np.std(dev) > amp / 10                                   # and it is rough, not flat
    ny, nx = h.shape
    xx, yy = np.meshgrid((np.arange(nx) - (nx - 1) / 2) * 0.05, (np.arange(ny) - (ny - 1) / 2) * 0.05)
    assert np.allclose(h[np.hypot(xx, yy) <= 1.0], amp)
    assert np.array_equal(h, rough_heights(amp, 0.3, (12.0, 4.0), 0.05, 1.0, seed=3))   # seeded
    assert not np.array_equal(h, rough_heights(amp, 0.3, (12.0, 4.0), 0.05, 1.0, seed=4))


def test_ground_height_reads_boxes_and_height_fields() -> None:
    boxes = Terrain(kind="steps", steps=(TerrainStep(centre_m=(2.0, 0.0), size_m=(1.0, 1.0), height_m=0.1),))
    assert ground_height_m(boxes, 2.4, 0.4) == 0.1
    assert ground_height_m(boxes, 2.6, 0.0) == 0.0
    field = terrain_from_mapping({"kind": "slope", "grade_deg": 10.0, "direction": "up", "start_m": 1.0,
                                  "length_m": 4.0, "size_m": [12.0, 4.0], "cell_size_m": 0.1})
    assert ground_height_m(field, 3.0, 0.3) == pytest.approx(2.0 * math.tan(math.radians(10.0)), rel=1e-9)
    assert ground_height_m(field, 0.0, 0.0) == 0.0


@pytest.mark.parametrize(("table", "match"), [
    ({"kind": "slope", "grade_deg": 12.0}, r"world.terrain.grade_deg must be a finite number > 0 and <= 10, got 12"),
    ({"kind": "slope", "direction": "sideways"}, r"world.terrain.direction must be one of \['up', 'down', 'across'\]"),
    ({"kind": "slope", "tilt": 1}, r"unknown world.terrain keys \['tilt'\] for kind 'slope'"),
    ({"kind": "rough", "amplitude_m": 0.08}, r"world.terrain.amplitude_m must be a finite number > 0 and <= 0.05"),
    ({"kind": "rough", "seed": 1.5}, r"world.terrain.seed must be an integer"),
    ({"kind": "rough", "size_m": [5.0]}, r"world.terrain.size_m must be \[length_x, width_y\]"),
])
def test_bad_terrain_settings_are_refused_by_key_with_the_range(table: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        terrain_from_mapping(table)
    with pytest.raises(ScenarioError, match=r"t.toml: \[world\]"):
        parse_scenario({"duration_s": 1.0, "world": {"terrain": table}}, "t.toml")


@pytest.mark.parametrize("name", TERRAIN_SCENARIOS)
def test_every_terrain_scenario_parses_and_walks_on_the_realistic_sensors(name: str) -> None:
    sc = load_scenario(name)
    assert sc.sensors.profile == "realistic" and not sc.sensors.ideal
    assert sc.world.terrain.kind in ("heightfield", "steps")
    assert sc.robot.payload_kg == (200.0 if name == "obstacle" else 400.0)
    assert any(s.action == "walk" for s in sc.steps)
