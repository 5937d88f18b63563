"""The PyBullet robot as a :class:`robot.tick.RobotPlant`: what every runner and the plant node step.

:class:`BulletPlant` wraps a :class:`sim.pybullet_robot.PyBulletRobot`. It resets the world
standing (or on a given pose) once, keeps the run's clock (``t_s`` advanced by the control
period per :meth:`advance`), stamps every reading with it, reads the body and the wheel
contacts once per tick (after each advance) and sends wheel commands to the world only when
they change. In process (``sim.robot_run.RobotRun``) and in a plant node alike, the world is
stepped through :func:`robot.tick.run_tick` and these methods only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from legs.interfaces import LegSensors
from robot.config import RobotConfig
from robot.start import StandingStart, standing_start
from robot.tick import PlantState, WheelCommand, record_builder

_plant_state = record_builder(PlantState)


class BulletPlant:
    """A PyBullet robot world, reset and stepped one control period at a time.

    Args:
        world: a :class:`sim.pybullet_robot.PyBulletRobot` built for ``robot``.
        robot: the robot model.
        sample_time_s: the control period (s), checked against the world's (None: the world's).
        body_pose: body pose ``(6,)`` to reset to (default the world's standing pose).
        foot_poses_leg: feet ``(n_legs, 6)`` in their leg frames (default the standing feet).
    """

    def __init__(self, world: Any, robot: RobotConfig, sample_time_s: float | None = None,
                 body_pose: np.ndarray | None = None, foot_poses_leg: np.ndarray | None = None) -> None:
        self.world = world
        self.robot = robot
        self.n_legs = int(robot.n_legs)
        self.sample_time_s = float(world.sample_time_s)
        if sample_time_s is not None and float(sample_time_s) != self.sample_time_s:
            raise ValueError(f"the control period {sample_time_s} s differs from the world's sample_time_s "
                             f"{self.sample_time_s} s: both come from legs.config.CONTROL_PERIOD_S")
        body = world.standing_body_pose() if body_pose is None else body_pose
        feet = world.standing_foot_poses() if foot_poses_leg is None else foot_poses_leg
        world.reset(0.0, body, feet)
        self._wheels = WheelCommand(("locked",) * self.n_legs, (0.0,) * self.n_legs)
        self._state = self._measure()
        self.start: StandingStart = standing_start(robot, self._state.body_pose, world.read())
        """Where the run starts (host reset, leg seeds, the plant node's held thrusts)."""

    @property
    def t_s(self) -> float:
        """The run's clock (s): the world's, which :meth:`advance` moves on by ``sample_time_s``."""
        return float(self.world.t_s)

    def _measure(self) -> PlantState:
        world = self.world
        body, twist = world.body_state()
        contacts, loads = world.foot_contacts()
        # in process every leg answers and the plant has no fault of its own: the defaults
        return _plant_state(float(world.t_s), np.asarray(contacts), body, twist, np.asarray(loads, dtype=float),
                            None, "")

    def read(self) -> list[LegSensors]:
        """Every leg's reading (ground truth included), stamped with the run's clock."""
        return self.world.read()

    def state(self) -> PlantState:
        """The body, wheel contacts and loads as the last advance (or the reset) left them."""
        return self._state

    def set_wheels(self, wheels: WheelCommand) -> None:
        """Send the wheel commands to the world when they change."""
        if wheels == self._wheels:
            return
        for i, (mode, speed) in enumerate(zip(wheels.modes, wheels.speeds_radps, strict=True)):
            self.world.set_wheel_mode(i, mode, float(speed))
        self._wheels = wheels

    def apply(self, thrusts: np.ndarray) -> None:
        """Set every leg's thrusts ``(n_legs, 6)`` (N) for the next :meth:`advance`."""
        self.world.apply(thrusts)

    def advance(self) -> None:
        """Advance the world one control period and measure it."""
        self.world.advance()
        self._state = self._measure()

    def closure_error_m(self) -> float:
        """Largest closure error of the legs' loops (m)."""
        return float(self.world.closure_error_m())
