"""Models of the actuators' thrust path: transport delay, the cylinders' thrust dynamics, saturation.

Pure numpy, stepped once per control tick. A thrust command passes through :class:`DelayLine`
(the slave CPU to the drive, in ticks) and :class:`ActuatorModel` (the electric cylinder: a
first-order lag of ``bandwidth_hz``, a slew-rate limit, saturation at the rated thrust) before
it acts on the leg for the tick. docs/sensors.md gives the reasons for the defaults.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from legs.errors import ConfigError


@dataclass(frozen=True)
class ActuatorConfig:
    """Thrust dynamics of the electric cylinders (``[sensors.actuator]``)."""

    bandwidth_hz: float = 0.0
    """-3 dB bandwidth of the thrust's first-order response to its command (Hz; 0: instantaneous)."""
    slew_n_per_s: float = 0.0
    """Largest rate of change of thrust (N/s; 0: unlimited)."""

    def __post_init__(self) -> None:
        for name, high in (("bandwidth_hz", 1e5), ("slew_n_per_s", 1e9)):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or not 0 <= v <= high:
                raise ConfigError(f"sensors.actuator.{name} must be a finite number >= 0 and <= {high:g} "
                                  f"(0: off), got {v!r}")

    @property
    def instantaneous(self) -> bool:
        """No lag and no slew limit: thrust is the (saturated) command."""
        return self.bandwidth_hz == 0.0 and self.slew_n_per_s == 0.0


class DelayLine:
    """A fixed delay of ``ticks`` control ticks on an array signal.

    Args:
        ticks: the delay (0: pass through).
        initial: the value output until the first input has come through.
    """

    def __init__(self, ticks: int, initial: np.ndarray) -> None:
        if not isinstance(ticks, int) or isinstance(ticks, bool) or ticks < 0:
            raise ConfigError(f"delay ticks must be an integer >= 0, got {ticks!r}")
        self.ticks = ticks
        self._queue: deque[np.ndarray] = deque(np.array(initial, dtype=float) for _ in range(ticks))

    def push(self, value: np.ndarray) -> np.ndarray:
        """Put this tick's input in, return the output of this tick (the input of ``ticks`` ago)."""
        if self.ticks == 0:
            return np.asarray(value)
        self._queue.append(np.array(value, dtype=float))
        return self._queue.popleft()


class ActuatorModel:
    """Every cylinder's thrust following its command (first order, slew limit, saturation).

    Exact discretisation of the first-order lag over one tick ``dt``:
    ``f <- f + (1 - exp(-2 pi bandwidth dt)) (u - f)``, then the change is clipped to
    ``slew_n_per_s dt`` and the thrust to ``+-limit_n``.

    Args:
        config: bandwidth and slew limit.
        limit_n: the rated thrust (N): saturation.
        sample_time_s: the tick (s).
        initial_n: the thrusts at the start ``(..., n_actuators)`` (N).
    """

    def __init__(self, config: ActuatorConfig, limit_n: float, sample_time_s: float, initial_n: np.ndarray) -> None:
        self.config = config
        self.limit_n = float(limit_n)
        bw = config.bandwidth_hz
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * bw * sample_time_s) if bw else 1.0
        """Weight of the command in one tick's update."""
        self.max_step_n = config.slew_n_per_s * sample_time_s if config.slew_n_per_s else math.inf
        """Largest change of thrust in one tick (N)."""
        self.thrust_n = np.clip(np.array(initial_n, dtype=float), -self.limit_n, self.limit_n)
        """The thrusts acting now (N)."""

    def step(self, command_n: np.ndarray) -> np.ndarray:
        """One tick: the thrusts that act for it, from the command that reached the drives (N)."""
        command = np.asarray(command_n, dtype=float)
        if self.config.instantaneous:
            self.thrust_n = np.clip(command, -self.limit_n, self.limit_n)
            return self.thrust_n.copy()
        step = self.alpha * (command - self.thrust_n)
        if math.isfinite(self.max_step_n):
            step = np.clip(step, -self.max_step_n, self.max_step_n)
        self.thrust_n = np.clip(self.thrust_n + step, -self.limit_n, self.limit_n)
        return self.thrust_n.copy()


__all__ = ["ActuatorConfig", "ActuatorModel", "DelayLine"]
