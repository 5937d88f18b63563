"""A robot plant seen through its sensors and driven through its actuators: :class:`SensingPlant`.

:class:`SensingPlant` wraps any :class:`robot.tick.RobotPlant` (the PyBullet world, numpy legs,
hardware in a test rig) and keeps its contract, so every runner gets the sensors through the one
tick of :func:`robot.tick.run_tick`:

- :meth:`SensingPlant.read` returns the encoders' lengths and rates as the sensor models of
  :mod:`robot.sensors` report them (the ground truth ``true_pose`` / ``true_twist`` stays in
  each reading for the metrics, as on every plant);
- :meth:`SensingPlant.state` returns what the host may know: load-cell loads, contacts detected
  on them with hysteresis and, when the profile says so, the body pose and twist of the state
  estimator (:mod:`robot.estimation`) instead of the true ones; it is ``host_link_ticks`` old
  (the CAN bus between the slave CPUs and the host);
- :meth:`SensingPlant.apply` sends the legs' thrust commands through the ``leg_thrust_ticks``
  delay and the cylinders' dynamics (:mod:`robot.actuators`) before the inner plant applies them;
- :meth:`SensingPlant.true_state` is the inner plant's true state, which :func:`robot.tick.run_tick`
  records as the tick's ``after`` (ground truth for the metrics only).

:class:`SensingLegPlant` does the same for one leg on a bench (a :class:`legs.interfaces.LegPlant`:
``naza leg-track --sensors``).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from legs.interfaces import LegSensors
from robot.actuators import ActuatorModel, DelayLine
from robot.config import RobotConfig
from robot.sensors import EncoderModel, ImuModel, LoadCellModel, RateModel, SensorConfig
from robot.tick import PlantState, RobotPlant, WheelCommand, record_builder

_leg_sensors = record_builder(LegSensors)
_plant_state = record_builder(PlantState)


class ContactDetector:
    """Wheel contact from measured loads with hysteresis: on above ``on_n``, off below ``off_n``.

    Args:
        on_n: load that starts a contact (N).
        off_n: load that ends one (N), <= ``on_n``.
        initial: the contacts at the start ``(n,)`` bool.
    """

    def __init__(self, on_n: float, off_n: float, initial: np.ndarray) -> None:
        if off_n > on_n:
            raise ValueError(f"contact off threshold {off_n} N must be <= the on threshold {on_n} N")
        self.on_n = float(on_n)
        self.off_n = float(off_n)
        self.contact = np.array(initial, dtype=bool)
        """The detected contacts now ``(n,)``."""

    def update(self, loads_n: np.ndarray) -> np.ndarray:
        """One sample of every load ``(n,)`` (N); returns the detected contacts."""
        loads = np.asarray(loads_n, dtype=float)
        self.contact = np.where(self.contact, loads > self.off_n, loads > self.on_n)
        return self.contact.copy()


class SensingPlant:
    """A :class:`robot.tick.RobotPlant` behind the robot's sensor models, latencies and actuators.

    Args:
        plant: the true plant (already reset where the run starts).
        robot: the robot model (legs, actuators, thrust limit).
        config: the sensors (``[sensors]``).
        initial_thrust_n: the thrusts acting at the start ``(n_legs, n_actuators)`` (N; zeros when None):
            what the delay line and the cylinders hold before the first command comes through.
        estimator: the state estimator the host reads when ``config.estimate`` (a
            :class:`robot.estimation.BodyEstimator`; built here when None).
    """

    def __init__(self, plant: RobotPlant, robot: RobotConfig, config: SensorConfig,
                 initial_thrust_n: np.ndarray | None = None, estimator: Any = None) -> None:
        self.inner = plant
        self.robot = robot
        self.config = config
        self.n_legs = int(plant.n_legs)
        self.sample_time_s = float(plant.sample_time_s)
        n_act = int(robot.leg.n_actuators)
        shape = (self.n_legs, n_act)
        seed = config.seed
        self.encoder = EncoderModel(config.encoder, shape, seed)
        self.rates = RateModel(config.rate, shape, self.sample_time_s, seed)
        self.load_cells = LoadCellModel(config.load_cell, self.n_legs, seed)
        self.imu = ImuModel(config.imu, seed)
        thrust0 = np.zeros(shape) if initial_thrust_n is None else np.asarray(initial_thrust_n, dtype=float)
        self.thrust_delay = DelayLine(config.latency.leg_thrust_ticks, thrust0)
        self.actuators = ActuatorModel(config.actuator, robot.leg.thrust_limit_n, self.sample_time_s, thrust0)
        self.applied_n = thrust0.copy()
        """The thrusts the cylinders exert in the last applied tick ``(n_legs, n_actuators)`` (N)."""
        truth = plant.state()
        if truth is None:
            raise ValueError("SensingPlant needs a plant with a body (plant.state() returned None)")
        cells = config.load_cell
        self.contacts = ContactDetector(cells.contact_on_n, cells.contact_off_n, truth.contacts)
        self.estimator = estimator
        if config.estimate and estimator is None:
            from robot.estimation import BodyEstimator

            self.estimator = BodyEstimator(robot, config, truth.body_pose, truth.body_twist, self.sample_time_s)
        from robot.estimation import EstimationLog

        self.log = EstimationLog()
        """The estimates beside the truth, every tick (metrics only; empty without an estimator)."""
        self._tick = 0
        self._read_tick = -1
        self._reading: list[LegSensors] = []
        self._prev_velocity = np.array(truth.body_twist[:3], dtype=float)
        self._states: deque[PlantState] = deque(maxlen=config.latency.host_link_ticks + 1)
        self._update_imu(truth, np.zeros(3))
        self._states.append(self._measure(truth))

    # ---- passthrough of the run's plant
    @property
    def t_s(self) -> float:
        """The inner plant's clock (s)."""
        return float(self.inner.t_s)      # type: ignore[attr-defined]

    @property
    def start(self) -> Any:
        """Where the run started (the inner plant's ``start``)."""
        return self.inner.start           # type: ignore[attr-defined]

    @property
    def world(self) -> Any:
        """The inner plant's world."""
        return self.inner.world           # type: ignore[attr-defined]

    def closure_error_m(self) -> float:
        """The inner plant's largest closure error (m)."""
        return float(self.inner.closure_error_m())   # type: ignore[attr-defined]

    # ---- the RobotPlant contract
    def read(self) -> list[LegSensors]:
        """Every leg's encoders as the sensor models report them (once per tick; truth kept for metrics)."""
        if self._read_tick == self._tick:
            return list(self._reading)
        true = self.inner.read()
        lengths = self.encoder.measure(np.array([s.lengths_m for s in true]))
        rates = self.rates.measure(lengths, np.array([s.rates_mps for s in true]))
        build = _leg_sensors
        self._reading = [build(s.t_s, length, rate, s.true_pose, s.true_twist)
                         for s, length, rate in zip(true, lengths, rates, strict=True)]
        self._read_tick = self._tick
        return list(self._reading)

    def state(self) -> PlantState:
        """What the host may know, ``host_link_ticks`` old: measured loads, detected contacts, the body estimate."""
        return self._states[0]

    def true_state(self) -> PlantState | None:
        """The inner plant's true state now (metrics only)."""
        return self.inner.state()

    def set_wheels(self, wheels: WheelCommand) -> None:
        """Wheel commands pass straight on (the estimator hears them: rolling wheels carry its anchors)."""
        if self.estimator is not None:
            self.estimator.set_wheels(wheels.modes, wheels.speeds_radps)
        self.inner.set_wheels(wheels)

    def estimation_errors(self) -> dict[str, float]:
        """The estimator's error figures against the truth (:meth:`robot.estimation.EstimationLog.errors`)."""
        return self.log.errors()

    def apply(self, thrusts: np.ndarray) -> None:
        """Thrust commands through the delay and the cylinders' dynamics, then to the inner plant."""
        delayed = self.thrust_delay.push(np.asarray(thrusts, dtype=float))
        self.applied_n = self.actuators.step(delayed)
        self.inner.apply(self.applied_n)

    def advance(self) -> None:
        """Advance the inner plant, sample the IMU and load cells, update the estimate."""
        self.inner.advance()
        self._tick += 1
        truth = self.inner.state()
        if truth is None:
            raise ValueError("the inner plant lost its body (state() returned None)")
        velocity = np.asarray(truth.body_twist[:3], dtype=float)
        accel = (velocity - self._prev_velocity) / self.sample_time_s
        self._prev_velocity = velocity.copy()
        self._update_imu(truth, accel)
        self._states.append(self._measure(truth))

    # ---- internals
    def _update_imu(self, truth: PlantState, accel_world_mps2: np.ndarray) -> None:
        self.imu.update(truth.t_s, truth.body_pose[3:6], truth.body_twist[3:6], accel_world_mps2)

    def _measure(self, truth: PlantState) -> PlantState:
        loads = self.load_cells.measure(truth.wheel_loads_n)
        contacts = self.contacts.update(loads)
        pose, twist = truth.body_pose, truth.body_twist
        if self.estimator is not None and self.config.estimate:
            sample = self.imu.last
            est = self.estimator.update(truth.t_s, sample if self.imu.fresh else None, self.read(), contacts, loads)
            pose, twist = est.body_pose, est.body_twist
            self.log.append(pose, twist, truth.body_pose, truth.body_twist)
        return _plant_state(truth.t_s, contacts, np.array(pose, dtype=float), np.array(twist, dtype=float), loads,
                            truth.legs_answering, truth.fault)


