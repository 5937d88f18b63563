"""Models of the robot's sensors: actuator encoders and rates, wheel-hub load cells, the body IMU.

Pure numpy, seeded, stepped once per control tick. Each model takes the true quantity and
returns what the sensor would report; :mod:`robot.sensing` applies them around a plant.

:class:`SensorConfig` is the ``[sensors]`` table of a scenario: a ``profile`` (``ideal``: every
sensor exact, no latency, thrust as commanded, today's behaviour; ``realistic``: the defaults
below, chosen for the robot's hardware) with per-sensor overrides in sub-tables
(``[sensors.encoder]``, ``[sensors.rate]``, ``[sensors.load_cell]``, ``[sensors.imu]``,
``[sensors.latency]``, ``[sensors.actuator]``). Every key is checked and refused by name with
its range. docs/sensors.md gives the reasons for every default.

Arrays follow docs/conventions.md: per-leg arrays ``(n_legs, n_actuators)``, body vectors ``(3,)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from legs.config import CONTROL_PERIOD_S, GRAVITY_MPS2
from legs.errors import ConfigError, reject_unknown_keys
from robot.actuators import ActuatorConfig

PROFILES: tuple[str, ...] = ("ideal", "realistic")
"""Sensor profiles a scenario or the command line can name."""

RATE_SOURCES: tuple[str, ...] = ("exact", "differentiated", "sensor")
"""Where actuator rates come from: the true rate, the encoder differentiated and filtered, a rate sensor."""


def _number(what: str, value: object, low: float, high: float = math.inf, strict_low: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and ((value > low) if strict_low else (value >= low)) and value <= high:   # type: ignore[operator]
        return float(value)   # type: ignore[arg-type]
    lo = f"> {low:g}" if strict_low else f">= {low:g}"
    hi = "" if math.isinf(high) else f" and <= {high:g}"
    raise ConfigError(f"{what} must be a finite number {lo}{hi}, got {value!r}")


def _integer(what: str, value: object, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ConfigError(f"{what} must be an integer in [{low}, {high}], got {value!r}")
    return value


# ------------------------------------------------------------------------------------
# configuration
@dataclass(frozen=True)
class EncoderConfig:
    """Actuator length encoders (one per cylinder)."""

    resolution_m: float = 0.0
    """Quantisation step of the reported length (m; 0: continuous)."""
    noise_m: float = 0.0
    """White Gaussian noise on the length, standard deviation (m)."""

    def __post_init__(self) -> None:
        _number("sensors.encoder.resolution_m", self.resolution_m, 0.0, 1e-3)
        _number("sensors.encoder.noise_m", self.noise_m, 0.0, 1e-3)


@dataclass(frozen=True)
class RateConfig:
    """Actuator length rates as the leg controller gets them."""

    source: str = "exact"
    """``exact`` (the true rate), ``differentiated`` (the measured length differenced every tick and
    low-pass filtered) or ``sensor`` (a rate sensor: true rate plus noise)."""
    cutoff_hz: float = 200.0
    """First-order low-pass cut-off of the differentiated rate (Hz; ``differentiated`` only)."""
    noise_mps: float = 0.0
    """White Gaussian noise of the rate sensor, standard deviation (m/s; ``sensor`` only)."""

    def __post_init__(self) -> None:
        if self.source not in RATE_SOURCES:
            raise ConfigError(f"sensors.rate.source must be one of {list(RATE_SOURCES)}, got {self.source!r}")
        _number("sensors.rate.cutoff_hz", self.cutoff_hz, 0.0, 0.5 / CONTROL_PERIOD_S, strict_low=True)
        _number("sensors.rate.noise_mps", self.noise_mps, 0.0, 1.0)


@dataclass(frozen=True)
class LoadCellConfig:
    """Wheel-hub load cells (ground normal force per wheel) and the contact detector on them."""

    noise_n: float = 0.0
    """White Gaussian noise, standard deviation (N)."""
    bias_n: float = 0.0
    """Standard deviation of each cell's constant bias, drawn once per run from the seed (N)."""
    contact_on_n: float = 1.0
    """Load above which a wheel is detected in contact (N)."""
    contact_off_n: float = 1.0
    """Load below which a detected contact ends (N; <= contact_on_n: the hysteresis)."""

    def __post_init__(self) -> None:
        _number("sensors.load_cell.noise_n", self.noise_n, 0.0, 1000.0)
        _number("sensors.load_cell.bias_n", self.bias_n, 0.0, 1000.0)
        _number("sensors.load_cell.contact_on_n", self.contact_on_n, 0.0, 10000.0)
        _number("sensors.load_cell.contact_off_n", self.contact_off_n, 0.0, 10000.0)
        if self.contact_off_n > self.contact_on_n:
            raise ConfigError(f"sensors.load_cell.contact_off_n ({self.contact_off_n}) must be <= contact_on_n "
                              f"({self.contact_on_n})")


