"""Walking scenarios in PyBullet: run, measure, and write the run directory as the run goes.

:class:`WalkRun` builds a scenario's world and its in-process run (:class:`sim.robot_run.RobotRun`:
the host with the scenario's gait, ``[host]`` tuning and timeline, six leg controllers), reset
standing, and hands the trace on in chunks of :data:`CHUNK_TICKS` ticks to the figures
(:class:`sim.walk_metrics.WalkMetrics`, which lists every figure) and to the run directory
(:class:`WalkOutputs`). :func:`run_walk` runs it to its end (or a fall, a signal, an exception)
and returns the figures with the run.

The run directory (``--out``), written while the run runs:

- ``walk.csv``: every ``record.csv_every``-th tick (columns: :func:`robot.trace.trace_csv_header`),
  appended and flushed chunk by chunk;
- ``summary.json``: the figures, with ``complete`` (the scenario ran to its end or stopped itself
  on a fall), ``reason`` (``finished``, ``fell``, ``SIGINT``, ``SIGTERM`` or ``error: ...``),
  ``t_reached_s`` and ``duration_planned_s``; written at the start with ``complete`` false and
  ``reason`` ``running`` (what a killed process leaves), and again at the end;
- ``per_leg.csv``, the PNG plots (of the ticks run, from a decimated copy of at most
  :data:`PLOT_ROWS_MAX` rows), and ``scenario.toml`` (a copy of the scenario file run).

An interrupted or failed run writes the same files for the time reached. ``naza walk`` adds the
MCAP log (``naza.record``) as a tick sink (:class:`TickSink`).
"""

from __future__ import annotations

import csv
import math
import os
import shutil
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from robot.host import HostController
from robot.trace import TraceCsvWriter
from sim.robot_run import RobotRun
from sim.run_control import RunFailed, RunInterrupted, SimProgress, StopRequested, StopSignals
from sim.scenario import Scenario
from sim.summary import write_json
from sim.terrain import ground_height_m
from sim.walk_metrics import (  # noqa: F401  (re-exported: the figures' home was this module)
    FALL_SINK_M,
    FALL_TILT_DEG,
    WalkMetrics,
    feet_world_m,
    fell_from_trace,
    trace_metrics,
)

CHUNK_TICKS = 500
"""Ticks handed on at a time (0.25 s of a 0.5 ms control period): the trace in memory never holds more."""
PLOT_ROWS_MAX = 8_000
"""Rows of the decimated copy the plots are drawn from (halved, every other row, when it would grow past):
about 1 kB a row, 8 MB at most; 40 s of a run at 200 rows a second before the first halving."""
FALL_CHECK_EVERY = 20
"""Ticks between two fall checks (the body contact query costs a PyBullet call)."""


class TickSink(Protocol):
    """Something that follows a run tick by tick and is closed when the run ends (an MCAP log)."""

    def on_tick(self, run: RobotRun) -> None:
        """After every tick (``run.last`` is the tick)."""

    def close(self) -> None:
        """The run ended (finished, fell, stopped or failed): flush and close."""


