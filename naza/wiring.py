"""Where the simulator meets the transport: scenarios to run specs, the PyBullet plant to a plant node.

``comms`` knows the robot and Zenoh, never ``sim``; ``sim`` knows the robot and PyBullet, never
Zenoh. This module (and the ``naza`` CLI above it) is where the two are joined:

- :func:`spec_from_scenario` / :func:`resolve_spec`: a :class:`comms.distributed.RunSpec` from
  a scenario (``sim.scenario``), a spec file, or the default;
- :func:`bullet_plant`: the PyBullet world of a spec as a reset :class:`sim.bullet_plant.BulletPlant`;
- :func:`sensing_plant`: that plant behind the robot's sensors when the spec has them
  (:class:`robot.sensing.SensingPlant`, exactly as ``sim.walk.WalkRun`` wraps it);
- :func:`serve_bullet_plant`: ``naza node plant``: that plant served by a plant node;
- :func:`run_reference`: the in-process run of a spec (``sim.robot_run.RobotRun``), the trace a
  distributed run must reproduce.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from comms.distributed import PlantResult, RunSpec, default_spec, load_spec, serve_plant, spec_with_duration
from comms.lockstep import LockstepConfig
from comms.session import SessionConfig


def spec_from_scenario(name_or_path: Any, duration_s: float | None = None) -> RunSpec:
    """A :class:`RunSpec` of a scenario: a name or TOML path (``sim.scenario.load_scenario``) or a ``Scenario``.

    ``naza walk`` runs the same scenario in process (``sim.walk.WalkRun``: the same world, host
    and reset as :func:`run_reference`).
    """
    from sim.scenario import load_scenario
    from sim.walk import leg_controllers_for

    sc = load_scenario(name_or_path) if isinstance(name_or_path, (str, Path)) else name_or_path
    return RunSpec(sc.robot, sc.gait, sc.mission(), float(duration_s or sc.duration_s), sc.world, sc.host,
                   sensors=sc.sensors, controller=leg_controllers_for(sc.sensors))


def with_sensors(spec: RunSpec, sensors: Any) -> RunSpec:
    """``spec`` behind ``sensors`` (a :class:`robot.sensors.SensorConfig`), with that profile's leg controllers.

    The controllers are those ``naza walk`` gives the profile (``sim.walk.leg_controllers_for``: the
    MPC predicts over the thrust delay).
    """
    from dataclasses import replace

    from sim.walk import leg_controllers_for

    return replace(spec, sensors=sensors, controller=leg_controllers_for(sensors))


def start_body_pose(spec: RunSpec, world: Any) -> np.ndarray:
    """The body pose the robot starts standing at: the world's standing pose over the ground under it.

    A start on raised ground, as ``sim.walk.WalkRun`` places it.
    """
    from sim.terrain import ground_height_m

    body = np.array(world.standing_body_pose(), dtype=float)
    terrain = getattr(spec.world, "terrain", None)
    if terrain is not None:
        body[2] += ground_height_m(terrain, body[0], body[1])
    return body


def resolve_spec(scenario: str | None, spec_file: str | None, duration_s: float | None = None) -> RunSpec:
    """The spec of a node: from ``spec_file``, else the scenario, else :func:`comms.distributed.default_spec`."""
    if spec_file is not None:
        return spec_with_duration(load_spec(spec_file), duration_s)
    if scenario is not None:
        return spec_from_scenario(scenario, duration_s)
    return default_spec() if duration_s is None else default_spec(duration_s)


def bullet_plant(spec: RunSpec) -> Any:
    """The PyBullet world of ``spec``, reset standing, as a :class:`sim.bullet_plant.BulletPlant` (close its world)."""
    from sim.bullet_plant import BulletPlant
    from sim.pybullet_robot import PyBulletRobot

    world = PyBulletRobot(spec.robot, spec.world)
    try:
        return BulletPlant(world, spec.robot, spec.sample_time_s, start_body_pose(spec, world),
                           world.standing_foot_poses())
    except BaseException:
        world.close()
        raise


def sensing_plant(spec: RunSpec, plant: Any) -> Any:
    """``plant`` (reset standing) behind the spec's sensors, latencies and cylinders, or itself when ideal.

    The wrap is :class:`robot.sensing.SensingPlant` with the start's stance thrusts held, exactly as
    ``sim.walk.WalkRun`` wraps the in-process plant.
    """
    sensing = spec.sensing
    if sensing is None:
        return plant
    from robot.sensing import SensingPlant

    return SensingPlant(plant, spec.robot, sensing, plant.start.stance_thrust_n)


def serve_bullet_plant(conf: SessionConfig, spec: RunSpec, lockstep: LockstepConfig, stop: threading.Event,
                       n_ticks: int | None = None, progress: bool = False,
                       leg_nodes: Sequence[str] | None = None,
                       leg_groups: Sequence[Sequence[int]] | None = None) -> PlantResult:
    """``naza node plant``: the PyBullet world of ``spec`` served by a plant node.

    The node is :func:`comms.distributed.serve_plant`; with sensors (:func:`sensing_plant`) it steps
    the plant behind them, and the leg controllers reset on the true reading the start was computed
    from, as in process. The world is closed when it returns.
    """
    bullet = bullet_plant(spec)
    try:
        start_readings = bullet.read()
        plant = sensing_plant(spec, bullet)
        n = spec.n_ticks(plant.sample_time_s) if n_ticks is None else n_ticks
        return serve_plant(conf, plant, bullet.start, spec.robot, lockstep, stop, n, progress, leg_nodes,
                           start_readings, leg_groups)
    finally:
        bullet.world.close()


def run_reference(spec: RunSpec, progress: bool = False) -> tuple[dict[str, np.ndarray], float]:
    """The in-process run of ``spec`` (:class:`sim.robot_run.RobotRun`, the same world, host and reset).

    Assembled as ``naza walk`` assembles it (``sim.walk.WalkRun``): the start over the ground, the
    spec's leg controller settings, the plant behind the sensors (:func:`sensing_plant`) and the
    gait's adaptation to the ground when the sensors ask for it.

    Returns:
        The trace (:meth:`robot.trace.RobotTrace.arrays`) and the wall time (s).
    """
    from robot.tick import LocalControl
    from sim.pybullet_robot import PyBulletRobot
    from sim.robot_run import RobotRun

    world = PyBulletRobot(spec.robot, spec.world)
    try:
        run = RobotRun(spec.robot, world, controller=spec.controller, host=spec.make_host())
        run.reset(start_body_pose(spec, world), world.standing_foot_poses())
        run.plant = sensing_plant(spec, run.plant)
        stage = spec.make_host_stage(run.supervisor)
        if stage is not run.supervisor:
            run.control = LocalControl(stage, run.legs.legs)
        n = spec.n_ticks(run.sample_time_s)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, unit="tick", desc="in-process", mininterval=0.5, file=sys.stderr)
        t0 = time.perf_counter()
        for k in range(n):
            run.step()
            if bar is not None and k % 100 == 99:
                bar.update(100)
        wall = time.perf_counter() - t0
        if bar is not None:
            bar.close()
        return run.trace.arrays(), wall
    finally:
        world.close()


def node_wiring() -> Any:
    """The :class:`comms.cli.NodeWiring` of the simulator: scenarios through ``sim.scenario``, the PyBullet plant."""
    from comms.cli import NodeWiring

    return NodeWiring(resolve_spec, serve_bullet_plant)