@dataclass(frozen=True)
class ImuConfig:
    """The body IMU: a three-axis gyro and accelerometer sampled at their own rate."""

    rate_hz: float = 2000.0
    """Sample rate (Hz); the control rate divided by a whole number of ticks."""
    gyro_noise_radps: float = 0.0
    """Gyro white noise per sample, standard deviation (rad/s)."""
    gyro_bias_radps: float = 0.0
    """Standard deviation of the gyro's turn-on bias per axis (rad/s)."""
    gyro_bias_drift_radps_rts: float = 0.0
    """Gyro bias random walk (rad/s per sqrt(s))."""
    accel_noise_mps2: float = 0.0
    """Accelerometer white noise per sample, standard deviation (m/s^2)."""
    accel_bias_mps2: float = 0.0
    """Standard deviation of the accelerometer's turn-on bias per axis (m/s^2)."""
    accel_bias_drift_mps2_rts: float = 0.0
    """Accelerometer bias random walk (m/s^2 per sqrt(s))."""

    def __post_init__(self) -> None:
        _number("sensors.imu.rate_hz", self.rate_hz, 0.0, 1.0 / CONTROL_PERIOD_S, strict_low=True)
        ticks = 1.0 / (self.rate_hz * CONTROL_PERIOD_S)
        if abs(ticks - round(ticks)) > 1e-9:
            raise ConfigError(f"sensors.imu.rate_hz must divide the control rate {1.0 / CONTROL_PERIOD_S:g} Hz by "
                              f"a whole number of ticks, got {self.rate_hz!r}")
        for name in ("gyro_noise_radps", "gyro_bias_radps", "gyro_bias_drift_radps_rts"):
            _number(f"sensors.imu.{name}", getattr(self, name), 0.0, 1.0)
        for name in ("accel_noise_mps2", "accel_bias_mps2", "accel_bias_drift_mps2_rts"):
            _number(f"sensors.imu.{name}", getattr(self, name), 0.0, 10.0)

    @property
    def every_ticks(self) -> int:
        """Control ticks between two IMU samples."""
        return int(round(1.0 / (self.rate_hz * CONTROL_PERIOD_S)))


@dataclass(frozen=True)
class LatencyConfig:
    """Transport delays, in control ticks (0.5 ms)."""

    host_link_ticks: int = 0
    """Age of the plant state the host acts on (the CAN bus between the slave CPUs and the host)."""
    leg_thrust_ticks: int = 0
    """Ticks between a leg's encoder reading and the thrust computed from it reaching its cylinders."""

    def __post_init__(self) -> None:
        _integer("sensors.latency.host_link_ticks", self.host_link_ticks, 0, 100)
        _integer("sensors.latency.leg_thrust_ticks", self.leg_thrust_ticks, 0, 100)


_TABLES: dict[str, type] = {"encoder": EncoderConfig, "rate": RateConfig, "load_cell": LoadCellConfig,
                            "imu": ImuConfig, "latency": LatencyConfig, "actuator": ActuatorConfig}


