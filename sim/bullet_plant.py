"""The PyBullet robot as the plant node's robot (``comms.lockstep.RobotBodyPlant``).

:class:`BulletPlant` wraps a :class:`sim.robot_run.RobotRun` that has been reset (its world, a
:class:`sim.pybullet_robot.PyBulletRobot`, standing where the in-process run starts) and
steps the world through exactly the calls :meth:`RobotRun.step` makes, in the same order, on
the same clock (``t_s`` advanced by the controller's sample time, as ``RobotRun`` does):

=====================  ===============================================================
``RobotRun.step``       plant node tick k with :class:`BulletPlant`
=====================  ===============================================================
``world.read()``        :meth:`read` (t_s replaced by the run's clock)
``foot_contacts()[0]``  :meth:`robot_state` (also ``body_state()``), sent to the host
``_apply_wheels``       :meth:`set_wheels` (only when the commands change)
``world.apply``         :meth:`apply`
``world.advance``       :meth:`advance` (then the trace row, as ``RobotRun.step`` records)
=====================  ===============================================================

The controllers and the host run elsewhere (leg and host nodes); their arithmetic is the
in-process one, fed with the same numbers (JSON round-trips floats exactly), so the trace
equals ``RobotRun.trace`` row for row (:func:`trace_difference`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from legs.interfaces import LegSensors
from robot.config import RobotConfig
from robot.host import HostController
from sim.robot_run import RobotRun, RobotTrace

TRACE_FIELDS: tuple[str, ...] = ("t_s", "body_pose", "body_twist", "foot_act", "thrust_n", "contact", "contact_n")
"""The ``RobotTrace`` fields the plant knows (references, solver figures and status live on the other nodes)."""


def standing_run(robot: RobotConfig, host: HostController | None = None, world_config: Any = None,
                 world: Any = None) -> RobotRun:
    """A :class:`RobotRun` on a new (or the given) PyBullet world, reset standing on its default pose.

    Args:
        robot: the robot model.
        host: the host (a standing host when None).
        world_config: a :class:`sim.pybullet_robot.PyBulletRobotConfig` (defaults when None).
        world: an already-built world to use instead of a new one (``world_config`` ignored).
    """
    from sim.pybullet_robot import PyBulletRobot

    if world is None:
        world = PyBulletRobot(robot, world_config)
    run = RobotRun(robot, world, host=host)
    run.reset(world.standing_body_pose(), world.standing_foot_poses())
    return run


class BulletPlant:
    """A reset :class:`RobotRun`'s world, stepped by a plant node instead of by ``RobotRun.step``.

    Args:
        run: a :class:`RobotRun` after :meth:`RobotRun.reset` (its controllers and host are not used).
        record: keep a trace of :data:`TRACE_FIELDS` (as ``RobotRun.step`` records them).
    """

    def __init__(self, run: RobotRun, record: bool = True) -> None:
        self.run = run
        self.world = run.world
        self.n_legs = int(run.robot.n_legs)
        self.sample_time_s = float(run.sample_time_s)
        self.t_s = float(run.t_s)
        self.hold_thrusts = np.array(run.static_stance_thrusts())
        """Per-leg thrusts ``(n_legs, 6)`` (N) the in-process run seeds its controllers with."""
        self.trace = RobotTrace() if record else None
        self._wheel_key: tuple = tuple(run._wheel_key)
        self._sensors: list[LegSensors] | None = None
        self._thrusts: np.ndarray | None = None

    def read(self) -> list[LegSensors]:
        """Every leg's reading, stamped with the run's clock (ground truth kept for the trace)."""
        sensors = self.world.read()
        self._sensors = [dataclasses.replace(s, t_s=self.t_s) for s in sensors]
        return self._sensors

    def robot_state(self) -> tuple[Sequence[bool], np.ndarray, np.ndarray]:
        """Wheel contacts ``(n_legs,)`` and the true body pose and twist ``(6,)`` (IMU and odometry)."""
        contacts = np.asarray(self.world.foot_contacts()[0])
        pose, twist = self.world.body_state()
        return [bool(c) for c in contacts], pose, twist

    def wheel_loads_n(self) -> np.ndarray:
        """Ground normal force ``(n_legs,)`` on every wheel (N), as ``RobotRun.step`` passes it to the host."""
        return np.asarray(self.world.foot_contacts()[1], dtype=float)

    def set_wheels(self, modes: Sequence[str], speeds_radps: Sequence[float]) -> None:
        """Send the wheel commands to the world when they change (as ``RobotRun._apply_wheels``)."""
        key = (tuple(modes), tuple(float(v) for v in speeds_radps))
        if key == self._wheel_key:
            return
        for i, (mode, speed) in enumerate(zip(modes, speeds_radps, strict=True)):
            self.world.set_wheel_mode(i, mode, float(speed))
        self._wheel_key = key

    def apply(self, thrusts: Sequence[np.ndarray]) -> None:
        """Set every leg's thrusts ``(n_legs, 6)`` (N) for the next :meth:`advance`."""
        self._thrusts = np.array([np.asarray(t, dtype=float) for t in thrusts])
        self.world.apply(self._thrusts)

    def advance(self) -> None:
        """Advance the world one control period and record the tick."""
        self.world.advance()
        tr = self.trace
        if tr is not None and self._sensors is not None and self._thrusts is not None:
            body, twist = self.world.body_state()
            tr.t_s.append(self.t_s)
            tr.body_pose.append(body)
            tr.body_twist.append(twist)
            tr.foot_act.append(np.array([s.true_pose for s in self._sensors]))
            tr.thrust_n.append(self._thrusts)
            tr.contact.append(np.asarray(self.world.foot_contacts()[0]))
            tr.contact_n.append(np.asarray(self.world.foot_contacts()[1], dtype=float))
        self.t_s = self.t_s + self.sample_time_s

    def trace_arrays(self) -> dict[str, np.ndarray]:
        """The recorded :data:`TRACE_FIELDS` as arrays (rows are ticks)."""
        if self.trace is None:
            return {}
        return {name: np.asarray(getattr(self.trace, name)) for name in TRACE_FIELDS}


def trace_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, float]:
    """Largest absolute difference per field of :data:`TRACE_FIELDS` over the common ticks.

    Contacts count as 0/1. Raises ValueError when the traces hold different numbers of ticks.
    """
    na, nb = len(a["t_s"]), len(b["t_s"])
    if na != nb:
        raise ValueError(f"traces differ in length: {na} vs {nb} ticks")
    out = {}
    for name in TRACE_FIELDS:
        x, y = np.asarray(a[name], dtype=float), np.asarray(b[name], dtype=float)
        out[name] = float(np.max(np.abs(x - y))) if x.size else 0.0
    return out


def robot_trace(arrays: dict[str, np.ndarray]) -> RobotTrace:
    """A :class:`RobotTrace` holding the :data:`TRACE_FIELDS` of a plant trace (the other fields empty)."""
    tr = RobotTrace()
    for name in TRACE_FIELDS:
        setattr(tr, name, [row.copy() if isinstance(row, np.ndarray) else row for row in np.asarray(arrays[name])])
    tr.t_s = [float(t) for t in arrays["t_s"]]
    return tr
