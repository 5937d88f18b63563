"""Walking scenarios in PyBullet: run, measure, write CSV, plots and a JSON summary.

:class:`WalkRun` builds a scenario's world and its in-process run (:class:`sim.robot_run.RobotRun`:
the host with the scenario's gait, ``[host]`` tuning and timeline, six leg controllers), reset
standing; :func:`run_walk` runs it to its end (or a fall) and returns the figures with the run.
:func:`trace_metrics` computes every figure from a run's trace alone
(:meth:`robot.trace.RobotTrace.arrays`), so ``naza walk --distributed``, whose plant records the
same complete trace (the host's references in ``host_cmd``, the legs' solver figures in
``leg_cmd``), is measured by the same code. The figures, and the trace fields they read:

- ``distance_m`` (net horizontal displacement of ``body_pose``), ``path_length_m``,
  ``mean_speed_mps`` (path length over time in the steady part of the last motion command:
  after its ramp, the planner's ``twist_ramp_s`` or, on wheels, the speed and curvature ramps
  of the scenario's ``[host]`` table), ``expected_speed_mps`` (the command) and
  ``speed_error_pct``; the same for the yaw rate (``mean_yaw_rate_radps``,
  ``expected_yaw_rate_radps``);
- ``lateral_drift_m`` (offset of ``body_pose`` from ``body_ref`` across the planned heading, at
  the last tick whose ``mode`` is walking or wheel), ``heading_error_deg`` (largest yaw error
  against ``body_ref``);
- ``roll_max_deg``, ``pitch_max_deg`` and their RMS; ``roll_error_deg_max`` and
  ``pitch_error_deg_max`` (against ``body_ref``: what the host intends, which follows the
  ground where the gait adapts to it); ``height_error_mm_max`` (against ``body_ref``);
- ``swing_rms_mm`` / ``stance_rms_mm`` / ``swing_max_mm``: foot position tracking error
  (``foot_ref`` vs ``foot_act``, leg frames) over the ticks where ``stance_w`` is 0 (swing) or 1
  (full-load stance), all legs, plus per leg;
- ``stance_slip_mm_max``: over every full-load stance period of every foot outside wheel mode
  (wheels locked), the largest horizontal travel of the foot in the world (``body_pose`` and
  ``foot_act``) from where the period started;
- ``force_max_n`` (``thrust_n``) against ``force_limit_n``; ``qp_failures`` (leg control steps
  whose ``ok`` is false: a fallback); ``deadline_misses``: leg control steps whose wall time
  ``step_us`` exceeded the control period (0.5 ms; wall time on this machine), of
  ``control_steps``; ``closure_mm_max`` when the run sampled ``closure_m`` (in process);
- behind the robot's sensors (``[sensors]`` not ideal): ``sensors`` (the profile) and
  ``estimation`` (the state estimator's errors against the truth, RMS and max:
  :meth:`robot.estimation.EstimationLog.errors`); with the gait adaptation, ``touchdowns``
  (early, late and missed: :meth:`robot.terrain_gait.TerrainAdaptiveHost.figures`);
- ``fell``: :class:`WalkRun` checks every 20 ticks whether the body box touched the ground,
  roll or pitch passed 30 deg, or the body sank more than 0.2 m below its reference
  (:func:`fell_from_trace`: tilt and sink from a trace alone); ``rtf``: simulated over wall
  time; ``final_mode``.
"""

from __future__ import annotations

import csv
import math
import os
from typing import Any, Callable

import numpy as np

from robot.host import HostController, RobotMode
from sim.robot_run import RobotRun
from sim.scenario import Scenario
from sim.summary import write_json
from sim.terrain import ground_height_m

FALL_TILT_DEG = 30.0
"""Roll or pitch beyond which the robot counts as fallen (deg)."""
FALL_SINK_M = 0.2
"""Body this far below its reference counts as fallen (m)."""


