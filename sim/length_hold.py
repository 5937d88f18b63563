"""A reference force law for the PyBullet robot (tests and benchmark; not a controller of the robot)."""

from __future__ import annotations

import numpy as np

from legs.errors import require_finite
from legs.interfaces import LegSensors
from sim.bullet_common import check_number


class LengthHold:
    """The trivial force law of the tests and the benchmark (not a controller of the robot).

    f = f_static + K (l_ref - l) - D ldot per actuator, from the encoders only. With K = 0 it
    is "static thrusts plus a little damping". Some K is needed as soon as the ground pushes
    sideways (wheels driven): a leg under constant thrusts has no stiffness, its foot runs
    ahead of the body and the robot falls (docs/pybullet-robot.md).

    Args:
        static_thrusts_n: feed-forward thrusts ``(n_legs, 6)`` (N), e.g.
            :meth:`PyBulletRobot.static_thrusts_n`.
        lengths_ref_m: lengths to hold ``(n_legs, 6)`` (m).
        stiffness_npm: K (N/m).
        damping_nspm: D (N s/m).
    """

    def __init__(self, static_thrusts_n: np.ndarray, lengths_ref_m: np.ndarray, stiffness_npm: float = 0.0,
                 damping_nspm: float = 200.0) -> None:
        self.static_thrusts_n = np.array(static_thrusts_n, dtype=float)
        self.lengths_ref_m = np.array(lengths_ref_m, dtype=float)
        if self.static_thrusts_n.shape != self.lengths_ref_m.shape or self.static_thrusts_n.ndim != 2:
            raise ValueError(f"static_thrusts_n {self.static_thrusts_n.shape} and lengths_ref_m "
                             f"{self.lengths_ref_m.shape} must be equal (n_legs, n_actuators) shapes")
        require_finite("static_thrusts_n", self.static_thrusts_n)
        require_finite("lengths_ref_m", self.lengths_ref_m)
        check_number("stiffness_npm", stiffness_npm, 0.0, strict=False)
        check_number("damping_nspm", damping_nspm, 0.0, strict=False)
        self.stiffness_npm = float(stiffness_npm)
        self.damping_nspm = float(damping_nspm)
        self._out = np.empty_like(self.static_thrusts_n)

    def update(self, sensors: list[LegSensors]) -> np.ndarray:
        """Thrusts ``(n_legs, 6)`` (N) for the readings ``sensors`` (one per leg); the array is reused."""
        out = self._out
        for k, reading in enumerate(sensors):
            out[k] = (self.static_thrusts_n[k] + self.stiffness_npm * (self.lengths_ref_m[k] - reading.lengths_m)
                      - self.damping_nspm * reading.rates_mps)
        return out


__all__ = ["LengthHold"]