@dataclass(frozen=True)
class SensorConfig:
    """Every sensor, the latencies and the actuators' dynamics (the ``[sensors]`` table)."""

    profile: str = "ideal"
    """The profile the values start from (``ideal`` or ``realistic``)."""
    seed: int = 0
    """Seed of every noise and bias draw (two runs with the same seed see the same sensors)."""
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    """Length encoders."""
    rate: RateConfig = field(default_factory=RateConfig)
    """Length rates."""
    load_cell: LoadCellConfig = field(default_factory=LoadCellConfig)
    """Wheel-hub load cells."""
    imu: ImuConfig = field(default_factory=ImuConfig)
    """Body IMU."""
    latency: LatencyConfig = field(default_factory=LatencyConfig)
    """Delays in ticks."""
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    """Thrust dynamics of the cylinders."""
    estimate: bool = False
    """The host acts on the estimator's body state (True) or on the true one (False, ideal)."""
    adapt_gait: bool = False
    """The host adapts the walking gait to the ground its feet find (robot.terrain_gait)."""

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ConfigError(f"sensors.profile must be one of {list(PROFILES)}, got {self.profile!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"sensors.seed must be an integer >= 0, got {self.seed!r}")
        for name in ("estimate", "adapt_gait"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"sensors.{name} must be true or false, got {getattr(self, name)!r}")
        for name, cls in _TABLES.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"sensors.{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")

    @property
    def ideal(self) -> bool:
        """True when every sensor is exact and every delay and lag zero (no wrapper is needed)."""
        return replace(self, profile="ideal", seed=0) == SensorConfig()

    @classmethod
    def preset(cls, profile: str, seed: int = 0) -> "SensorConfig":
        """The ``ideal`` or ``realistic`` profile."""
        if profile not in PROFILES:
            raise ConfigError(f"sensors.profile must be one of {list(PROFILES)}, got {profile!r}")
        if profile == "ideal":
            return cls(seed=seed)
        return cls(profile="realistic", seed=seed, encoder=REALISTIC_ENCODER, rate=REALISTIC_RATE,
                   load_cell=REALISTIC_LOAD_CELL, imu=REALISTIC_IMU, latency=REALISTIC_LATENCY,
                   actuator=REALISTIC_ACTUATOR, estimate=True, adapt_gait=True)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "SensorConfig":
        """A SensorConfig from a ``[sensors]`` table: ``profile``, ``seed``, ``estimate`` and sub-tables."""
        reject_unknown_keys(data, ("profile", "seed", "estimate", "adapt_gait", *_TABLES), "sensors")
        base = cls.preset(data.get("profile", "ideal"), data.get("seed", 0))
        changes: dict[str, Any] = {k: data[k] for k in ("estimate", "adapt_gait") if k in data}
        for name, table_cls in _TABLES.items():
            if name not in data:
                continue
            table = data[name]
            if not isinstance(table, Mapping):
                raise ConfigError(f"sensors.{name} must be a table, got {table!r}")
            reject_unknown_keys(table, (f.name for f in fields(table_cls)), f"sensors.{name}")
            changes[name] = replace(getattr(base, name), **table)
        return replace(base, **changes)

    def with_profile(self, profile: str) -> "SensorConfig":
        """This config's seed under another profile's values (the command line's ``--sensors``)."""
        return self if profile == self.profile else SensorConfig.preset(profile, self.seed)


# The realistic profile (docs/sensors.md explains every number).
REALISTIC_ENCODER = EncoderConfig(resolution_m=1e-6, noise_m=0.5e-6)
REALISTIC_RATE = RateConfig(source="sensor", noise_mps=2e-4)
REALISTIC_LOAD_CELL = LoadCellConfig(noise_n=15.0, bias_n=20.0, contact_on_n=150.0, contact_off_n=60.0)
REALISTIC_IMU = ImuConfig(rate_hz=1000.0, gyro_noise_radps=3e-3, gyro_bias_radps=2e-3,
                          gyro_bias_drift_radps_rts=2e-5, accel_noise_mps2=0.05, accel_bias_mps2=0.02,
                          accel_bias_drift_mps2_rts=2e-4)
