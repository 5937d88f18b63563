"""Walking scenarios: TOML files a user can copy and edit.

A scenario names the robot (``[robot]``, :class:`robot.config.RobotConfig` keys, with
``[robot.leg]`` for :class:`legs.config.LegConfig`), the gait (``[gait]``,
:class:`gait.config.GaitConfig` with ``[gait.arch]``, ``[gait.smoothing]``, ``[gait.planner]``),
the world (``[world]``: :class:`sim.pybullet_robot.PyBulletRobotConfig` keys, with
``[world.terrain]`` and ``[world.imu_noise]``), the host's tuning (``[host]``,
:class:`robot.host_config.HostConfig` keys), what to record (``[record]``) and a timeline
of operator commands (``[[timeline]]`` entries, :mod:`robot.mission`) and the sensors
(``[sensors]``, :class:`robot.sensors.SensorConfig`: ``profile = "ideal"`` by default, or
``"realistic"``, with overrides; docs/sensors.md). Every key is checked:
an unknown key or a value of the wrong type or range is refused with the file, the key and
what was expected.

The project ships its scenarios in ``sim/scenarios/`` (``naza walk --list`` shows them); a
name is looked up there, anything else is read as a path.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gait.config import GaitConfig
from legs.errors import ConfigError, reject_unknown_keys
from robot.config import RobotConfig
from robot.host_config import HostConfig
from robot.mission import Mission, MissionStep
from robot.sensors import PROFILES, SensorConfig
from robot.terrain_gait import TerrainAdaptConfig

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
"""Where the shipped scenarios live."""

DEFAULT_SCENARIO = "tripod"
"""The scenario ``naza walk`` runs when none is named."""

_TOP_KEYS = ("name", "description", "duration_s", "robot", "gait", "host", "world", "record", "timeline",
             "sensors", "terrain_gait")


class ScenarioError(ConfigError):
    """A scenario file that cannot be used (the message names the file and the key)."""


@dataclass(frozen=True)
class RecordConfig:
    """What a run writes."""

    csv_every: int = 10
    """Ticks between CSV rows (10: every 5 ms)."""
    plot_leg: int = 0
    """Leg whose foot tracking is plotted against its reference."""
    plots: bool = True
    """Write the PNG plots."""

    def __post_init__(self) -> None:
        if not isinstance(self.csv_every, int) or isinstance(self.csv_every, bool) or self.csv_every < 1:
            raise ConfigError(f"record.csv_every must be an integer >= 1, got {self.csv_every!r}")
        if not isinstance(self.plot_leg, int) or isinstance(self.plot_leg, bool) or not 0 <= self.plot_leg <= 5:
            raise ConfigError(f"record.plot_leg must be an integer in [0, 5], got {self.plot_leg!r}")
        if not isinstance(self.plots, bool):
            raise ConfigError(f"record.plots must be true or false, got {self.plots!r}")


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario."""

    name: str
    description: str
    duration_s: float
    robot: RobotConfig
    gait: GaitConfig
    world: Any
    """A :class:`sim.pybullet_robot.PyBulletRobotConfig`."""
    steps: tuple[MissionStep, ...]
    record: RecordConfig = field(default_factory=RecordConfig)
    source: str = ""
    """Where it was read from."""
    host: HostConfig = field(default_factory=HostConfig)
    """The host's tuning (``[host]``)."""
    sensors: SensorConfig = field(default_factory=SensorConfig)
    """The sensors, latencies and actuator dynamics (``[sensors]``; ideal by default)."""
    terrain_gait: TerrainAdaptConfig = field(default_factory=TerrainAdaptConfig)
    """The gait adaptation's settings (``[terrain_gait]``; used when ``[sensors] adapt_gait`` is on)."""

    def mission(self) -> Mission:
        """A fresh timeline (missions are consumed as they run)."""
        return Mission(self.steps)

    def with_overrides(self, duration_s: float | None = None, payload_kg: float | None = None,
                       physics: str | None = None, sensors: str | None = None) -> "Scenario":
        """The same scenario with another duration, payload, physics profile or sensor profile (validated).

        ``sensors`` names a profile (``ideal``, ``realistic``): the scenario's own ``[sensors]``
        table stands when it names the same profile, else the profile's values with its seed.
        """
        out = self
        if physics is not None:
            try:
                out = dataclasses.replace(out, world=out.world.with_physics(physics))
            except ConfigError as exc:
                raise ScenarioError(f"--physics {physics}: {exc}") from None
        if sensors is not None:
            if sensors not in PROFILES:
                raise ScenarioError(f"--sensors must be one of {list(PROFILES)}, got {sensors!r}")
            out = dataclasses.replace(out, sensors=out.sensors.with_profile(sensors))
        if duration_s is not None:
            _check_duration(duration_s, "--duration")
            out = dataclasses.replace(out, duration_s=float(duration_s))
        if payload_kg is not None:
            try:
                robot = dataclasses.replace(out.robot, payload_kg=float(payload_kg))
            except ConfigError as exc:
                raise ScenarioError(f"--payload-kg {payload_kg}: {exc}") from None
            out = dataclasses.replace(out, robot=robot)
        return out


