"""The ground model under the wheels: PyBullet's height field against sim.terrain.ground_height_m, the tyre."""

from __future__ import annotations

import numpy as np
import pytest

from legs.errors import ConfigError
from sim._quiet import bullet_client, pybullet
from sim.scenario import ScenarioError, load_scenario, parse_scenario
from sim.terrain import build_terrain, facet_deviation_m, facet_kink_rad, ground_height_m
from sim.world_config import PyBulletRobotConfig, Terrain

FLOAT32_M = 1e-6
"""PyBullet stores a height field in float32 and intersects rays in float: 1 um covers both at these heights."""


@pytest.mark.parametrize("name", ["uneven", "rough"])
def test_the_simulated_height_field_is_the_ground_height_within_its_facets(name: str) -> None:
    terrain = load_scenario(name).world.terrain
    pb = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        build_terrain(pb, terrain)
        h = np.asarray(terrain.heights_m)
        ny, nx = h.shape
        half_x, half_y = 0.5 * (nx - 1) * terrain.cell_size_m, 0.5 * (ny - 1) * terrain.cell_size_m
        rng = np.random.default_rng(5)
        x = rng.uniform(-0.95 * half_x, 0.95 * half_x, 2000)
        y = rng.uniform(-0.95 * half_y, 0.95 * half_y, 2000)
        points = list(zip(x, y, strict=True))
        hits = pb.rayTestBatch([[a, b, 1.0] for a, b in points], [[a, b, -1.0] for a, b in points])
    finally:
        pb.disconnect()
    z = np.array([hit[3][2] for hit in hits])
    want = np.array([ground_height_m(terrain, a, b) for a, b in zip(x, y, strict=True)])
    # each cell is two triangles in PyBullet and a bilinear patch in ground_height_m: they differ by
    # at most a quarter of the cell's twist (facet_deviation_m), plus float32 rounding
    bound = facet_deviation_m(terrain)
    assert bound > 0.0
    assert np.max(np.abs(z - want)) <= bound + FLOAT32_M
    # and the field is placed where ground_height_m reads it (not shifted or transposed): the
    # mismatch is a small part of the ground's own relief
    assert np.sqrt(np.mean((z - want) ** 2)) < 0.02 * np.ptp(h)


def test_facet_figures_of_a_known_field() -> None:
    cell = 0.1
    # a single bump at one grid point: its neighbouring cells twist by the bump's height
    h = np.zeros((5, 5))
    h[2, 2] = 0.004
    terrain = Terrain(kind="heightfield", heights_m=tuple(map(tuple, h)), cell_size_m=cell)
    assert facet_deviation_m(terrain) == pytest.approx(0.001, rel=1e-12)
    # the slope goes from 0 to atan(0.04), and from +atan(0.04) to -atan(0.04) over the top
    assert facet_kink_rad(terrain) == pytest.approx(2 * np.arctan(0.04), rel=1e-12)
    assert facet_deviation_m(Terrain()) == facet_kink_rad(Terrain()) == 0.0


def test_the_rolling_ground_is_fine_enough_for_the_wheels() -> None:
    # the wheel scenario's field (10 cm cells, 15 cm wheels): its triangles stay within 0.1 mm of
    # the ground's bilinear model and bend by less than 0.5 deg from one cell to the next
    terrain = load_scenario("uneven").world.terrain
    assert facet_deviation_m(terrain) < 1e-4
    assert facet_kink_rad(terrain) < np.radians(0.5)


def test_tyre_settings_are_checked_by_key() -> None:
    assert PyBulletRobotConfig().wheel_contact_stiffness_npm == 0.0            # rigid unless a scenario asks
    for key in ("wheel_contact_stiffness_npm", "wheel_contact_damping_nspm"):
        with pytest.raises(ConfigError, match=key):
            PyBulletRobotConfig(**{key: -1.0})
        with pytest.raises(ScenarioError, match=rf"t.toml: \[world\]: {key}"):
            parse_scenario({"duration_s": 1.0, "world": {key: float("nan")}}, "t.toml")
    with pytest.raises(ConfigError, match=r"wheel_collision must be one of \['cylinder', 'sphere'\], got 'torus'"):
        PyBulletRobotConfig(wheel_collision="torus")