REALISTIC_LATENCY = LatencyConfig(host_link_ticks=1, leg_thrust_ticks=1)
REALISTIC_ACTUATOR = ActuatorConfig(bandwidth_hz=500.0)


# ------------------------------------------------------------------------------------
# models
def _seed_stream(seed: int, name: str) -> np.random.Generator:
    """An independent generator per sensor, from the run's seed and the sensor's name."""
    return np.random.default_rng([seed, *name.encode()])


class EncoderModel:
    """Length encoders of every actuator: quantised, noisy.

    Args:
        config: resolution and noise.
        shape: array shape of one reading, e.g. ``(n_legs, n_actuators)``.
        seed: the run's seed.
    """

    def __init__(self, config: EncoderConfig, shape: tuple[int, ...], seed: int) -> None:
        self.config = config
        self.shape = shape
        self._rng = _seed_stream(seed, "encoder")

    def measure(self, lengths_m: np.ndarray) -> np.ndarray:
        """The reported lengths ``shape`` (m) of the true ones."""
        out = np.asarray(lengths_m, dtype=float)
        if self.config.noise_m > 0.0:
            out = out + self._rng.normal(0.0, self.config.noise_m, self.shape)
        if self.config.resolution_m > 0.0:
            out = np.round(out / self.config.resolution_m) * self.config.resolution_m
        return out


class RateModel:
    """Actuator rates as the controller gets them (:class:`RateConfig`).

    Args:
        config: the rate source.
        shape: array shape of one reading.
        sample_time_s: the tick (s).
        seed: the run's seed.
    """

    def __init__(self, config: RateConfig, shape: tuple[int, ...], sample_time_s: float, seed: int) -> None:
        self.config = config
        self.shape = shape
        self.dt = float(sample_time_s)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * config.cutoff_hz * self.dt)
        """Weight of the new difference in the first-order filter."""
        self._rng = _seed_stream(seed, "rate")
        self._last_length: np.ndarray | None = None
        self._filtered = np.zeros(shape)

    def reset(self, measured_length_m: np.ndarray, true_rate_mps: np.ndarray) -> None:
        """Start from a reading (the filter starts on the true rate: the robot starts at rest)."""
        self._last_length = np.array(measured_length_m, dtype=float)
        self._filtered = np.array(true_rate_mps, dtype=float)

    def measure(self, measured_length_m: np.ndarray, true_rate_mps: np.ndarray) -> np.ndarray:
        """The reported rates ``shape`` (m/s), one call per tick."""
        src = self.config.source
        if src == "exact":
            return np.asarray(true_rate_mps, dtype=float)
        if src == "sensor":
            return np.asarray(true_rate_mps, dtype=float) + self._rng.normal(0.0, self.config.noise_mps, self.shape)
        if self._last_length is None:
            self.reset(measured_length_m, true_rate_mps)
            return self._filtered.copy()
        raw = (np.asarray(measured_length_m, dtype=float) - self._last_length) / self.dt
        self._last_length = np.array(measured_length_m, dtype=float)
        self._filtered = self._filtered + self.alpha * (raw - self._filtered)
        return self._filtered.copy()


class LoadCellModel:
    """Wheel-hub load cells: true load plus a constant per-cell bias and white noise.

    Args:
        config: noise and bias.
        n: number of cells.
        seed: the run's seed.
    """

    def __init__(self, config: LoadCellConfig, n: int, seed: int) -> None:
        self.config = config
        self.n = int(n)
        self._rng = _seed_stream(seed, "load_cell")
        self.bias_n = self._rng.normal(0.0, 1.0, self.n) * config.bias_n
        """Every cell's bias ``(n,)`` (N), drawn once."""

    def measure(self, loads_n: np.ndarray) -> np.ndarray:
        """The reported loads ``(n,)`` (N)."""
        out = np.asarray(loads_n, dtype=float) + self.bias_n
        if self.config.noise_n > 0.0:
            out = out + self._rng.normal(0.0, self.config.noise_n, self.n)
        return out


