"""Closed-loop runs of the whole robot in PyBullet: host -> six leg controllers -> world.

:class:`RobotRun` steps a :class:`sim.bullet_plant.BulletPlant` through :func:`robot.tick.run_tick`
with the host (:class:`robot.host.HostController` under a :class:`robot.supervisor.HostSupervisor`)
and the leg controllers (:class:`robot.controller.RobotLegControllers`) in this process, records
a trace and computes the metrics of standing and walking runs.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from legs.mpc import QP_PATH_DENSE, QP_PATH_OSQP
from robot.config import RobotConfig
from robot.controller import RobotControllerConfig, RobotLegControllers
from robot.host import HostController
from robot.supervisor import HostSupervisor
from robot.tick import LocalControl, TickRecord, run_tick
from robot.trace import RobotTrace, write_trace_csv
from sim.bullet_plant import BulletPlant


class RobotRun:
    """One closed-loop run of the robot in process: :func:`robot.tick.run_tick` with a :class:`LocalControl`.

    Args:
        robot: the robot model.
        world: a PyBulletRobot (or any object with its methods) already built for ``robot``.
        controller: per-leg controller settings.
        host: the host; a standing host when None.
    """

    def __init__(self, robot: RobotConfig, world: Any, controller: RobotControllerConfig | None = None,
                 host: HostController | None = None) -> None:
        controller = controller or RobotControllerConfig()
        self.robot = robot
        self.world = world
        self.legs = RobotLegControllers(robot, controller)
        self.host = host or HostController(robot)
        self.supervisor = HostSupervisor(self.host)
        self.control = LocalControl(self.supervisor, self.legs.legs)
        self.trace = RobotTrace()
        self.sample_time_s = controller.leg.sample_time_s
        self.wall_s = 0.0
        self.plant: BulletPlant | None = None
        self.tick = 0
        self.last: TickRecord | None = None
        """The last tick (readings, host decisions, commands) for status messages."""

    @property
    def t_s(self) -> float:
        """The run's clock (s)."""
        return 0.0 if self.plant is None else self.plant.t_s

    def reset(self, body_pose: np.ndarray, foot_poses_leg: np.ndarray) -> None:
        """Place the robot standing and align host and controllers with it."""
        self.plant = BulletPlant(self.world, self.robot, self.sample_time_s, body_pose, foot_poses_leg)
        start = self.plant.start
        self.host.reset(0.0, start.body_pose, start.foot_world)
        self.legs.reset(0.0, self.plant.read(), start.stance_thrust_n)
        self.tick = 0
        self.last = None

    def _plant(self) -> BulletPlant:
        if self.plant is None:
            raise RuntimeError("RobotRun: call reset() before stepping")
        return self.plant

    def step(self) -> TickRecord:
        """One control period (:func:`robot.tick.run_tick`), recorded."""
        rec = run_tick(self.tick, self._plant(), self.control)
        self.trace.append(rec)
        self.last = rec
        self.tick += 1
        return rec

    def run(self, duration_s: float, progress: bool = False,
            on_tick: Callable[["RobotRun"], None] | None = None, closure_every: int = 20) -> None:
        """Run for ``duration_s`` simulated seconds."""
        n = int(round(duration_s / self.sample_time_s))
        plant = self._plant()
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, unit="tick", desc="robot", leave=False, mininterval=0.5)
        t0 = time.perf_counter()
        try:
            for k in range(n):
                self.step()
                if k % closure_every == 0:
                    self.trace.closure_m.append(plant.closure_error_m())
                if on_tick is not None:
                    on_tick(self)
                if bar is not None and k % 100 == 0:
                    bar.update(min(100, n - k))
        finally:
            self.wall_s += time.perf_counter() - t0
            if bar is not None:
                bar.close()

    # ------------------------------------------------------------------------------
    def standing_metrics(self) -> dict[str, Any]:
        """Body height / attitude errors, thrust peaks, closure, solver figures."""
        a = self.trace.arrays()
        pose, ref = a["body_pose"], a["body_ref"]
        err = pose - ref
        lim = self.robot.leg.thrust_limit_n
        sim_s = len(a["t_s"]) * self.sample_time_s
        return {
            "duration_s": sim_s,
            "height_error_mm_max": float(np.max(np.abs(err[:, 2])) * 1e3),
            "height_error_mm_rms": float(np.sqrt(np.mean(err[:, 2] ** 2)) * 1e3),
            "roll_deg_max": float(np.degrees(np.max(np.abs(pose[:, 3])))),
            "pitch_deg_max": float(np.degrees(np.max(np.abs(pose[:, 4])))),
            "roll_error_deg_max": float(np.degrees(np.max(np.abs(err[:, 3])))),
            "pitch_error_deg_max": float(np.degrees(np.max(np.abs(err[:, 4])))),
            "force_max_n": float(np.max(np.abs(a["thrust_n"]))),
            "force_limit_n": lim,
            "closure_mm_max": float(np.max(a["closure_m"]) * 1e3) if a["closure_m"].size else math.nan,
            "qp_failures": int(np.sum(~a["ok"])),
            "qp_dense_steps": int(np.sum(a["qp_path"] == QP_PATH_DENSE)),
            "qp_osqp_steps": int(np.sum(a["qp_path"] == QP_PATH_OSQP)),
            "step_us_median": float(np.median(a["step_us"])),
            "rtf": sim_s / self.wall_s if self.wall_s > 0 else math.nan,
        }

    def write_csv(self, path: str, every: int = 10) -> None:
        """Write every ``every``-th tick: time, body pose/twist/reference, feet, thrusts, status."""
        write_trace_csv(self.trace.arrays(), path, every, self.trace.status)
