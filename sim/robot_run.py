"""Closed-loop runs of the whole robot in PyBullet: host -> six leg controllers -> world.

:class:`RobotRun` steps a :class:`sim.bullet_plant.BulletPlant` through :func:`robot.tick.run_tick`
with the host (:class:`robot.host.HostController` under a :class:`robot.supervisor.HostSupervisor`)
and the leg controllers (:class:`robot.controller.RobotLegControllers`) in this process, records
a trace and computes the metrics of standing and walking runs.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from robot.config import RobotConfig
from robot.controller import RobotControllerConfig, RobotLegControllers
from robot.host import HostController
from robot.supervisor import HostSupervisor
from robot.tick import LocalControl, TickRecord, run_tick
from sim.bullet_plant import BulletPlant

BODY_COLUMNS = ("body_x_m", "body_y_m", "body_z_m", "body_roll_rad", "body_pitch_rad", "body_yaw_rad")
"""CSV names of the body pose columns."""


@dataclass
class RobotTrace:
    """Per-tick records of a run (rows are ticks), appended from :class:`robot.tick.TickRecord` s.

    ``body_pose``, ``body_twist``, ``contact`` and ``contact_n`` are the plant's state after the
    tick's advance; ``foot_act`` the feet's true poses (leg frames) the tick read; ``body_ref``,
    ``foot_ref``, ``stance_w`` and ``mode`` the host's decisions; ``thrust_n``, ``step_us``, ``ok``,
    ``status`` and ``missed`` the legs' commands.
    """

    t_s: list[float] = field(default_factory=list)
    body_pose: list[np.ndarray] = field(default_factory=list)
    body_twist: list[np.ndarray] = field(default_factory=list)
    body_ref: list[np.ndarray] = field(default_factory=list)
    foot_ref: list[np.ndarray] = field(default_factory=list)
    foot_act: list[np.ndarray] = field(default_factory=list)
    thrust_n: list[np.ndarray] = field(default_factory=list)
    step_us: list[np.ndarray] = field(default_factory=list)
    ok: list[np.ndarray] = field(default_factory=list)
    missed: list[np.ndarray] = field(default_factory=list)
    contact: list[np.ndarray] = field(default_factory=list)
    contact_n: list[np.ndarray] = field(default_factory=list)
    stance_w: list[np.ndarray] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    closure_m: list[float] = field(default_factory=list)
    status: list[tuple[str, ...]] = field(default_factory=list)

    def append(self, rec: TickRecord) -> None:
        """Record one tick of a robot with a host and a body."""
        out, after, host = rec.out, rec.after, rec.out.host
        if after is None or host is None:
            raise ValueError(f"tick {rec.tick}: a robot trace needs a plant with a body and a host")
        self.t_s.append(rec.t_s)
        self.body_pose.append(after.body_pose)
        self.body_twist.append(after.body_twist)
        self.body_ref.append(host.body_ref)
        self.foot_ref.append(np.array([r.pose for r in host.targets]))
        self.foot_act.append(np.array([s.true_pose for s in rec.sensors]))
        self.thrust_n.append(out.thrust_n)
        self.step_us.append(out.solve_us)
        self.ok.append(out.ok)
        self.missed.append(out.missed)
        self.status.append(out.status)
        self.contact.append(after.contacts)
        self.contact_n.append(after.wheel_loads_n)
        self.stance_w.append(host.stance_w)
        self.mode.append(host.mode)

    def arrays(self) -> dict[str, np.ndarray]:
        """The trace as numpy arrays (``status`` stays a list of tuples)."""
        return {k: np.asarray(v) for k, v in self.__dict__.items() if k != "status"}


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

    def static_stance_thrusts(self) -> np.ndarray:
        """Thrusts ``(n_legs, 6)`` that carry an equal share of the supported weight per leg (at the reset)."""
        return self._plant().start.stance_thrust_n.copy()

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
            "step_us_median": float(np.median(a["step_us"])),
            "rtf": sim_s / self.wall_s if self.wall_s > 0 else math.nan,
        }

    def write_csv(self, path: str, every: int = 10) -> None:
        """Write every ``every``-th tick: time, body pose/twist/reference, feet, thrusts, status."""
        write_trace_csv(self.trace.arrays(), path, every, self.trace.status)


def write_trace_csv(a: dict[str, np.ndarray], path: str, every: int = 10,
                    status: list[list[str]] | None = None) -> str:
    """CSV of a trace, every ``every``-th tick.

    Time, body pose / reference / twist, and per leg the foot reference and actual pose, the
    thrusts, the control step time and status (when recorded: ``step_us`` and ``status``) and
    the wheel contact.
    """
    n_legs, n_act = a["thrust_n"].shape[1:]
    solver = "step_us" in a and status is not None
    axes = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
    head = ["t_s", *BODY_COLUMNS, *(f"body_{c}_ref" for c in axes)]
    head += [f"body_{c}" for c in ("vx_mps", "vy_mps", "vz_mps", "wx_radps", "wy_radps", "wz_radps")]
    for i in range(n_legs):
        head += [f"leg{i}_ref_{c}" for c in axes] + [f"leg{i}_act_{c}" for c in axes]
        head += [f"leg{i}_thrust_{j}_n" for j in range(n_act)]
        head += ([f"leg{i}_step_us", f"leg{i}_status"] if solver else []) + [f"leg{i}_contact"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        for k in range(0, len(a["t_s"]), every):
            row: list[Any] = [f"{a['t_s'][k]:.4f}"]
            for name in ("body_pose", "body_ref", "body_twist"):
                row += [f"{v:.6g}" for v in a[name][k]]
            for i in range(n_legs):
                row += [f"{v:.6g}" for v in a["foot_ref"][k, i]] + [f"{v:.6g}" for v in a["foot_act"][k, i]]
                row += [f"{v:.5g}" for v in a["thrust_n"][k, i]]
                if solver:
                    row += [f"{a['step_us'][k, i]:.0f}", status[k][i]]  # type: ignore[index]
                row.append(int(a["contact"][k, i]))
            w.writerow(row)
    return path