@dataclass(frozen=True)
class ImuSample:
    """One IMU sample, in the body frame.

    Attributes:
        t_s: time of the sample (s).
        gyro_radps: angular velocity ``(3,)`` (rad/s, body frame).
        accel_mps2: specific force ``(3,)`` (m/s^2, body frame): acceleration minus gravity, so an IMU
            at rest and level reads ``[0, 0, +g]``.
    """

    t_s: float
    gyro_radps: np.ndarray
    accel_mps2: np.ndarray


def rotation_rpy(rpy: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) ``(3, 3)`` (body to world)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


class ImuModel:
    """Gyro and accelerometer with noise, turn-on bias and bias random walk, at their own rate.

    The true inputs are the body pose, its world angular velocity and its world acceleration;
    :meth:`update` is called every control tick and takes a new sample every
    ``config.every_ticks`` ticks (between samples :attr:`last` is held).

    Args:
        config: the IMU's figures.
        seed: the run's seed.
    """

    def __init__(self, config: ImuConfig, seed: int) -> None:
        self.config = config
        self._rng = _seed_stream(seed, "imu")
        self.gyro_bias_radps = self._rng.normal(0.0, 1.0, 3) * config.gyro_bias_radps
        """The gyro's bias now ``(3,)`` (rad/s)."""
        self.accel_bias_mps2 = self._rng.normal(0.0, 1.0, 3) * config.accel_bias_mps2
        """The accelerometer's bias now ``(3,)`` (m/s^2)."""
        self.dt_s = config.every_ticks * CONTROL_PERIOD_S
        """Time between samples (s)."""
        self._ticks = 0
        self.last: ImuSample | None = None
        """The latest sample (None before the first)."""
        self.fresh = False
        """The last :meth:`update` took a new sample."""

    def update(self, t_s: float, body_rpy: np.ndarray, omega_world_radps: np.ndarray,
               accel_world_mps2: np.ndarray) -> ImuSample:
        """One control tick; returns the latest sample."""
        if self._ticks % self.config.every_ticks == 0 or self.last is None:
            cfg = self.config
            rt = rotation_rpy(body_rpy).T
            root_dt = math.sqrt(self.dt_s)
            if self.last is not None:
                self.gyro_bias_radps = self.gyro_bias_radps + self._rng.normal(0.0, 1.0, 3) * (
                    cfg.gyro_bias_drift_radps_rts * root_dt)
                self.accel_bias_mps2 = self.accel_bias_mps2 + self._rng.normal(0.0, 1.0, 3) * (
                    cfg.accel_bias_drift_mps2_rts * root_dt)
            gyro = rt @ np.asarray(omega_world_radps, dtype=float) + self.gyro_bias_radps
            gyro = gyro + self._rng.normal(0.0, 1.0, 3) * cfg.gyro_noise_radps
            specific = np.asarray(accel_world_mps2, dtype=float) + np.array([0.0, 0.0, GRAVITY_MPS2])
            accel = rt @ specific + self.accel_bias_mps2 + self._rng.normal(0.0, 1.0, 3) * cfg.accel_noise_mps2
            self.last = ImuSample(float(t_s), gyro, accel)
            self.fresh = True
        else:
            self.fresh = False
        self._ticks += 1
        return self.last


__all__ = ["PROFILES", "RATE_SOURCES", "EncoderConfig", "EncoderModel", "ImuConfig", "ImuModel", "ImuSample",
           "LatencyConfig", "LoadCellConfig", "LoadCellModel", "RateConfig", "RateModel", "SensorConfig",
           "rotation_rpy"]