class WalkRun:
    """A scenario ready to run: the world and the closed loop, watched for a fall.

    Args:
        scenario: what to run.
        gui: open PyBullet's GUI (needs a display).
        frames_dir: write PNG frames here (headless TinyRenderer).
        keep_trace: keep the whole trace in ``run.trace`` (for callers that read it after the
            run); False drains it every chunk, so memory stays flat however long the run.
    """

    def __init__(self, scenario: Scenario, gui: bool = False, frames_dir: str | None = None,
                 keep_trace: bool = True) -> None:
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

                self.adapt = TerrainAdaptiveHost(self.run.supervisor, scenario.robot, self.run.sample_time_s,
                                                 scenario.terrain_gait)
                self.run.control = LocalControl(self.adapt, self.run.legs.legs)
        except BaseException:
            self.world.close()
            raise
        self.fell_at_s: float | None = None
        self.keep_trace = keep_trace
        self.metrics = WalkMetrics(scenario, self.run.sample_time_s)
        """The figures so far (fed every chunk)."""
        self.chunk_sinks: list[Callable[[dict[str, np.ndarray]], None]] = []
        """Called with every chunk of the trace after the figures took it (the run directory's CSV)."""
        self._handed = (0, 0)        # ticks and closure samples of a kept trace already handed on

    adapt: Any = None
    """The gait adaptation stage (:class:`robot.terrain_gait.TerrainAdaptiveHost`) when the sensors ask for it."""

    def _check_fall(self, run: RobotRun) -> None:
        rec = run.last
        if rec is None or rec.after is None or rec.out.host is None or rec.tick % FALL_CHECK_EVERY:
            return
        body = rec.after.body_pose
        contact = float(self.world.body_contact_n())
        tilt = math.degrees(max(abs(body[3]), abs(body[4])))
        sink = rec.out.host.body_ref[2] - body[2]
        if self.fell_at_s is None and (contact > 0.0 or tilt > FALL_TILT_DEG or sink > FALL_SINK_M):
            self.fell_at_s = rec.t_s

    def flush(self) -> None:
        """Hand the ticks recorded since the last flush to the figures and the chunk sinks."""
        tr = self.run.trace
        if self.keep_trace:
            chunk = tr.since(*self._handed)
            self._handed = (self._handed[0] + len(chunk["t_s"]), len(tr.closure_m))
        else:
            chunk = tr.drain()
        if len(chunk["t_s"]) == 0 and not np.size(chunk.get("closure_m", ())):
            return
        self.metrics.add(chunk)
        for sink in self.chunk_sinks:
            sink(chunk)

    def execute(self, progress: bool = False, on_tick: Callable[[RobotRun], None] | None = None,
                stop: StopSignals | None = None) -> None:
        """Run the scenario to its end (or until the robot falls, or ``stop`` is requested).

        Raises:
            StopRequested: a signal came (``stop``); the ticks run so far are flushed.
        """
        bar = SimProgress(self.scenario.duration_s, self.scenario.name) if progress else None

        def tick(run: RobotRun) -> None:
            self._check_fall(run)
            if on_tick is not None:
                on_tick(run)
            if run.tick % CHUNK_TICKS == 0:
                self.flush()
            if bar is not None:
                bar.update(run.t_s)
            if self.fell_at_s is not None:
                raise _Fell()
            if stop is not None:
                stop.check()

        try:
            self.run.run(self.scenario.duration_s, on_tick=tick)
        except _Fell:
            pass
        finally:
            if bar is not None:
                bar.close()
            self.flush()

    def result(self) -> dict[str, Any]:
        """The figures of the ticks run (see :mod:`sim.walk_metrics`), with the sensors' where the robot has them."""
        out = self.metrics.result(self.fell_at_s, self.run.wall_s)
        errors = getattr(self.run.plant, "estimation_errors", None)     # a robot behind its sensors (docs/sensors.md)
        if errors is not None:
            out["sensors"] = self.scenario.sensors.profile
            out["estimation"] = errors()
        if self.adapt is not None:
            out["touchdowns"] = self.adapt.figures()
        return out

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
    """The walk's figures (see :mod:`sim.walk_metrics`); the run's whole trace when it kept it."""
    walk.flush()
    return walk.result()


# Output ------------------------------------------------------------------------------
class PlotSeries:
    """A decimated copy of the trace for the plots: every ``every``-th tick, at most ``max_rows`` rows.

    When it would grow past ``max_rows`` it keeps every other row and doubles its stride, so a run
    of any length is plotted from a bounded copy (:data:`PLOT_ROWS_MAX` rows of about 1 kB).
    """

    FIELDS = ("t_s", "body_pose", "body_ref", "foot_ref", "foot_act", "thrust_n")

    def __init__(self, every: int, max_rows: int = PLOT_ROWS_MAX) -> None:
        self.every = every
        self.max_rows = max_rows
        self._ticks = 0
        self._parts: list[dict[str, np.ndarray]] = []
        self._rows = 0

    def add(self, a: dict[str, np.ndarray]) -> None:
        """Take one chunk of the trace."""
        n = len(a["t_s"])
        idx = np.arange(self._ticks, self._ticks + n)
        keep = np.flatnonzero(idx % self.every == 0)
        self._ticks += n
        if keep.size == 0:
            return
        self._parts.append({"tick": idx[keep], **{k: np.asarray(a[k])[keep] for k in self.FIELDS}})
        self._rows += keep.size
        while self._rows > self.max_rows:
            whole = self.arrays()
            self.every *= 2
            keep = np.flatnonzero(whole["tick"] % self.every == 0)
            self._parts = [{k: v[keep] for k, v in whole.items()}]
            self._rows = keep.size

    def arrays(self) -> dict[str, np.ndarray]:
        """The rows kept, as one dict of arrays (``tick``: their run-wide tick index)."""
        if not self._parts:
            return {}
        return {k: np.concatenate([p[k] for p in self._parts]) for k in self._parts[0]}