def _check_duration(value: object, what: str) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise ScenarioError(f"{what} must be a finite number of seconds > 0, got {value!r}")


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def shipped_or_path(name_or_path: str | Path, directory: Path, what: str,
                    error: type[Exception]) -> Path:
    """The file of a name shipped in ``directory`` (``<name>.toml``), or the given path.

    Raises:
        error: neither a file nor a shipped name (the message names ``what`` and the shipped ones).
    """
    text = str(name_or_path)
    shipped = directory / f"{text}.toml"
    if "/" not in text and not text.endswith(".toml") and shipped.is_file():
        return shipped
    path = Path(text)
    if not path.is_file():
        names = sorted(p.stem for p in directory.glob("*.toml"))
        raise error(f"no {what} {text!r}: not a file, and not one of the shipped {what}s {names}")
    return path


def scenario_path(name_or_path: str | Path) -> Path:
    """The file of a shipped scenario name, or the given path."""
    return shipped_or_path(name_or_path, SCENARIO_DIR, "scenario", ScenarioError)


def load_scenario(name_or_path: str | Path = DEFAULT_SCENARIO) -> Scenario:
    """Read and validate a scenario (a shipped name or a TOML path)."""
    path = scenario_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return parse_scenario(data, str(path))


def parse_scenario(data: Mapping[str, Any], source: str = "<mapping>") -> Scenario:
    """Validate a scenario mapping (as read from TOML)."""
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise ScenarioError(f"{source}: unknown keys {unknown}; known keys: {list(_TOP_KEYS)}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{source}: name must be a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"{source}: description must be a string, got {description!r}")
    if "duration_s" not in data:
        raise ScenarioError(f"{source}: duration_s (simulated seconds, > 0) is required")
    try:
        _check_duration(data["duration_s"], "duration_s")
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    robot = _section(source, "robot", data, RobotConfig.from_mapping)
    gait = _section(source, "gait", data, GaitConfig.from_mapping)
    host = _section(source, "host", data, HostConfig.from_mapping)
    world = _section(source, "world", data, world_config_from_mapping)
    record = _section(source, "record", data, lambda d: _dataclass_from(RecordConfig, d, "record"))
    sensors = _section(source, "sensors", data, SensorConfig.from_mapping)
    terrain_gait = _section(source, "terrain_gait", data,
                            lambda d: _dataclass_from(TerrainAdaptConfig, d, "terrain_gait"))
    timeline = data.get("timeline", [])
    if not isinstance(timeline, list):
        raise ScenarioError(f"{source}: timeline must be an array of tables ([[timeline]]), got "
                            f"{type(timeline).__name__}")
    steps = []
    for k, entry in enumerate(timeline):
        try:
            steps.append(MissionStep.from_mapping(entry))
        except ConfigError as exc:
            raise ScenarioError(f"{source}: [[timeline]] entry {k}: {exc}") from None
    steps.sort(key=lambda s: s.t_s)
    for step in steps:
        if step.action == "wheel" and step.number("yaw_rate_radps") != 0.0 and step.number("vx_mps") == 0.0:
            raise ScenarioError(f"{source}: timeline wheel at t_s = {step.t_s}: yaw_rate_radps without vx_mps; the "
                                "wheels steer by yawing the feet and cannot turn the robot in place (walk instead)")
        if step.t_s >= float(data["duration_s"]):
            raise ScenarioError(f"{source}: timeline action {step.action!r} at t_s = {step.t_s} is not before "
                                f"the end of the run (duration_s = {data['duration_s']})")
    if robot.n_legs != 6:
        raise ScenarioError(f"{source}: robot must have 6 legs, got {robot.n_legs}")
    # one control period: the foot smoother ticks with the robot (legs.config.CONTROL_PERIOD_S)
    if gait.smoothing.control_period_s != world.sample_time_s:
        raise ScenarioError(f"{source}: [gait.smoothing] control_period_s = {gait.smoothing.control_period_s!r} s "
                            f"differs from the robot's control period {world.sample_time_s!r} s (world "
                            "sample_time_s); leave control_period_s out to use the robot's")
    return Scenario(name=name, description=description, duration_s=float(data["duration_s"]), robot=robot,
                    gait=gait, world=world, steps=tuple(steps), record=record, source=source,
                    host=host, sensors=sensors, terrain_gait=terrain_gait)


def _section(source: str, key: str, data: Mapping[str, Any], build: Any) -> Any:
    table = data.get(key, {})
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: [{key}] must be a table, got {type(table).__name__}")
    try:
        return build(table)
    except (ConfigError, TypeError, ValueError) as exc:
        raise ScenarioError(f"{source}: [{key}]: {exc}") from None


def _dataclass_from(cls: type, data: Mapping[str, Any], what: str) -> Any:
    reject_unknown_keys(data, (f.name for f in dataclasses.fields(cls)), what)
    return cls(**data)


# World ------------------------------------------------------------------------------
_WORLD_TABLES = ("terrain", "imu_noise")
_WORLD_FIXED = ("sample_time_s", "gui")      # set by the leg controller / the command line


def world_config_from_mapping(data: Mapping[str, Any]) -> Any:
    """A PyBulletRobotConfig from ``[world]`` (``terrain`` and ``imu_noise`` sub-tables).

    ``physics`` names the profile (:data:`sim.world_config.PHYSICS_PROFILES`, default
    :data:`sim.world_config.DEFAULT_PHYSICS_PROFILE`) that sets ``substeps`` and
    ``solver_iterations``; either key given as well overrides the profile's value.
    """
    from sim.world_config import DEFAULT_PHYSICS_PROFILE, ImuNoise, PyBulletRobotConfig, physics_profile

    known = {f.name for f in dataclasses.fields(PyBulletRobotConfig)} - set(_WORLD_FIXED)
    reject_unknown_keys(data, known, "world")
    profile = physics_profile(data.get("physics", DEFAULT_PHYSICS_PROFILE))
    kwargs = {"substeps": profile.substeps, "solver_iterations": profile.solver_iterations, **data,
              "physics": profile.name}
    if "terrain" in kwargs:
        kwargs["terrain"] = terrain_from_mapping(kwargs["terrain"])
    if "imu_noise" in kwargs:
        kwargs["imu_noise"] = _dataclass_from(ImuNoise, kwargs["imu_noise"], "world.imu_noise")
    if isinstance(kwargs.get("frame_size_px"), list):
        kwargs["frame_size_px"] = tuple(kwargs["frame_size_px"])
    for key, value in kwargs.items():
        if key not in _WORLD_TABLES and isinstance(value, (Mapping, list)):
            raise ConfigError(f"world.{key} must be a single value, got {value!r}")
    return PyBulletRobotConfig(**kwargs)


_TERRAIN_KEYS = {
    "flat": ("kind",),
    "steps": ("kind", "steps"),
    "heightfield": ("kind", "amplitude_m", "wavelength_m", "cell_size_m", "size_m", "flat_radius_m", "seed"),
    "slope": ("kind", "grade_deg", "direction", "start_m", "length_m", "size_m", "cell_size_m"),
    "rough": ("kind", "amplitude_m", "correlation_m", "cell_size_m", "size_m", "flat_radius_m", "seed"),
}


def terrain_from_mapping(data: Mapping[str, Any]) -> Any:
    """A Terrain from ``[world.terrain]``.

    ``kind = "steps"`` takes ``steps = [{centre_m = [x, y], size_m = [lx, ly], height_m = h,
    yaw_rad = 0}, ...]``. ``kind = "heightfield"`` generates rolling ground: a sum of random
    sine waves of ``wavelength_m`` and peak-to-peak ``amplitude_m`` over ``size_m`` with grid
    ``cell_size_m``, flat within ``flat_radius_m`` of the origin (where the robot starts),
    reproducible by ``seed``. ``kind = "slope"`` (:func:`sim.terrain.slope_heights`): ``grade_deg``
    (0..10), ``direction`` (``up``, ``down``, ``across``), ``start_m``, ``length_m``. ``kind = "rough"``
    (:func:`sim.terrain.rough_heights`): random ground within +-``amplitude_m`` (0..0.05 m) of its
    mean with bumps of ``correlation_m``, level within ``flat_radius_m`` of the start, ``seed``.
    """
    from sim.world_config import Terrain, TerrainStep

    if not isinstance(data, Mapping):
        raise ConfigError(f"world.terrain must be a table, got {type(data).__name__}")
    kind = data.get("kind", "flat")
    if kind not in _TERRAIN_KEYS:
        raise ConfigError(f"world.terrain.kind must be one of {list(_TERRAIN_KEYS)}, got {kind!r}")
    unknown = sorted(set(data) - set(_TERRAIN_KEYS[kind]))
    if unknown:
        raise ConfigError(f"unknown world.terrain keys {unknown} for kind {kind!r}; known keys: "
                          f"{list(_TERRAIN_KEYS[kind])}")
    if kind == "flat":
        return Terrain()
    if kind == "steps":
        steps = data.get("steps", [])
        if not isinstance(steps, list) or not steps:
            raise ConfigError("world.terrain.steps must be a non-empty array of tables")
        boxes = []
        for k, s in enumerate(steps):
            if not isinstance(s, Mapping):
                raise ConfigError(f"world.terrain.steps[{k}] must be a table, got {s!r}")
            extra = sorted(set(s) - {"centre_m", "size_m", "height_m", "yaw_rad"})
            if extra:
                raise ConfigError(f"unknown world.terrain.steps[{k}] keys {extra}; known keys: "
                                  "['centre_m', 'height_m', 'size_m', 'yaw_rad']")
            try:
                boxes.append(TerrainStep(centre_m=tuple(s["centre_m"]), size_m=tuple(s["size_m"]),
                                         height_m=s["height_m"], yaw_rad=s.get("yaw_rad", 0.0)))
            except KeyError as exc:
                raise ConfigError(f"world.terrain.steps[{k}] needs {exc.args[0]!r}") from None
        return Terrain(kind="steps", steps=tuple(boxes))
    if kind in ("slope", "rough"):
        return _generated_terrain(kind, data)
    return Terrain(kind="heightfield", heights_m=_rolling_heights(data),
                   cell_size_m=float(data.get("cell_size_m", 0.1)))


def _number_in(data: Mapping[str, Any], key: str, default: float, low: float, high: float, strict_low: bool) -> float:
    v = data.get(key, default)
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or (v <= low if strict_low else v < low) or v > high:
        lo = ">" if strict_low else ">="
        raise ConfigError(f"world.terrain.{key} must be a finite number {lo} {low:g} and <= {high:g}, got {v!r}")
    return float(v)


def _generated_terrain(kind: str, data: Mapping[str, Any]) -> Any:
    """A ``slope`` or ``rough`` table as the height field it describes."""
    from sim.terrain import ROUGH_MAX_M, SLOPE_DIRECTIONS, SLOPE_MAX_DEG, rough_heights, slope_heights
    from sim.world_config import Terrain

    cell = _number_in(data, "cell_size_m", 0.05 if kind == "rough" else 0.1, 0.0, 1.0, True)
    size = data.get("size_m", [12.0, 4.0])
    if not isinstance(size, list) or len(size) != 2 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in size):
        raise ConfigError(f"world.terrain.size_m must be [length_x, width_y] in m, both > 0, got {size!r}")
    nx, ny = int(round(size[0] / cell)) + 1, int(round(size[1] / cell)) + 1
    if nx * ny > 1_000_000:
        raise ConfigError(f"world.terrain: {nx} x {ny} grid points exceed 1e6; use a larger cell_size_m")
    if kind == "slope":
        grade = _number_in(data, "grade_deg", 5.0, 0.0, SLOPE_MAX_DEG, True)
        direction = data.get("direction", "up")
        if direction not in SLOPE_DIRECTIONS:
            raise ConfigError(f"world.terrain.direction must be one of {list(SLOPE_DIRECTIONS)}, got {direction!r}")
        start = _number_in(data, "start_m", 1.0, 0.0, 0.5 * size[0], False)
        length = _number_in(data, "length_m", 3.0, 0.0, 0.5 * size[0], True)
        heights = slope_heights(grade, direction, start, length, (size[0], size[1]), cell)
    else:
        amp = _number_in(data, "amplitude_m", 0.03, 0.0, ROUGH_MAX_M, True)
        corr = _number_in(data, "correlation_m", 0.3, 0.0, 5.0, True)
        flat = _number_in(data, "flat_radius_m", 1.5, 0.0, 0.5 * min(size), False)
        seed = data.get("seed", 1)
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise ConfigError(f"world.terrain.seed must be an integer, got {seed!r}")
        heights = rough_heights(amp, corr, (size[0], size[1]), cell, flat, seed)
    return Terrain(kind="heightfield", heights_m=tuple(tuple(float(v) for v in row) for row in heights),
                   cell_size_m=cell)