class WalkRun:
    """A scenario ready to run: the world and the closed loop, watched for a fall.

    Args:
        scenario: what to run.
        gui: open PyBullet's GUI (needs a display).
        frames_dir: write PNG frames here (headless TinyRenderer).
    """

    def __init__(self, scenario: Scenario, gui: bool = False, frames_dir: str | None = None) -> None:
        from dataclasses import replace

        from sim.pybullet_robot import PyBulletRobot

        self.scenario = scenario
        world_cfg = replace(scenario.world, gui=gui) if gui else scenario.world
        self.world = PyBulletRobot(scenario.robot, world_cfg, frames_dir=frames_dir)
        try:
            host = HostController(scenario.robot, scenario.gait, scenario.mission(), config=scenario.host)
            self.run = RobotRun(scenario.robot, self.world, controller=leg_controllers_for(scenario.sensors),
                                host=host)
            body = self.world.standing_body_pose()
            body[2] += ground_height_m(scenario.world.terrain, body[0], body[1])    # a start on raised ground
            self.run.reset(body, self.world.standing_foot_poses())
            if not scenario.sensors.ideal:      # the robot's sensors, latencies and cylinders (docs/sensors.md)
                from robot.sensing import SensingPlant

                self.run.plant = SensingPlant(self.run.plant, scenario.robot, scenario.sensors,
                                              self.run.plant.start.stance_thrust_n)
            if scenario.sensors.adapt_gait:     # the host adapts the gait to the ground found (docs/walking.md)
                from robot.terrain_gait import TerrainAdaptiveHost
                from robot.tick import LocalControl

                self.adapt = TerrainAdaptiveHost(self.run.supervisor, scenario.robot, self.run.sample_time_s)
                self.run.control = LocalControl(self.adapt, self.run.legs.legs)
        except BaseException:
            self.world.close()
            raise
        self.fell_at_s: float | None = None

    adapt: Any = None
    """The gait adaptation stage (:class:`robot.terrain_gait.TerrainAdaptiveHost`) when the sensors ask for it."""

    def _record(self, run: RobotRun) -> None:
        tr = run.trace
        body = tr.body_pose[-1]
        if len(tr.t_s) % 20 == 1:
            contact = float(self.world.body_contact_n())
            tilt = math.degrees(max(abs(body[3]), abs(body[4])))
            sink = tr.body_ref[-1][2] - body[2]
            if self.fell_at_s is None and (contact > 0.0 or tilt > FALL_TILT_DEG or sink > FALL_SINK_M):
                self.fell_at_s = tr.t_s[-1]

    def execute(self, progress: bool = False, on_tick: Callable[[RobotRun], None] | None = None) -> None:
        """Run the scenario to its end (or until the robot falls)."""
        def tick(run: RobotRun) -> None:
            self._record(run)
            if on_tick is not None:
                on_tick(run)
            if self.fell_at_s is not None:
                raise _Fell()

        try:
            self.run.run(self.scenario.duration_s, progress=progress, on_tick=tick)
        except _Fell:
            pass

    def close(self) -> None:
        """Release the world."""
        self.world.close()


class _Fell(Exception):
    pass


def leg_controllers_for(sensors: Any) -> Any:
    """The robot's leg controller settings for a sensor config: the MPC predicts over the thrust delay."""
    from dataclasses import replace

    from robot.controller import RobotControllerConfig

    base = RobotControllerConfig()
    ticks = sensors.latency.leg_thrust_ticks
    return base if ticks == 0 else replace(base, leg=replace(base.leg, input_delay_ticks=ticks))


def walk_metrics(walk: WalkRun) -> dict[str, Any]:
    """The walk's figures (see the module docstring)."""
    run = walk.run
    out = trace_metrics(walk.scenario, run.trace.arrays(), walk.fell_at_s, run.wall_s, run.sample_time_s)
    errors = getattr(run.plant, "estimation_errors", None)     # a robot behind its sensors (docs/sensors.md)
    if errors is not None:
        out["sensors"] = walk.scenario.sensors.profile
        out["estimation"] = errors()
    if walk.adapt is not None:
        out["touchdowns"] = walk.adapt.figures()
    return out


