"""Standing runs of the whole robot: hold a height and attitude, follow posture commands.

:func:`run_stand` builds the PyBullet robot, stands it on flat ground with every leg under
its own MPC, optionally blends the body to a new posture, and returns the metrics of
:meth:`sim.robot_run.RobotRun.standing_metrics` plus the run itself (trace, CSV writer).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from legs.errors import ConfigError
from legs.interfaces import LegReference
from robot.config import RobotConfig
from sim.robot_run import RobotRun
from sim.summary import write_json
from sim.world_config import DEFAULT_PHYSICS_PROFILE, PyBulletRobotConfig, physics_profile


@dataclass(frozen=True)
class StandCase:
    """A standing run."""

    duration_s: float = 5.0
    """Simulated time (s)."""
    payload_kg: float = 0.0
    """Payload on the body (kg)."""
    raise_m: float = 0.0
    """Posture command: body raised by this much (m; negative lowers)."""
    roll_deg: float = 0.0
    """Posture command: body roll (deg)."""
    pitch_deg: float = 0.0
    """Posture command: body pitch (deg)."""
    move_start_s: float = 0.5
    """When the posture command starts (s)."""
    move_duration_s: float = 1.5
    """How long the posture blend takes (s)."""
    ground_disturbance: bool = True
    """Give each stance MPC the static ground reaction as a measured disturbance (False: none)."""
    frames_dir: str | None = None
    """Write PNG frames of the run here (TinyRenderer, no display needed)."""
    gui: bool = False
    """Open PyBullet's GUI (needs a display)."""
    physics: str = DEFAULT_PHYSICS_PROFILE
    """Physics profile of the world (:data:`sim.world_config.PHYSICS_PROFILES`)."""

    def __post_init__(self) -> None:
        physics_profile(self.physics)
        for name in ("duration_s", "move_duration_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        for name in ("payload_kg", "raise_m", "roll_deg", "pitch_deg", "move_start_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ConfigError(f"{name} must be a finite number, got {v!r}")

    @property
    def has_move(self) -> bool:
        """True when a posture command is part of the run."""
        return any(v != 0.0 for v in (self.raise_m, self.roll_deg, self.pitch_deg))


def build_stand(case: StandCase, robot: RobotConfig | None = None) -> RobotRun:
    """The robot standing, ready to run: world, host, leg controllers, posture command."""
    from sim.pybullet_robot import PyBulletRobot

    robot = robot or RobotConfig(payload_kg=case.payload_kg)
    if case.frames_dir:
        os.makedirs(case.frames_dir, exist_ok=True)
    world = PyBulletRobot(robot, PyBulletRobotConfig().with_physics(case.physics), frames_dir=case.frames_dir,
                          gui=case.gui)
    try:
        run = RobotRun(robot, world)
        start = world.standing_body_pose()
        run.reset(start, world.standing_foot_poses())
        if case.has_move:
            target = start.copy()
            target[2] += case.raise_m
            target[3] = math.radians(case.roll_deg)
            target[4] = math.radians(case.pitch_deg)
            # refuse a posture the legs cannot reach, before anything runs
            for i in range(robot.n_legs):
                foot = run.host.footholds[i]
                from robot.frames import foot_leg_from_world

                run.legs.legs[i].kin.inverse_checked(foot_leg_from_world(robot, i, target, foot))
            run.host.command_posture(case.move_start_s, target, case.move_duration_s)
        if not case.ground_disturbance:
            plain = run.host.references
            run.host.references = lambda t: [LegReference(r.pose, r.pose_rate) for r in plain(t)]  # type: ignore[method-assign]
    except BaseException:
        world.close()
        raise
    return run


def run_stand(case: StandCase, progress: bool = False, out_dir: str | None = None) -> tuple[dict[str, Any], RobotRun]:
    """Run a standing case; write CSV, plot and summary into ``out_dir`` when given."""
    run = build_stand(case)
    try:
        run.run(case.duration_s, progress=progress)
        metrics = run.standing_metrics()
        metrics["payload_kg"] = case.payload_kg
        metrics.update(run.world.config.physics_summary())
        if out_dir:
            os.makedirs(out_dir, exist_ok=True)
            run.write_csv(os.path.join(out_dir, "stand.csv"))
            plot_stand(run, os.path.join(out_dir, "stand.png"))
            write_json(metrics, os.path.join(out_dir, "summary.json"))
        return metrics, run
    finally:
        run.world.close()


def plot_stand(run: RobotRun, path: str) -> str:
    """Body height error, attitude and actuator thrusts of a standing run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = run.trace.arrays()
    t = a["t_s"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(t, (a["body_pose"][:, 2] - a["body_ref"][:, 2]) * 1e3)
    axes[0].set_ylabel("height error (mm)")
    for j, name in ((3, "roll"), (4, "pitch")):
        axes[1].plot(t, np.degrees(a["body_pose"][:, j]), label=f"{name}")
        axes[1].plot(t, np.degrees(a["body_ref"][:, j]), "k--", lw=0.8)
    axes[1].set_ylabel("attitude (deg)")
    axes[1].legend()
    thr = a["thrust_n"]
    for i in range(thr.shape[1]):
        axes[2].plot(t, thr[:, i, :].max(axis=1), lw=0.8, label=f"leg {i} max")
    axes[2].axhline(run.robot.leg.thrust_limit_n, color="r", lw=0.8)
    axes[2].set_ylabel("thrust (N)")
    axes[2].set_xlabel("t (s)")
    axes[2].legend(ncol=3, fontsize=7)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