def _rolling_heights(data: Mapping[str, Any]) -> tuple[tuple[float, ...], ...]:
    def number(key: str, default: float, low: float) -> float:
        v = data.get(key, default)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= low:
            raise ConfigError(f"world.terrain.{key} must be a finite number > {low}, got {v!r}")
        return float(v)

    amp = number("amplitude_m", 0.02, 0.0)
    wave = number("wavelength_m", 1.5, 0.0)
    cell = number("cell_size_m", 0.1, 0.0)
    flat = data.get("flat_radius_m", 1.5)
    if not isinstance(flat, (int, float)) or isinstance(flat, bool) or not math.isfinite(flat) or flat < 0:
        raise ConfigError(f"world.terrain.flat_radius_m must be a finite number >= 0, got {flat!r}")
    size = data.get("size_m", [12.0, 6.0])
    if not isinstance(size, list) or len(size) != 2 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in size):
        raise ConfigError(f"world.terrain.size_m must be [length_x, width_y] in m, both > 0, got {size!r}")
    seed = data.get("seed", 1)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ConfigError(f"world.terrain.seed must be an integer, got {seed!r}")
    nx, ny = int(round(size[0] / cell)) + 1, int(round(size[1] / cell)) + 1
    if nx * ny > 1_000_000:
        raise ConfigError(f"world.terrain: {nx} x {ny} grid points exceed 1e6; use a larger cell_size_m")
    x = (np.arange(nx) - (nx - 1) / 2) * cell
    y = (np.arange(ny) - (ny - 1) / 2) * cell
    xx, yy = np.meshgrid(x, y)
    rng = np.random.default_rng(seed)
    z = np.zeros_like(xx)
    for _ in range(6):
        angle, phase = rng.uniform(0, 2 * np.pi, size=2)
        k = 2 * np.pi / (wave * rng.uniform(0.7, 1.3))
        z += np.sin(k * (np.cos(angle) * xx + np.sin(angle) * yy) + phase)
    z = (z - z.min()) / max(float(np.ptp(z)), 1e-12) * amp
    # fade in from the flat start area over one wavelength
    r = np.hypot(xx, yy)
    fade = np.clip((r - float(flat)) / wave, 0.0, 1.0)
    z = z * fade * fade * (3 - 2 * fade)
    return tuple(tuple(float(v) for v in row) for row in z)