def fell_from_trace(arrays: dict[str, np.ndarray]) -> float | None:
    """First time the trace shows a fall by tilt or sink (a body contact is not in a plant trace)."""
    pose, ref = arrays["body_pose"], arrays["body_ref"]
    tilt = np.degrees(np.max(np.abs(pose[:, 3:5]), axis=1))
    bad = np.flatnonzero((tilt > FALL_TILT_DEG) | (ref[:, 2] - pose[:, 2] > FALL_SINK_M))
    return float(arrays["t_s"][bad[0]]) if bad.size else None


def trace_metrics(sc: Scenario, a: dict[str, np.ndarray], fell_at_s: float | None, wall_s: float,
                  dt: float) -> dict[str, Any]:
    """The walk's figures from its trace arrays and host records."""
    t = a["t_s"]
    n = len(t)
    pose, ref = a["body_pose"], a["body_ref"]
    out: dict[str, Any] = {"scenario": sc.name, "duration_s": n * dt, "payload_kg": sc.robot.payload_kg}
    disp = pose[-1, :2] - pose[0, :2]
    out["distance_m"] = float(np.hypot(*disp))
    out["path_length_m"] = _path_length(t, pose)
    # steady window of the last motion command: after its ramp, up to the next command or the end
    steps = sorted((s for s in sc.steps if s.action in ("walk", "twist", "wheel", "stop")), key=lambda s: s.t_s)
    moving = [k for k, s in enumerate(steps) if s.action != "stop"]
    expected = expected_yaw = mean_speed = mean_yaw = math.nan
    if moving:
        k = moving[-1]
        last = steps[k]
        prev = steps[k - 1] if k > 0 and steps[k - 1].action != "stop" else None

        def speed(s: Any) -> float:
            return 0.0 if s is None else math.hypot(s.number("vx_mps"), s.number("vy_mps"))

        def yaw_rate(s: Any) -> float:
            return 0.0 if s is None else s.number("yaw_rate_radps")

        expected, expected_yaw = speed(last), yaw_rate(last)
        if last.action == "wheel":
            def curvature(s: Any) -> float:
                return yaw_rate(s) / speed(s) if s is not None and speed(s) > 0 else 0.0

            dk = abs(curvature(last) - curvature(prev))
            ramp = (abs(expected - speed(prev)) / sc.host.wheel_accel_mps2
                    + (dk / sc.host.curvature_rate_pmps
                       + sc.host.curvature_rate_pmps / sc.host.curvature_accel_pmps2 if dk else 0.0))
        else:
            ramp = sc.gait.planner.twist_ramp_s
        t0, t1 = last.t_s + ramp, (steps[k + 1].t_s if k + 1 < len(steps) else t[-1])
        win = (t >= t0) & (t <= t1)
        if np.count_nonzero(win) > 1 and t1 - t0 > 1.0:
            span = t[win][-1] - t[win][0]
            mean_speed = _path_length(t[win], pose[win]) / span
            mean_yaw = float(np.unwrap(pose[win, 5])[-1] - np.unwrap(pose[win, 5])[0]) / span
    out["mean_speed_mps"] = mean_speed
    out["expected_speed_mps"] = expected
    out["mean_yaw_rate_radps"] = mean_yaw
    out["expected_yaw_rate_radps"] = expected_yaw
    out["speed_error_pct"] = (100.0 * (mean_speed - expected) / expected
                              if expected and math.isfinite(mean_speed) else math.nan)
    # drift across the planned heading, at the last tick the robot was still walking or rolling
    # (once it stands after a stop, the host anchors its reference on the measured body)
    going = [k for k, m in enumerate(a["mode"][:n]) if m in ("walking", "wheel")]
    k_end = going[-1] if going else n - 1
    err = pose[k_end, :2] - ref[k_end, :2]
    yaw_ref = ref[k_end, 5]
    out["lateral_drift_m"] = float(abs(-math.sin(yaw_ref) * err[0] + math.cos(yaw_ref) * err[1]))
    out["lateral_drift_pct"] = (100.0 * out["lateral_drift_m"] / out["distance_m"]
                                if out["distance_m"] > 0.05 else math.nan)
    yaw_err = np.angle(np.exp(1j * (pose[:, 5] - ref[:, 5])))
    out["heading_error_deg"] = float(np.degrees(np.max(np.abs(yaw_err))))
    out["roll_max_deg"] = float(np.degrees(np.max(np.abs(pose[:, 3]))))
    out["pitch_max_deg"] = float(np.degrees(np.max(np.abs(pose[:, 4]))))
    out["roll_error_deg_max"] = float(np.degrees(np.max(np.abs(np.angle(np.exp(1j * (pose[:, 3] - ref[:, 3])))))))
    out["pitch_error_deg_max"] = float(np.degrees(np.max(np.abs(np.angle(np.exp(1j * (pose[:, 4] - ref[:, 4])))))))
    out["roll_rms_deg"] = float(np.degrees(np.sqrt(np.mean(pose[:, 3] ** 2))))
    out["pitch_rms_deg"] = float(np.degrees(np.sqrt(np.mean(pose[:, 4] ** 2))))
    out["height_error_mm_max"] = float(np.max(np.abs(pose[:, 2] - ref[:, 2])) * 1e3)
    # foot tracking
    w = np.asarray(a["stance_w"])[:n]
    foot_err = np.linalg.norm(a["foot_ref"][:n, :, :3] - a["foot_act"][:n, :, :3], axis=2)   # (n, legs)
    swing, stance = w <= 0.0, w >= 1.0

    def rms(mask: np.ndarray) -> float:
        return float(np.sqrt(np.mean(foot_err[mask] ** 2)) * 1e3) if np.any(mask) else math.nan

    out["swing_rms_mm"] = rms(swing)
    out["stance_rms_mm"] = rms(stance)
    out["swing_max_mm"] = float(np.max(foot_err[swing]) * 1e3) if np.any(swing) else math.nan
    out["per_leg"] = [{"leg": i, "swing_rms_mm": rms(swing & (np.arange(w.shape[1]) == i)[None, :]),
                       "stance_rms_mm": rms(stance & (np.arange(w.shape[1]) == i)[None, :]),
                       "force_max_n": float(np.max(np.abs(a["thrust_n"][:, i])))} for i in range(w.shape[1])]
    out["stance_slip_mm_max"], out["stance_periods"] = _stance_slip_mm(feet_world_m(sc.robot, a), a, n)
    out["force_max_n"] = float(np.max(np.abs(a["thrust_n"])))
    out["force_limit_n"] = sc.robot.leg.thrust_limit_n
    if "ok" in a:                   # the legs' own records (NaN step times: commands that never came)
        out["qp_failures"] = int(np.sum(~a["ok"]))
        out["deadline_misses"] = int(np.sum(a["step_us"] > dt * 1e6))
        out["control_steps"] = int(np.sum(np.isfinite(a["step_us"])))
        out["step_us_median"] = float(np.nanmedian(a["step_us"]))
    if "closure_m" in a:
        out["closure_mm_max"] = float(np.max(a["closure_m"]) * 1e3) if a["closure_m"].size else math.nan
    out["fell"] = fell_at_s is not None
    out["fell_at_s"] = fell_at_s
    out["rtf"] = n * dt / wall_s if wall_s > 0 else math.nan
    out["final_mode"] = str(a["mode"][-1]) if len(a["mode"]) else ""
    return out


