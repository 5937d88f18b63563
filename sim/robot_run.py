"""Closed-loop runs of the whole robot in PyBullet: host -> six leg controllers -> world.

:class:`RobotRun` wires a :class:`sim.pybullet_robot.PyBulletRobot`, the host
(:class:`robot.host.HostController`) and the leg controllers
(:class:`robot.controller.RobotLegControllers`) on the world's clock, records a trace and
computes the metrics of standing and walking runs.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from legs.config import GRAVITY_MPS2
from legs.interfaces import LegCommand
from robot.config import RobotConfig
from robot.controller import RobotControllerConfig, RobotLegControllers, supported_mass_kg
from robot.frames import foot_world_from_leg
from robot.host import HostController

BODY_COLUMNS = ("body_x_m", "body_y_m", "body_z_m", "body_roll_rad", "body_pitch_rad", "body_yaw_rad")
"""CSV names of the body pose columns."""


@dataclass
class RobotTrace:
    """Per-tick records of a run (rows are ticks)."""

    t_s: list[float] = field(default_factory=list)
    body_pose: list[np.ndarray] = field(default_factory=list)
    body_twist: list[np.ndarray] = field(default_factory=list)
    body_ref: list[np.ndarray] = field(default_factory=list)
    foot_ref: list[np.ndarray] = field(default_factory=list)
    foot_act: list[np.ndarray] = field(default_factory=list)
    thrust_n: list[np.ndarray] = field(default_factory=list)
    step_us: list[np.ndarray] = field(default_factory=list)
    ok: list[np.ndarray] = field(default_factory=list)
    contact: list[np.ndarray] = field(default_factory=list)
    contact_n: list[np.ndarray] = field(default_factory=list)
    closure_m: list[float] = field(default_factory=list)
    status: list[list[str]] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """The trace as numpy arrays."""
        return {k: np.asarray(v) for k, v in self.__dict__.items() if k != "status"}


class RobotRun:
    """One closed-loop run of the robot.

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
        self.trace = RobotTrace()
        self.t_s = 0.0
        self.sample_time_s = controller.leg.sample_time_s
        self.deadline_misses = 0
        self.wall_s = 0.0
        self._wheel_key: tuple = ()
        self._contacts: np.ndarray | None = None
        self._loads: np.ndarray | None = None
        self._body: tuple[np.ndarray, np.ndarray] | None = None
        self.last_sensors: list = []
        """The readings, commands and references of the last step (for status messages)."""
        self.last_commands: list[LegCommand] = []
        self.last_references: list = []

    def static_stance_thrusts(self) -> np.ndarray:
        """Thrusts ``(n_legs, 6)`` that carry an equal share of the supported weight per leg."""
        n = self.robot.n_legs
        share = supported_mass_kg(self.robot) * GRAVITY_MPS2 / n
        out = np.empty((n, self.robot.leg.n_actuators))
        sensors = self.world.read()
        for i, leg in enumerate(self.legs.legs):
            ik = leg.kin.inverse(sensors[i].true_pose)
            jac = leg.kin.jacobian(ik)
            # the ground pushes the foot up by `share`; the leg pushes it down with the same force:
            # the actuator wrench on the foot is [0, 0, -share] in the leg frame (leg frames are level)
            out[i] = np.linalg.solve(jac, np.array([0.0, 0.0, -share, 0.0, 0.0, 0.0]))
        return out

    def reset(self, body_pose: np.ndarray, foot_poses_leg: np.ndarray) -> None:
        """Place the robot standing and align host and controllers with it."""
        self.world.reset(0.0, body_pose, foot_poses_leg)
        self.t_s = 0.0
        sensors = self.world.read()
        body, _ = self.world.body_state()
        feet = np.array([foot_world_from_leg(self.robot, i, body, s.true_pose) for i, s in enumerate(sensors)])
        self.host.reset(0.0, body, feet)
        thrusts = self.static_stance_thrusts()
        self.legs.reset(0.0, sensors, thrusts)
        self._thrusts = thrusts
        self._contacts = None
        self._body = None
        self._wheel_key = (("locked",) * self.robot.n_legs, (0.0,) * self.robot.n_legs)

    def step(self) -> list[LegCommand]:
        """One control period: read, plan, control, apply, advance."""
        t = self.t_s
        sensors = self.world.read()
        # contacts and body pose as the last step left them (nothing moved since)
        if self._contacts is None or self._body is None:
            self._contacts, self._loads = (np.asarray(v) for v in self.world.foot_contacts())
            self._body = self.world.body_state()
        contacts = self._contacts
        # the body pose stands for the robot's IMU attitude and odometry (true state), the wheels'
        # ground normal forces for load cells in the wheel hubs
        out = self.host.tick(t, contacts, self._body[0], self._loads)
        refs = out.references
        self._apply_wheels(out.wheel_modes, out.wheel_speeds_radps)
        cmds = self.legs.update(t, refs, sensors)
        self.last_sensors, self.last_commands, self.last_references = sensors, cmds, refs
        thrusts = np.array([c.thrust_n for c in cmds])
        self.world.apply(thrusts)
        self.world.advance()
        self._body = self.world.body_state()
        self._contacts, self._loads = (np.asarray(v) for v in self.world.foot_contacts())
        body, twist = self._body
        tr = self.trace
        tr.t_s.append(t)
        tr.body_pose.append(body)
        tr.body_twist.append(twist)
        tr.body_ref.append(self.host.body_reference(t)[0])
        tr.foot_ref.append(np.array([r.pose for r in refs]))
        tr.foot_act.append(np.array([s.true_pose for s in sensors]))
        tr.thrust_n.append(thrusts)
        tr.step_us.append(np.array([c.solve_time_us for c in cmds]))
        tr.ok.append(np.array([c.ok for c in cmds]))
        tr.status.append([c.status for c in cmds])
        tr.contact.append(self._contacts)
        tr.contact_n.append(np.asarray(self._loads, dtype=float))
        self.t_s = t + self.sample_time_s
        return cmds

    def _apply_wheels(self, modes: tuple[str, ...], speeds: np.ndarray) -> None:
        """Send the host's wheel commands to the world when they change."""
        key = (modes, tuple(float(v) for v in speeds))
        if key == self._wheel_key:
            return
        for i, (mode, speed) in enumerate(zip(modes, speeds, strict=True)):
            self.world.set_wheel_mode(i, mode, float(speed))
        self._wheel_key = key

    def run(self, duration_s: float, progress: bool = False,
            on_tick: Callable[["RobotRun"], None] | None = None, closure_every: int = 20) -> None:
        """Run for ``duration_s`` simulated seconds."""
        n = int(round(duration_s / self.sample_time_s))
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, unit="tick", desc="robot", leave=False, mininterval=0.5)
        t0 = time.perf_counter()
        for k in range(n):
            self.step()
            if k % closure_every == 0:
                self.trace.closure_m.append(float(self.world.closure_error_m()))
            if on_tick is not None:
                on_tick(self)
            if bar is not None and k % 100 == 0:
                bar.update(min(100, n - k))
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
