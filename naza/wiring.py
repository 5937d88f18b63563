"""Where the simulator meets the transport: scenarios to run specs, the PyBullet plant to a plant node.

``comms`` knows the robot and Zenoh, never ``sim``; ``sim`` knows the robot and PyBullet, never
Zenoh. This module (and the ``naza`` CLI above it) is where the two are joined:

- :func:`spec_from_scenario` / :func:`resolve_spec`: a :class:`comms.distributed.RunSpec` from
  a scenario (``sim.scenario``), a spec file, or the default;
- :func:`bullet_plant`: the PyBullet world of a spec as a reset :class:`sim.bullet_plant.BulletPlant`;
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

    sc = load_scenario(name_or_path) if isinstance(name_or_path, (str, Path)) else name_or_path
    return RunSpec(sc.robot, sc.gait, sc.mission(), float(duration_s or sc.duration_s), sc.world, sc.host)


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
        return BulletPlant(world, spec.robot)
    except BaseException:
        world.close()
        raise


def serve_bullet_plant(conf: SessionConfig, spec: RunSpec, lockstep: LockstepConfig, stop: threading.Event,
                       n_ticks: int | None = None, progress: bool = False,
                       leg_nodes: Sequence[str] | None = None) -> PlantResult:
    """``naza node plant``: the PyBullet world of ``spec`` served by a plant node.

    The node is :func:`comms.distributed.serve_plant`; the world is closed when it returns.
    """
    plant = bullet_plant(spec)
    try:
        n = spec.n_ticks(plant.sample_time_s) if n_ticks is None else n_ticks
        return serve_plant(conf, plant, plant.start, spec.robot, lockstep, stop, n, progress, leg_nodes)
    finally:
        plant.world.close()


def run_reference(spec: RunSpec, progress: bool = False) -> tuple[dict[str, np.ndarray], float]:
    """The in-process run of ``spec`` (:class:`sim.robot_run.RobotRun`, the same world, host and reset).

    Returns:
        The trace (:meth:`robot.trace.RobotTrace.arrays`) and the wall time (s).
    """
    from sim.pybullet_robot import PyBulletRobot
    from sim.robot_run import RobotRun

    world = PyBulletRobot(spec.robot, spec.world)
    try:
        run = RobotRun(spec.robot, world, host=spec.make_host())
        run.reset(world.standing_body_pose(), world.standing_foot_poses())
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