def _path_length(t: np.ndarray, pose: np.ndarray, every_s: float = 0.5) -> float:
    """Horizontal path length of the body (m), sampled every ``every_s`` (steps and sway averaged out)."""
    if len(t) < 2:
        return 0.0
    idx = np.unique(np.concatenate([np.searchsorted(t, np.arange(t[0], t[-1], every_s)), [len(t) - 1]]))
    return float(np.sum(np.linalg.norm(np.diff(pose[idx, :2], axis=0), axis=1)))


def feet_world_m(robot: Any, a: dict[str, np.ndarray]) -> np.ndarray:
    """World positions ``(ticks, n_legs, 3)`` of the actual feet (actual body pose, measured foot poses).

    ``robot.frames.foot_world_from_leg`` over a whole trace at once:
    p = p_body + R_body (hip_i + R_hip_i p_foot_leg), R = Rz(yaw) Ry(pitch) Rx(roll).
    """
    body, foot = a["body_pose"], a["foot_act"][:, :, :3]
    cr, sr = np.cos(body[:, 3]), np.sin(body[:, 3])
    cp, sp = np.cos(body[:, 4]), np.sin(body[:, 4])
    cy, sy = np.cos(body[:, 5]), np.sin(body[:, 5])
    r_b = np.stack([np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
                    np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
                    np.stack([-sp, cp * sr, cp * cr], axis=-1)], axis=1)          # (ticks, 3, 3)
    r_h = np.array([robot.hip_rotation(i) for i in range(robot.n_legs)])         # (legs, 3, 3)
    in_body = robot.hips_m()[None, :, :] + np.einsum("lij,tlj->tli", r_h, foot)
    return body[:, None, :3] + np.einsum("tij,tlj->tli", r_b, in_body)


