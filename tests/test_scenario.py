"""Scenario files: every shipped one validates; bad keys, types and ranges are refused by name."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from legs.errors import ConfigError
from robot.mission import Mission, MissionStep
from sim.scenario import (
    DEFAULT_SCENARIO,
    SCENARIO_DIR,
    ScenarioError,
    list_scenarios,
    load_scenario,
    parse_scenario,
    terrain_from_mapping,
)


def base() -> dict:
    return {"duration_s": 5.0, "timeline": [{"t_s": 0.5, "action": "walk", "vx_mps": 0.05}]}


@pytest.mark.parametrize("name", list_scenarios())
def test_every_shipped_scenario_parses_and_validates(name: str) -> None:
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.duration_s > 0 and sc.steps
    assert all(s.t_s < sc.duration_s for s in sc.steps)
    assert 0.0 <= sc.robot.payload_kg <= sc.robot.payload_max_kg


def test_the_shipped_set_covers_the_issue() -> None:
    names = set(list_scenarios())
    assert {"tripod", "ripple", "wave", "turning", "wheel", "compound", "uneven"} <= names
    assert DEFAULT_SCENARIO == "tripod"
    d = load_scenario(DEFAULT_SCENARIO)
    # the default: tripod, flat, 400 kg, the paper's arch, at least 60 s
    assert d.gait.gait == "tripod" and d.robot.payload_kg == 400.0 and d.duration_s >= 60.0
    assert (d.gait.arch.stride_m, d.gait.arch.height_m, d.gait.arch.duration_s) == (0.32, 0.08, 3.0)
    assert d.world.terrain.kind == "flat"
    assert load_scenario("uneven").world.terrain.kind == "heightfield"


def test_a_path_loads_and_overrides_are_checked(tmp_path) -> None:  # noqa: ANN001
    text = (SCENARIO_DIR / "tripod.toml").read_text()
    path = tmp_path / "mine.toml"
    path.write_text(text)
    sc = load_scenario(str(path))
    assert sc.source == str(path)
    assert sc.with_overrides(duration_s=2.0, payload_kg=10.0).robot.payload_kg == 10.0
    with pytest.raises(ScenarioError, match="--payload-kg 900"):
        sc.with_overrides(payload_kg=900.0)
    with pytest.raises(ScenarioError, match="--duration"):
        sc.with_overrides(duration_s=-1.0)
    with pytest.raises(ScenarioError, match="no scenario 'nope'"):
        load_scenario("nope")


@pytest.mark.parametrize("patch, match", [
    ({"speed": 1}, r"unknown keys \['speed'\]"),
    ({"duration_s": "long"}, "duration_s must be a finite number"),
    ({"duration_s": 0}, "duration_s must be a finite number of seconds > 0"),
    ({"robot": {"payload_kg": 401}}, r"\[robot\].*payload"),
    ({"robot": {"legs": 6}}, r"\[robot\]: unknown robot config keys \['legs'\]"),
    ({"gait": {"gait": "gallop"}}, r"\[gait\]: gait must be one of"),
    ({"gait": {"arch": {"stride_m": "wide"}}}, r"\[gait\]: stride_m must be a finite number"),
    ({"world": {"gravity": 9.8}}, r"\[world\]: unknown world keys \['gravity'\]"),
    ({"world": {"terrain": {"kind": "lava"}}}, "world.terrain.kind must be one of"),
    ({"world": {"terrain": {"kind": "flat", "amplitude_m": 1}}}, r"unknown world.terrain keys \['amplitude_m'\]"),
    ({"record": {"csv_every": 0}}, "record.csv_every must be an integer >= 1"),
    ({"host": {"wheel_accel": 0.5}}, r"\[host\]: unknown host config keys \['wheel_accel'\]"),
    ({"host": {"clearance_s": -0.4}}, r"\[host\]: host.clearance_s must be > 0, got -0.4"),
    ({"timeline": [{"t_s": 1.0, "action": "fly"}]}, "entry 0: timeline action must be one of"),
    ({"timeline": [{"t_s": 1.0, "action": "walk", "vx": 1}]}, r"unknown keys \['vx'\]"),
    ({"timeline": [{"action": "walk"}]}, "needs 't_s'"),
    ({"timeline": [{"t_s": 9.0, "action": "stop"}]}, "is not before the end of the run"),
    ({"timeline": [{"t_s": 1.0, "action": "walk", "vx_mps": "fast"}]}, "walk.vx_mps must be a finite number"),
    ({"timeline": {"t_s": 1.0}}, "timeline must be an array of tables"),
])
def test_bad_scenarios_are_refused_by_key(patch: dict, match: str) -> None:
    data = base()
    data.update(patch)
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(data, "test.toml")


def test_the_host_table_sets_the_host_config() -> None:
    data = base()
    data["host"] = {"wheel_accel_mps2": 0.5, "load_transfer_s": 0.2}
    host = parse_scenario(data, "test.toml").host
    assert (host.wheel_accel_mps2, host.load_transfer_s) == (0.5, 0.2)
    assert host.clearance_m == 0.005                                    # the other keys keep their defaults


def test_a_toml_syntax_error_names_the_file(tmp_path) -> None:  # noqa: ANN001
    path = tmp_path / "broken.toml"
    path.write_text("duration_s = = 3\n")
    with pytest.raises(ScenarioError, match="broken.toml: not valid TOML"):
        load_scenario(str(path))


def test_shipped_files_are_plain_toml_with_comments_only_for_people() -> None:
    for path in SCENARIO_DIR.glob("*.toml"):
        data = tomllib.loads(path.read_text())
        assert "duration_s" in data, path


def test_rolling_heightfield_is_flat_where_the_robot_starts_and_within_its_amplitude() -> None:
    t = terrain_from_mapping({"kind": "heightfield", "amplitude_m": 0.03, "wavelength_m": 2.0, "cell_size_m": 0.1,
                              "size_m": [8.0, 4.0], "flat_radius_m": 1.5, "seed": 3})
    h = np.asarray(t.heights_m)
    assert h.shape == (41, 81)
    assert h.min() >= 0.0 and h.max() <= 0.03 + 1e-12
    x = (np.arange(81) - 40) * 0.1
    y = (np.arange(41) - 20) * 0.1
    r = np.hypot(*np.meshgrid(x, y))
    assert np.all(h[r <= 1.5] == 0.0)
    assert h.max() > 0.01          # the ground does roll outside the start area
    # reproducible by seed, different for another seed
    again = terrain_from_mapping({"kind": "heightfield", "size_m": [8.0, 4.0], "seed": 3, "amplitude_m": 0.03,
                                  "wavelength_m": 2.0, "flat_radius_m": 1.5})
    assert np.array_equal(np.asarray(again.heights_m), h)
    with pytest.raises(ConfigError, match="amplitude_m must be a finite number > 0"):
        terrain_from_mapping({"kind": "heightfield", "amplitude_m": -1})


def test_steps_terrain_from_toml() -> None:
    t = terrain_from_mapping({"kind": "steps", "steps": [{"centre_m": [2.0, 0.0], "size_m": [0.5, 2.0],
                                                          "height_m": 0.04}]})
    assert t.max_height_m() == 0.04
    with pytest.raises(ConfigError, match=r"steps\[0\] needs 'height_m'"):
        terrain_from_mapping({"kind": "steps", "steps": [{"centre_m": [2.0, 0.0], "size_m": [0.5, 2.0]}]})


def test_mission_steps_come_out_once_in_time_order() -> None:
    m = Mission([MissionStep(2.0, "stop"), MissionStep(0.5, "walk", {"vx_mps": 0.1}),
                 MissionStep(1.0, "twist", {"vx_mps": 0.2})])
    assert [s.action for s in m.due(0.4999999)] == ["walk"]     # within the half-microsecond slack
    assert m.due(0.9) == []
    assert [s.action for s in m.due(5.0)] == ["twist", "stop"]
    assert m.due(6.0) == []
    m.reset()
    assert len(m.due(5.0)) == 3
    with pytest.raises(ConfigError, match="t_s must be a finite number >= 0"):
        MissionStep(float("nan"), "stop")
    with pytest.raises(ConfigError, match="posture.duration_s must be > 0"):
        MissionStep(1.0, "posture", {"duration_s": 0.0})


def test_a_wheel_turn_in_place_and_an_infinite_field_are_refused_when_read() -> None:
    data = base()
    data["timeline"] = [{"t_s": 1.0, "action": "wheel", "yaw_rate_radps": 0.1}]
    with pytest.raises(ScenarioError, match="cannot turn the robot in place"):
        parse_scenario(data, "test.toml")
    data = base()
    data["world"] = {"terrain": {"kind": "heightfield", "size_m": [float("inf"), 1.0]}}
    with pytest.raises(ScenarioError, match="size_m must be"):
        parse_scenario(data, "test.toml")
    data = base()
    data["world"] = {"frame_size_px": [160, 120]}
    assert parse_scenario(data, "test.toml").world.frame_size_px == (160, 120)
    # steps come out in time order whatever the file's order
    data = base()
    data["timeline"] = [{"t_s": 3.0, "action": "stop"}, {"t_s": 0.5, "action": "walk", "vx_mps": 0.05}]
    assert [s.action for s in parse_scenario(data, "test.toml").steps] == ["walk", "stop"]


def test_a_smoother_period_other_than_the_robots_is_refused_when_read(tmp_path) -> None:
    """The case that used to validate and then fail 26 s into the walk is refused at load."""
    path = tmp_path / "fast_smoother.toml"
    path.write_text('duration_s = 5.0\n[gait.smoothing]\ncontrol_period_s = 0.001\nruckig_period_s = 0.001\n'
                    '[[timeline]]\nt_s = 0.5\naction = "walk"\nvx_mps = 0.05\n')
    pattern = (r"fast_smoother\.toml: \[gait\.smoothing\] control_period_s = 0\.001 s differs from the robot's "
               r"control period 0\.0005 s \(world sample_time_s\)")
    with pytest.raises(ScenarioError, match=pattern):
        load_scenario(str(path))
    # the robot's own period, written out, and coarser Ruckig segments on it are fine
    data = base()
    data["gait"] = {"smoothing": {"control_period_s": 0.0005, "ruckig_period_s": 0.001}}
    sc = parse_scenario(data, "test.toml")
    assert sc.gait.smoothing.control_period_s == sc.world.sample_time_s
    assert sc.gait.smoothing.ticks_per_segment == 2
    # the world's period is the robot's: a scenario cannot set it
    data = base()
    data["world"] = {"sample_time_s": 0.001}
    with pytest.raises(ScenarioError, match=r"unknown world keys \['sample_time_s'\]"):
        parse_scenario(data, "test.toml")


def test_every_period_default_is_the_robots_control_period() -> None:
    from gait.config import SmoothingConfig
    from legs.config import CONTROL_PERIOD_S
    from legs.controller import ControllerConfig
    from robot.controller import RobotControllerConfig
    from sim.pybullet_leg import PyBulletLegConfig
    from sim.world_config import PyBulletRobotConfig

    assert CONTROL_PERIOD_S == 5e-4  # the slave CPUs' sample time Ts = 0.5 ms
    smoothing = SmoothingConfig()
    assert smoothing.control_period_s == smoothing.ruckig_period_s == CONTROL_PERIOD_S
    assert ControllerConfig().sample_time_s == RobotControllerConfig().leg.sample_time_s == CONTROL_PERIOD_S
    assert PyBulletLegConfig().sample_time_s == PyBulletRobotConfig().sample_time_s == CONTROL_PERIOD_S
    sc = load_scenario(DEFAULT_SCENARIO)
    assert sc.world.sample_time_s == sc.gait.smoothing.control_period_s == CONTROL_PERIOD_S