class WalkOutputs:
    """The run directory of a walk, written as the run goes (the module docstring lists the files).

    Args:
        scenario: the scenario run.
        out_dir: the run directory (created).
    """

    def __init__(self, scenario: Scenario, out_dir: str) -> None:
        self.scenario = scenario
        self.out_dir = out_dir
        os.makedirs(out_dir, exist_ok=True)
        robot = scenario.robot
        every = scenario.record.csv_every
        self.csv = TraceCsvWriter(os.path.join(out_dir, "walk.csv"), robot.n_legs, robot.leg.n_actuators, every)
        self.plots = PlotSeries(every)
        copy_to = os.path.join(out_dir, "scenario.toml")
        # a scenario run from its own run directory (a sweep's case) is already there
        if (scenario.source and os.path.isfile(scenario.source)
                and not (os.path.exists(copy_to) and os.path.samefile(scenario.source, copy_to))):
            shutil.copyfile(scenario.source, copy_to)
        write_summary({"scenario": scenario.name, **self._status(False, "running", 0.0)},
                      os.path.join(out_dir, "summary.json"))

    def _status(self, complete: bool, reason: str, t_s: float) -> dict[str, Any]:
        return {"complete": complete, "reason": reason, "t_reached_s": t_s,
                "duration_planned_s": self.scenario.duration_s, "payload_kg": self.scenario.robot.payload_kg,
                "csv_every": self.scenario.record.csv_every}

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        """Append one chunk of the trace (CSV rows, plot rows)."""
        if len(chunk["t_s"]):
            self.csv.write(chunk)
            self.plots.add(chunk)

    def finish(self, metrics: dict[str, Any] | None, complete: bool, reason: str, t_s: float) -> dict[str, Any]:
        """Close the CSV; write the plots, ``per_leg.csv`` and ``summary.json``; return the summary."""
        self.csv.close()
        summary = {**(metrics or {"scenario": self.scenario.name}), **self._status(complete, reason, t_s)}
        arrays = self.plots.arrays()
        if metrics is not None:
            write_outputs(self.scenario, arrays, summary, self.out_dir, plots=bool(arrays))
        else:
            write_summary(summary, os.path.join(self.out_dir, "summary.json"))
        return summary


def write_walk_csv(walk: WalkRun, path: str) -> str:
    """The CSV of a run that kept its trace (every ``record.csv_every``-th tick)."""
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
             frames_dir: str | None = None, on_tick: Callable[[RobotRun], None] | None = None,
             sinks: Sequence[TickSink] = (), stop: StopSignals | None = None,
             keep_trace: bool = True) -> tuple[dict[str, Any], WalkRun]:
    """Run a scenario, writing the run directory ``out_dir`` as it goes (module docstring).

    Args:
        scenario: what to run.
        out_dir: the run directory (None: write nothing).
        progress: show the progress line (simulated time, RTF, time left) on stderr.
        gui: open PyBullet's GUI.
        frames_dir: write PNG frames here.
        on_tick: called after every tick.
        sinks: followers of every tick, closed when the run ends however it ends.
        stop: stop requests (signals) honoured at tick boundaries.
        keep_trace: keep the whole trace in ``walk.run.trace`` (False: memory stays flat).

    Returns:
        The figures (with ``complete``, ``reason``, ``t_reached_s`` when ``out_dir`` is given) and the run.

    Raises:
        RunInterrupted: a signal (``stop``) or Ctrl-C ended the run; the files are written.
        RunFailed: an exception inside the simulation ended it (its cause); the files are written.
    """
    walk = WalkRun(scenario, gui=gui, frames_dir=frames_dir, keep_trace=keep_trace)
    ended: BaseException | None = None
    try:
        outputs = WalkOutputs(scenario, out_dir) if out_dir else None
        if outputs is not None:
            walk.chunk_sinks.append(outputs.add)

        seen = [-1]

        def tick(run: RobotRun) -> None:
            seen[0] = run.tick
            for sink in sinks:
                sink.on_tick(run)
            if on_tick is not None:
                on_tick(run)

        try:
            walk.execute(progress=progress, on_tick=tick, stop=stop)
            reason = "fell" if walk.fell_at_s is not None else "finished"
        except StopRequested as exc:
            ended, reason = exc, exc.signal_name
        except KeyboardInterrupt as exc:          # no StopSignals, or a second signal
            ended, reason = exc, "SIGINT"
        except Exception as exc:  # noqa: BLE001  (any failure inside the simulation: recorded, then raised)
            ended, reason = exc, f"error: {type(exc).__name__}: {exc}"
        if ended is not None and walk.run.tick > seen[0]:
            # the trace holds a tick the sinks did not see (the run failed between its advance and
            # the tick callbacks): they see it too, so the MCAP and the CSV hold the same ticks
            for sink in sinks:
                sink.on_tick(walk.run)
        walk.flush()
        for sink in sinks:
            sink.close()
        t_s = walk.run.t_s
        metrics = walk.result() if walk.metrics.ticks else None
        if outputs is not None:
            metrics = outputs.finish(metrics, ended is None, reason, t_s)
    finally:
        walk.close()
    if isinstance(ended, (StopRequested, KeyboardInterrupt)):
        raise RunInterrupted(reason, t_s, metrics) from None
    if ended is not None:
        raise RunFailed(reason.removeprefix("error: "), t_s, metrics) from ended
    if metrics is None:
        raise RunFailed("the run recorded no tick", t_s, None)
    return metrics, walk


def write_outputs(scenario: Scenario, arrays: dict[str, np.ndarray], metrics: dict[str, Any],
                  out_dir: str, plots: bool = True) -> None:
    """Plots, ``summary.json`` and ``per_leg.csv`` into ``out_dir``."""
    os.makedirs(out_dir, exist_ok=True)
    if scenario.record.plots and plots:
        plot_walk(scenario, arrays, out_dir)
    write_summary(metrics, os.path.join(out_dir, "summary.json"))
    with open(os.path.join(out_dir, "per_leg.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(metrics["per_leg"][0]))
        w.writeheader()
        w.writerows(metrics["per_leg"])