def _stance_slip_mm(feet: np.ndarray, a: dict[str, np.ndarray], n: int) -> tuple[float, int]:
    """Largest horizontal contact-point travel within one full-load stance period (mm), and the count."""
    w = np.asarray(a["stance_w"])[:n]
    feet = feet[:n]
    held = np.array([m != RobotMode.WHEEL.value for m in a["mode"][:n]])
    worst, periods = 0.0, 0
    for i in range(w.shape[1]):
        on = (w[:, i] >= 1.0) & held
        # start and end of each run of True
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        for s, e in zip(edges[::2], edges[1::2], strict=True):
            if e - s < 2:
                continue
            travel = np.linalg.norm(feet[s:e, i, :2] - feet[s, i, :2], axis=1)
            worst = max(worst, float(np.max(travel)))
            periods += 1
    return worst * 1e3, periods


# Output ------------------------------------------------------------------------------
def write_walk_csv(walk: WalkRun, path: str) -> str:
    """The run's CSV (every ``record.csv_every``-th tick): body pose/twist, feet, thrusts, MPC."""
    walk.run.write_csv(path, every=walk.scenario.record.csv_every)
    return path


def write_summary(metrics: dict[str, Any], path: str) -> str:
    """The JSON summary (NaN written as null)."""
    return write_json(metrics, path)