class SensingLegPlant:
    """One leg on a bench (:class:`legs.interfaces.LegPlant`) behind its encoders, rate, delay and cylinders.

    Args:
        plant: the true leg plant.
        config: the sensors (the encoder, rate, latency and actuator parts apply to a lone leg).
        thrust_limit_n: the cylinders' rated thrust (N).
    """

    def __init__(self, plant: Any, config: SensorConfig, thrust_limit_n: float) -> None:
        self.inner = plant
        self.config = config
        self.sample_time_s = float(plant.sample_time_s)
        self.thrust_limit_n = float(thrust_limit_n)
        self._reset_models(np.zeros(6))

    def _reset_models(self, thrust0: np.ndarray) -> None:
        cfg = self.config
        self.encoder = EncoderModel(cfg.encoder, (6,), cfg.seed)
        self.rates = RateModel(cfg.rate, (6,), self.sample_time_s, cfg.seed)
        self.thrust_delay = DelayLine(cfg.latency.leg_thrust_ticks, thrust0)
        self.actuators = ActuatorModel(cfg.actuator, self.thrust_limit_n, self.sample_time_s, thrust0)

    def _measured(self, true: LegSensors) -> LegSensors:
        lengths = self.encoder.measure(true.lengths_m)
        rates = self.rates.measure(lengths, true.rates_mps)
        return LegSensors(true.t_s, lengths, rates, true.true_pose, true.true_twist)

    def reset(self, t_s: float, pose: np.ndarray) -> LegSensors:
        """Reset the leg and the models (delay and cylinders start at zero thrust)."""
        true = self.inner.reset(t_s, pose)
        self._reset_models(np.zeros(len(true.lengths_m)))
        lengths = self.encoder.measure(true.lengths_m)
        self.rates.reset(lengths, true.rates_mps)
        return LegSensors(true.t_s, lengths, np.asarray(true.rates_mps, dtype=float), true.true_pose,
                          true.true_twist)

    def step(self, thrust_n: np.ndarray) -> LegSensors:
        """The command through the delay and the cylinders, one period of the leg, the new reading."""
        applied = self.actuators.step(self.thrust_delay.push(np.asarray(thrust_n, dtype=float)))
        return self._measured(self.inner.step(applied))

    def close(self) -> None:
        """Close the inner plant when it can be."""
        close = getattr(self.inner, "close", None)
        if close is not None:
            close()


__all__ = ["ContactDetector", "SensingLegPlant", "SensingPlant"]