def plot_walk(scenario: Scenario, a: dict[str, np.ndarray], out_dir: str) -> list[str]:
    """PNG plots: body path from above, attitude, one leg's foot against its arch, actuator forces."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = a["t_s"]
    pose, ref = a["body_pose"], a["body_ref"]
    paths = []

    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="plan")
    ax.plot(pose[:, 0], pose[:, 1], lw=1.5, label="body")
    feet = feet_world_m(scenario.robot, a)
    for i in range(feet.shape[1]):
        ax.plot(feet[:, i, 0], feet[:, i, 1], lw=0.6, alpha=0.6, label=f"foot {i}")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{scenario.name}: body path from above")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, alpha=0.3)
    paths.append(_save(fig, os.path.join(out_dir, "path.png")))

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, j, name in ((axes[0], 3, "roll"), (axes[1], 4, "pitch")):
        ax.plot(t, np.degrees(pose[:, j]), lw=0.8, label=name)
        ax.plot(t, np.degrees(ref[:, j]), "k--", lw=0.8, label="reference")
        ax.set_ylabel(f"{name} (deg)")
        ax.legend(fontsize=7)
    axes[2].plot(t, (pose[:, 2] - ref[:, 2]) * 1e3, lw=0.8)
    axes[2].set_ylabel("height error (mm)")
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    paths.append(_save(fig, os.path.join(out_dir, "attitude.png")))

    leg = scenario.record.plot_leg
    fr, fa = a["foot_ref"][:, leg, :3], a["foot_act"][:, leg, :3]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8))
    axes[0].plot(fr[:, 0], fr[:, 2], "k--", lw=1, label="reference")
    axes[0].plot(fa[:, 0], fa[:, 2], lw=0.8, label="actual")
    axes[0].set_xlabel("x in leg frame (m)")
    axes[0].set_ylabel("z (m)")
    axes[0].set_title(f"leg {leg}: foot against its arch")
    axes[0].legend(fontsize=7)
    axes[1].plot(t, fr[:, 0], "k--", lw=0.8)
    axes[1].plot(t, fa[:, 0], lw=0.8, label="x")
    axes[1].plot(t, fr[:, 2], "k--", lw=0.8)
    axes[1].plot(t, fa[:, 2], lw=0.8, label="z")
    axes[1].set_ylabel("foot (m)")
    axes[1].legend(fontsize=7)
    axes[2].plot(t, np.linalg.norm(fr - fa, axis=1) * 1e3, lw=0.8)
    axes[2].set_ylabel("tracking error (mm)")
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    paths.append(_save(fig, os.path.join(out_dir, f"foot_leg{leg}.png")))

    fig, ax = plt.subplots(figsize=(8, 4))
    thr = a["thrust_n"]
    for i in range(thr.shape[1]):
        ax.plot(t, np.abs(thr[:, i, :]).max(axis=1), lw=0.7, label=f"leg {i}")
    ax.axhline(scenario.robot.leg.thrust_limit_n, color="r", lw=1, label="limit")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("largest |thrust| (N)")
    ax.legend(fontsize=7, ncol=4)
    ax.grid(True, alpha=0.3)
    paths.append(_save(fig, os.path.join(out_dir, "forces.png")))
    return paths


def _save(fig: Any, path: str) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_walk(scenario: Scenario, out_dir: str | None = None, progress: bool = False, gui: bool = False,
             frames_dir: str | None = None,
             on_tick: Callable[[RobotRun], None] | None = None) -> tuple[dict[str, Any], WalkRun]:
    """Run a scenario; write ``walk.csv``, the plots and ``summary.json`` into ``out_dir``."""
    walk = WalkRun(scenario, gui=gui, frames_dir=frames_dir)
    try:
        walk.execute(progress=progress, on_tick=on_tick)
        metrics = walk_metrics(walk)
        if out_dir:
            os.makedirs(out_dir, exist_ok=True)
            write_walk_csv(walk, os.path.join(out_dir, "walk.csv"))
            write_outputs(scenario, walk.run.trace.arrays(), metrics, out_dir)
        return metrics, walk
    finally:
        walk.close()


def write_outputs(scenario: Scenario, arrays: dict[str, np.ndarray], metrics: dict[str, Any],
                  out_dir: str) -> None:
    """Plots, ``summary.json`` and ``per_leg.csv`` into ``out_dir``."""
    os.makedirs(out_dir, exist_ok=True)
    if scenario.record.plots:
        plot_walk(scenario, arrays, out_dir)
    write_summary(metrics, os.path.join(out_dir, "summary.json"))
    with open(os.path.join(out_dir, "per_leg.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(metrics["per_leg"][0]))
        w.writeheader()
        w.writerows(metrics["per_leg"])
