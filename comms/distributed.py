"""Robot runs spread over processes: one plant node, one host node, leg nodes.

Three-party lockstep per tick k (docs/comms.md)::

    plant --plant_state k (contacts, body pose/twist)--> host --leg_target k--> leg node i
    plant --leg_sensors k (lengths, rates, held thrust)---------------------->  leg node i
    plant <--host_cmd k (wheel modes, speeds, the references)-- host
    plant <--leg_cmd k (thrusts, solver figures)------------------------------- leg node i
    plant: set wheels, apply thrusts, advance

The plant node steps its plant through :func:`robot.tick.run_tick`; the host node runs
:func:`robot.tick.host_step` (under a :class:`robot.supervisor.HostSupervisor`) and every leg node
:func:`robot.tick.leg_step`, the same functions an in-process run calls, on the same numbers, so
a distributed run returns the in-process trace bit for bit.

The node services (:func:`serve_plant`, :func:`serve_host`, :func:`serve_legs`) are what
``naza node plant|host|leg`` run; :func:`run_distributed` starts them as processes
(``python -m naza.node ...``) and stops each by its own handle, even on failure. This module
knows the robot and Zenoh, never the simulator: the plant is given to :func:`serve_plant`
built (``naza.wiring`` builds the PyBullet one).

A run is described by a :class:`RunSpec` (robot, gait, mission, duration, world settings). A
spec travels to the node processes as a pickle file written by the runner itself (local runs),
or each node loads the same scenario by name or path (``--scenario``).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import gc
import json
import logging
import math
import os
import pickle
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comms.checks import check_positive
from comms.keys import Keys
from comms.lockstep import LockstepConfig, LockstepError, LockstepTrace
from comms.processes import NodeProcesses, leg_groups, node_argv
from comms.session import SessionConfig, free_tcp_endpoint, open_session
from gait.config import GaitConfig
from legs.interfaces import LegSensors
from robot.config import RobotConfig
from robot.host_config import HostConfig
from robot.mission import Mission, MissionStep
from robot.start import StandingStart
from robot.tick import RobotPlant
from robot.trace import RobotTrace

log = logging.getLogger(__name__)

PLANT_NODE = "plant"
"""Liveliness name of the plant node."""
HOST_NODE = "host"
"""Liveliness name of the host node."""


class DistributedRunError(RuntimeError):
    """A distributed run failed (a node exited early, timed out, or the plant stopped)."""


# ------------------------------------------------------------------------------------
# what to run
@dataclass(frozen=True)
class RunSpec:
    """A robot scenario: what every node needs to build its part."""

    robot: RobotConfig
    """The robot model."""
    gait: GaitConfig
    """Gait settings of the mission's walk steps."""
    mission: Mission
    """Operator commands (copied for each host)."""
    duration_s: float
    """Simulated time to run (s)."""
    world: Any = None
    """The world's settings (a ``sim.world_config.PyBulletRobotConfig``; defaults when None)."""
    host: HostConfig = field(default_factory=HostConfig)
    """The host's tuning (a scenario's ``[host]`` table)."""
    sensors: Any = None
    """The robot's sensors (a :class:`robot.sensors.SensorConfig`, a scenario's ``[sensors]`` table):
    None or the ``ideal`` profile runs on the true state; otherwise the plant node wraps its plant in
    a :class:`robot.sensing.SensingPlant` and the host acts on what it measures."""
    controller: Any = None
    """Every leg controller's settings (a :class:`robot.controller.RobotControllerConfig`; defaults when
    None). With a thrust delay the MPC predicts over it (``sim.walk.leg_controllers_for``)."""

    def __post_init__(self) -> None:
        check_positive("duration_s", self.duration_s)

    @property
    def sensing(self) -> Any:
        """The sensor config when the robot runs behind its sensors, None on the true state (``ideal``)."""
        return None if self.sensors is None or self.sensors.ideal else self.sensors

    @property
    def sample_time_s(self) -> float:
        """The robot's control period (s), as the leg controllers' settings give it."""
        from robot.controller import RobotControllerConfig

        return float((self.controller or RobotControllerConfig()).leg.sample_time_s)

    def make_host_stage(self, supervisor: Any) -> Any:
        """The host stage a tick calls: the supervisor, or the gait's adaptation to the ground around it.

        :class:`robot.terrain_gait.TerrainAdaptiveHost` around ``supervisor`` when the sensors ask the
        gait to adapt (``adapt_gait``), else ``supervisor`` itself.
        """
        sensing = self.sensing
        if sensing is None or not sensing.adapt_gait:
            return supervisor
        from robot.terrain_gait import TerrainAdaptiveHost

        return TerrainAdaptiveHost(supervisor, self.robot, self.sample_time_s)

    def n_ticks(self, sample_time_s: float) -> int:
        """Ticks of ``duration_s`` at ``sample_time_s`` (as ``RobotRun.run`` counts them)."""
        return int(round(self.duration_s / sample_time_s))

    def make_host(self) -> Any:
        """A fresh :class:`robot.host.HostController` with its own copy of the mission."""
        from robot.host import HostController

        return HostController(self.robot, self.gait, copy.deepcopy(self.mission), config=self.host)


def default_spec(duration_s: float = 1.0, walk_at_s: float = 0.2) -> RunSpec:
    """The default scenario: no payload, stand ``walk_at_s``, then a tripod walk at the paper's stride.

    The speed is the paper's arch: 0.32 m per cycle of a 3 s swing at duty factor 0.5.
    """
    from gait.patterns import speed_for_stride

    speed = speed_for_stride(0.32, 3.0, 0.5)
    mission = Mission([MissionStep(walk_at_s, "walk", {"gait": "tripod", "vx_mps": speed})])
    return RunSpec(RobotConfig(payload_kg=0.0), GaitConfig(), mission, duration_s)


def save_spec(spec: RunSpec, path: Path) -> Path:
    """Write ``spec`` for the node processes of a local run (a pickle: trusted, same machine only)."""
    with open(path, "wb") as fh:
        pickle.dump(spec, fh)
    return path


def load_spec(path: str | Path) -> RunSpec:
    """Read a spec file written by :func:`save_spec` (only ever a file this program wrote).

    Raises:
        ValueError: the file does not hold a RunSpec.
    """
    with open(path, "rb") as fh:
        spec = pickle.load(fh)  # noqa: S301 - the runner's own file in its own temporary directory
    if not isinstance(spec, RunSpec):
        raise ValueError(f"{path} does not hold a RunSpec (got {type(spec).__name__})")
    return spec


def spec_with_duration(spec: RunSpec, duration_s: float | None) -> RunSpec:
    """``spec`` with another duration (s), or unchanged for None."""
    return spec if duration_s is None else dataclasses.replace(spec, duration_s=duration_s)


def _bar(progress: bool, total: int, desc: str) -> Any:
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="tick", desc=desc, mininterval=0.5, file=sys.stderr)


def robot_leg_controller(robot: RobotConfig, leg: int, controller: Any = None) -> Any:
    """Leg ``leg``'s controller built exactly as :class:`robot.controller.RobotLegControllers` builds it.

    ``controller`` is the legs' :class:`robot.controller.RobotControllerConfig` (defaults when None).
    """
    from robot.controller import RobotControllerConfig, RobotLegControllers

    legs = RobotLegControllers(robot, controller or RobotControllerConfig())
    if not 0 <= leg < len(legs.legs):
        raise ValueError(f"leg index {leg} out of range: the robot has {len(legs.legs)} legs")
    return legs.legs[leg]


# ------------------------------------------------------------------------------------
# node services (naza node plant|host|leg)
@dataclass
class PlantResult:
    """What the plant node of a run reports."""

    trace: dict[str, np.ndarray]
    """The run's trace (:meth:`robot.trace.RobotTrace.arrays`, plus ``barrier_s``: wall time of every
    tick's wait for its answers)."""
    stats: dict[str, Any]
    """Counters and timings (JSON-able)."""
    status: list[tuple[str, ...]] = field(default_factory=list)
    """Every tick's per-leg solver status."""


def freeze_startup_objects() -> None:
    """Collect the garbage once, then move every object alive into the collector's permanent generation.

    A node process holds some 130 000 objects once its imports, models and world are built (numpy,
    scipy, numba, PyBullet, the gait); Python's cyclic collector traverses all of them at every
    full collection. The host's allocations while it walks triggered one during a run's lockstep:
    85 ms (and collections of the middle generation up to 5 ms), a tick 20 ms late and resent.
    Frozen (``gc.freeze``), those objects are never traversed again and a collection only sees what
    was made after. What a node computes is unchanged: the collector frees unreachable cycles, it
    does not touch the numbers. Called once per node, just before its lockstep starts; the node's
    ``finally`` undoes it (``gc.unfreeze``), so a node served inside a longer-lived process leaves no
    frozen garbage behind.
    """
    gc.collect()
    gc.freeze()


def serve_plant(conf: SessionConfig, plant: RobotPlant, start: StandingStart, robot: RobotConfig,
                lockstep: LockstepConfig, stop: threading.Event, n_ticks: int, progress: bool = False,
                leg_nodes: Sequence[str] | None = None,
                start_readings: Sequence[LegSensors] | None = None,
                leg_groups: Sequence[Sequence[int]] | None = None) -> PlantResult:
    """Wait for the host and leg nodes, then step ``plant`` in lockstep with them for ``n_ticks``.

    The plant is given already reset (``start`` says where it stands: the host asks for it through
    the plant's info queryable, the legs get its held thrusts with their first readings). Every
    tick's record goes into the trace, which is therefore the full :class:`robot.trace.RobotTrace`.

    Args:
        conf: the plant's session.
        plant: the robot to step (a ``sim.bullet_plant.BulletPlant``, hardware, ...).
        start: where it stands.
        robot: the robot model.
        lockstep: barrier settings (``leg_loss="hold"`` keeps the world stepping when a leg dies).
        stop: set to stop early (SIGTERM).
        n_ticks: ticks to run.
        progress: a tqdm bar on stderr.
        leg_nodes: leg node names (default ``leg<i>``).
        start_readings: every leg's reading the start was computed from, which the leg nodes reset
            their controllers on at tick 0 (the in-process run resets them on it); default
            ``plant.read()``. A plant behind its sensor models (:class:`robot.sensing.SensingPlant`)
            is given its inner plant's reading, as in process.
        leg_groups: the legs of each leg process: one readings message and one commands message per
            group and tick, and the host sends every target in one message (:mod:`comms.leg_group`;
            the host and the leg processes read the grouping from the plant's info). None: per leg.
    """
    from comms.plant_node import PlantNode
    from comms.stage_log import stage_log_from_env

    stages, stage_dir = stage_log_from_env()
    n = n_ticks
    trace = RobotTrace()
    readings = list(plant.read() if start_readings is None else start_readings)
    params = {"initial_body_pose": start.body_pose.tolist(), "initial_foot_world": start.foot_world.tolist(),
              "initial_lengths_m": [np.asarray(r.lengths_m, dtype=float).tolist() for r in readings],
              "initial_rates_mps": [np.asarray(r.rates_mps, dtype=float).tolist() for r in readings],
              "n_ticks": n}
    with open_session(conf) as session:
        node = PlantNode(session, plant, conf.keys, lockstep, hold_thrusts=list(start.stance_thrust_n),
                         leg_nodes=leg_nodes, name=PLANT_NODE, host_node=HOST_NODE, parameters=params,
                         on_record=trace.append, stages=stages, leg_groups=leg_groups)
        try:
            print(f"plant: waiting for {HOST_NODE} and {', '.join(node.leg_nodes)} on {conf.keys.root}",
                  file=sys.stderr, flush=True)
            freeze_startup_objects()
            node.wait_for_legs()
            print(f"plant: running {n} ticks ({n * plant.sample_time_s:.3f} s)", file=sys.stderr, flush=True)
            bar = _bar(progress, n, "distributed")
            lat = np.zeros(n)
            barrier = LockstepTrace.allocate(n, node.n_legs, node.n_actuators)
            t0 = time.perf_counter()
            done = 0
            for k in range(n):
                if stop.is_set() or node.safe_stop is not None:
                    break
                s0 = time.perf_counter()
                if not node.step(barrier):
                    break
                lat[k] = time.perf_counter() - s0
                done += 1
                if bar is not None and k % 100 == 99:
                    bar.update(100)
            wall = time.perf_counter() - t0
            if bar is not None:
                bar.close()
            stats = _plant_stats(node, plant, done, wall, lat[:done], barrier.trimmed())
        finally:
            gc.unfreeze()
            node.close()
            if stage_dir is not None:
                stages.save(stage_dir / f"{PLANT_NODE}.json")
    arrays = trace.arrays()
    arrays["barrier_s"] = barrier.tick_latency_s[:done].copy()
    return PlantResult(arrays, stats, list(trace.status))


def _plant_stats(node: Any, plant: Any, ticks: int, wall_s: float, tick_s: np.ndarray,
                 barrier: LockstepTrace) -> dict[str, Any]:
    sim_s = ticks * plant.sample_time_s
    us = tick_s * 1e6
    wait = barrier.latency_summary_us()
    t0 = node.leg_events[0][0] if node.leg_events else 0.0
    return {
        "timing": node.config.timing, "tick_wait_s": node.config.tick_wait_s,
        "ticks": ticks, "sim_s": sim_s, "wall_s": wall_s, "rtf": sim_s / wall_s if wall_s > 0 else math.nan,
        "tick_median_us": float(np.median(us)) if us.size else math.nan,
        "tick_p99_us": float(np.percentile(us, 99)) if us.size else math.nan,
        "tick_max_us": float(us.max()) if us.size else math.nan,
        "barrier_median_us": wait["median_us"], "barrier_p99_us": wait["p99_us"], "barrier_max_us": wait["max_us"],
        "misses": [st.misses for st in node.stats], "late": [st.late for st in node.stats],
        "resends": [st.resends for st in node.stats], "host_misses": node.host_stats.misses,
        "host_resends": node.host_stats.resends, "rejected": node.rejects.total,
        "resend_events": [[tick, round(after_s, 6)] for tick, after_s in node.resend_events],
        "safe_stop": None if node.safe_stop is None else node.safe_stop.reason,
        "leg_events": [[round(t - t0, 6), leg, what] for t, leg, what in node.leg_events],
        "absent_at_end": sorted(node.absent),
        **_sensing_stats(plant),
    }


def _sensing_stats(plant: Any) -> dict[str, Any]:
    """The estimation errors of a plant behind its sensor models (:class:`robot.sensing.SensingPlant`)."""
    errors = getattr(plant, "estimation_errors", None)
    if errors is None:
        return {}
    return {"sensors": str(plant.config.profile), "estimation": {k: float(v) for k, v in errors().items()}}


def save_plant_result(result: PlantResult, trace_path: str | Path, stats_path: str | Path | None) -> None:
    """Write the trace (``.npz``, with ``status``) and the stats (JSON)."""
    np.savez(trace_path, **result.trace, status=np.asarray(result.status, dtype=str))
    if stats_path is not None:
        Path(stats_path).write_text(json.dumps(result.stats, indent=1, allow_nan=True))


def plant_parameters(session: Any, keys: Keys, timeout_s: float) -> dict[str, Any]:
    """The plant node's parameters (its info queryable: start, timing, leg groups...).

    Raises:
        TimeoutError: the plant did not answer within ``timeout_s`` (s).
    """
    from comms.presence import query_info

    return dict(query_info(session, keys, PLANT_NODE, timeout_s)["parameters"])


def initial_readings(params: Mapping[str, Any]) -> list[LegSensors] | None:
    """Every leg's reading at the start (t = 0; what the leg controllers reset on), from the plant's parameters.

    None when the plant does not give them (a plant node of legs on a bench).
    """
    lengths, rates = params.get("initial_lengths_m"), params.get("initial_rates_mps")
    if lengths is None or rates is None:
        return None
    return [LegSensors(0.0, np.array(lm, dtype=float), np.array(r, dtype=float))
            for lm, r in zip(lengths, rates, strict=True)]


def initial_state_from_plant(session: Any, keys: Keys, timeout_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The plant's initial body pose ``(6,)`` and feet ``(n_legs, 6)`` (world), from its info queryable.

    Raises:
        TimeoutError: the plant did not answer within ``timeout_s`` (s).
        ValueError: its parameters lack the initial state.
    """
    from comms.presence import query_info

    info = query_info(session, keys, PLANT_NODE, timeout_s)
    params = info["parameters"]
    try:
        return np.array(params["initial_body_pose"], dtype=float), np.array(params["initial_foot_world"], dtype=float)
    except KeyError as exc:
        raise ValueError(f"plant node info lacks {exc}; is it a robot plant node?") from None


def serve_host(conf: SessionConfig, spec: RunSpec, stop: threading.Event, start_timeout_s: float = 60.0,
               config: Any = None, udp: Any = None, leg_nodes: Sequence[str] | None = None,
               on_ready: Callable[[Any], None] | None = None) -> dict[str, Any]:
    """Run the host node of ``spec`` until ``stop`` is set or the plant node goes away.

    The host resets standing on the plant's initial state (asked from the plant's info
    queryable, so the host needs no simulator), then goes live once its links to every leg
    node are open.

    Returns:
        The host node's counters.
    """
    from comms.host_node import HostNode, HostNodeConfig
    from comms.presence import LivelinessWatch
    from comms.stage_log import stage_log_from_env

    stages, stage_dir = stage_log_from_env()
    host = spec.make_host()
    with open_session(conf) as session:
        body, feet = initial_state_from_plant(session, conf.keys, start_timeout_s)
        grouped = plant_parameters(session, conf.keys, start_timeout_s).get("leg_groups") is not None
        host.reset(0.0, body, feet)
        node = HostNode(session, host, conf.keys, leg_nodes, config or HostNodeConfig(), name=HOST_NODE, udp=udp,
                        stages=stages, stage=spec.make_host_stage, one_target_message=grouped)
        plant_gone = threading.Event()

        def on_change(name: str, alive: bool) -> None:
            if name == PLANT_NODE and not alive:
                plant_gone.set()

        watch = LivelinessWatch(session, conf.keys, on_change)
        try:
            freeze_startup_objects()
            node.wait_for_links(start_timeout_s)
            print(f"host: live on {conf.keys.plant_state} -> {conf.keys.host_cmd}, leg/<i>/target",
                  file=sys.stderr, flush=True)
            if on_ready is not None:
                on_ready(node)
            while not stop.is_set() and not plant_gone.is_set():
                stop.wait(0.05)
            if plant_gone.is_set():
                print("host: the plant node left; stopping", file=sys.stderr, flush=True)
            figures = getattr(node.stage, "figures", None)     # the gait's adaptation to the ground
            return {"node": node.name, "ticks": node.ticks, "repeats": node.repeats, "stale": node.stale,
                    "errors": node.errors, "mode": host.mode.value, "stops": node.stops, "resumes": node.resumes,
                    "faults": [f.reason for f in node.faults], "rejected": node.rejects.by_problem(),
                    **({} if figures is None else {"touchdowns": figures()})}
        finally:
            gc.unfreeze()
            watch.close()
            node.close()
            if stage_dir is not None:
                stages.save(stage_dir / f"{HOST_NODE}.json")


def serve_legs(conf: SessionConfig, spec: RunSpec, legs: Sequence[int], stop: threading.Event,
               duration_s: float | None = None, status_rate_hz: float = 100.0,
               start_timeout_s: float = 60.0) -> list[dict[str, Any]]:
    """Run one robot leg node per index in ``legs`` (one session) until ``stop`` or ``duration_s``.

    Each node's controller is built as in process (:func:`robot_leg_controller` with the spec's
    controller settings), takes its references per tick from the host (``leg_target``), resets on
    the plant's start reading at tick 0 (:func:`initial_readings_from_plant`; the reading of the
    tick otherwise) and seeds itself with the plant's held thrust when it (re)starts.

    Returns:
        Every node's counters.
    """
    from comms.leg_group import LegGroupNode
    from comms.leg_node import LegNode
    from comms.stage_log import stage_log_from_env

    stages, stage_dir = stage_log_from_env()
    controllers = {i: robot_leg_controller(spec.robot, i, spec.controller) for i in legs}
    with open_session(conf) as session:
        params = plant_parameters(session, conf.keys, start_timeout_s)
        start = initial_readings(params)
        starts = [None if start is None else start[i] for i in legs]
        groups = params.get("leg_groups")
        group: LegGroupNode | None = None
        if groups is not None:
            if list(legs) not in groups:
                raise ValueError(f"the plant groups the legs as {groups}; this process serves legs {list(legs)}, "
                                 "not one of its groups")
            group = LegGroupNode(session, legs, [controllers[i] for i in legs], conf.keys, status_rate_hz,
                                 {"reference_kind": "target"}, stages, starts)
            nodes = group.nodes
        else:
            nodes = [LegNode(session, i, controllers[i], conf.keys, targets=True, seed_from_plant=True,
                             status_rate_hz=status_rate_hz, parameters={"reference_kind": "target"}, stages=stages,
                             start_reading=starts[j])
                     for j, i in enumerate(legs)]
        try:
            freeze_startup_objects()
            names = ", ".join(n.name for n in nodes)
            how = (f"{conf.keys.group_sensors(legs)} + {conf.keys.legs_target} -> group cmd" if group is not None
                   else f"{conf.keys.root}/leg/<i>/sensors + target -> cmd")
            print(f"legs: {names} ready ({how})", file=sys.stderr, flush=True)
            stop.wait(duration_s)
            return [{"node": n.name, "commands": n.commands, "last_tick": n.last_tick, "errors": n.errors,
                     "stale": n.stale, "stale_targets": n.stale_targets, "skipped": n.skipped, "repeats": n.repeats,
                     "seeds": n.seeds, "deadline_misses": n.deadline_misses, "rejected": n.rejects.by_problem()}
                    for n in nodes]
        finally:
            gc.unfreeze()
            if group is not None:
                group.close()
            else:
                for n in nodes:
                    n.close()
            if stage_dir is not None:
                stages.save(stage_dir / f"legs{legs[0]}-{legs[-1]}.json")


@dataclass
class DistributedResult:
    """A distributed run's trace and figures."""

    trace: dict[str, np.ndarray]
    """The run's trace, as the plant recorded it (:class:`PlantResult`)."""
    stats: dict[str, Any]
    """The plant's counters and timings (``rtf``, ``tick_median_us``, ``misses``...), and the host node's
    counters under ``host`` (with ``touchdowns`` where the gait adapts to the ground)."""
    wall_s: float
    """Wall time from starting the processes to the plant's exit (s)."""
    log_dir: Path
    """Where the node logs were (removed with a temporary directory)."""


@contextlib.contextmanager
def _workdir(path: str | Path | None) -> Iterator[Path]:
    if path is not None:
        p = Path(path)
        p.mkdir(parents=True, exist_ok=True)
        yield p
    else:
        with tempfile.TemporaryDirectory(prefix="naza-distributed-") as tmp:
            yield Path(tmp)


def run_distributed(spec: RunSpec, legs_per_process: int = 1, robot: str = "naza", timing: str = "deterministic",
                    deadline_s: float = 0.5, watchdog_s: float = LockstepConfig.watchdog_s, progress: bool = False,
                    timeout_s: float | None = None, workdir: str | Path | None = None,
                    endpoint: str | None = None, secure: str | Path | None = None,
                    stage_log_dir: str | Path | None = None, group_messages: bool = True) -> DistributedResult:
    """Run ``spec`` as separate processes: the plant, the host and the leg nodes, on loopback.

    The plant listens on ``endpoint`` (a free ``tcp/127.0.0.1`` port by default); the host and
    the leg processes connect to it (and to each other by gossip). Scouting is off. Every
    process is stopped by its own handle when the run ends, also on failure.

    Args:
        spec: the scenario.
        legs_per_process: legs per leg process (1: six leg processes).
        robot: robot name of the key space.
        timing: the barrier's timing (:class:`comms.lockstep.LockstepConfig`): ``"deterministic"``
            (every command waited for: the in-process trajectory however loaded the machine) or
            ``"realtime"`` (a wall-clock deadline per tick; late commands are held misses).
        deadline_s: ``timing="realtime"``: the barrier's deadline (s of wall time).
        watchdog_s: ``timing="deterministic"``: wall time without a command after which a node
            counts as hung (s).
        progress: the plant's progress bar on this terminal.
        timeout_s: give up after this wall time (default: generous, from the duration).
        workdir: keep the logs, spec, trace and stats there (default a temporary directory).
        endpoint: the plant's listen endpoint.
        secure: a certificate directory holding ``plant``, ``host`` and one leg certificate per leg
            process (``leg<i>`` / ``legs<a>-<b>``): every link is TLS with mutual authentication
            and the robot's access rules (:mod:`comms.security`); the default endpoint is ``tls/``.
        stage_log_dir: when given, every node process writes its per-tick stage marks there
            (:mod:`comms.stage_log`; ``bench/distributed.py`` splits the barrier with them).
        group_messages: one readings and one commands message per leg process and tick, and one
            targets message (the plant's ``--leg-groups``, :mod:`comms.leg_group`); False: one of each
            per leg (what the bench compares it with).

    Raises:
        ValueError: a timing setting out of range (before any process starts).
        DistributedRunError: a node exited early, the plant failed or timed out (log tails quoted).
    """
    lockstep = LockstepConfig(timing=timing, deadline_s=deadline_s, watchdog_s=watchdog_s)
    wait_flag = (["--deadline", repr(lockstep.deadline_s)] if lockstep.realtime
                 else ["--watchdog", repr(lockstep.watchdog_s)])
    n_legs = spec.robot.n_legs
    groups = leg_groups(n_legs, legs_per_process)
    ep = endpoint or free_tcp_endpoint()
    if secure is not None and endpoint is None:
        ep = "tls/" + ep.partition("/")[2]
    limit = timeout_s if timeout_s is not None else 120.0 + 200.0 * spec.duration_s
    env = None
    if stage_log_dir is not None:
        from comms.stage_log import STAGE_LOG_ENV

        Path(stage_log_dir).mkdir(parents=True, exist_ok=True)
        env = {**os.environ, STAGE_LOG_ENV: str(Path(stage_log_dir).resolve())}
    with _workdir(workdir) as wd:
        spec_path = save_spec(spec, wd / "spec.pkl")
        trace_path, stats_path = wd / "trace.npz", wd / "stats.json"
        t0 = time.perf_counter()
        with NodeProcesses(wd) as procs:
            plant = procs.start("plant", node_argv("plant", ep, robot, spec_path,
                                                   ["--trace", str(trace_path), "--stats", str(stats_path),
                                                    "--timing", lockstep.timing, *wait_flag,
                                                    *(["--leg-groups", ",".join(f"{g[0]}-{g[-1]}" for g in groups)]
                                                      if group_messages else []),
                                                    *(["--progress"] if progress else [])], secure=secure),
                                stderr_to_terminal=progress, env=env)
            host_stats_path = wd / "host_stats.json"
            others = [procs.start("host", node_argv("host", ep, robot, spec_path, ["--stats", str(host_stats_path)],
                                                    secure=secure), env=env)]
            for g in groups:
                name = f"legs{g[0]}-{g[-1]}" if len(g) > 1 else f"leg{g[0]}"
                others.append(procs.start(name, node_argv("leg", ep, robot, spec_path,
                                                          [*map(str, g), "--reference", "target"], secure=secure),
                                          env=env))
            end = time.monotonic() + limit
            while plant.proc.poll() is None:
                # the host leaves with 0 once the plant's token is gone (the plant is saving its trace)
                dead = [n for n in others if n.proc.poll() not in (None, 0)]
                if dead:
                    raise DistributedRunError(f"node {dead[0].name} exited with {dead[0].proc.returncode} during "
                                              f"the run:\n{dead[0].log_tail()}\nplant:\n{plant.log_tail()}")
                if time.monotonic() > end:
                    raise DistributedRunError(f"the plant did not finish within {limit:.0f} s:\n{plant.log_tail()}")
                try:
                    plant.proc.wait(timeout=0.2)
                except subprocess.TimeoutExpired:
                    pass
            wall = time.perf_counter() - t0
            if plant.proc.returncode != 0:
                raise DistributedRunError(f"the plant exited with {plant.proc.returncode}:\n{plant.log_tail()}")
        stats = json.loads(stats_path.read_text())
        if host_stats_path.is_file():   # written as the host leaves (the plant gone, or SIGTERM)
            stats["host"] = json.loads(host_stats_path.read_text())
        with np.load(trace_path) as data:
            trace = {k: data[k] for k in data.files}
        if stats.get("safe_stop"):
            raise DistributedRunError(f"the plant stopped safely: {stats['safe_stop']}")
        return DistributedResult(trace, stats, wall, wd)


__all__ = ["DistributedResult", "DistributedRunError", "LockstepError", "NodeProcesses", "RunSpec",
           "default_spec", "leg_groups", "load_spec", "run_distributed", "save_spec", "serve_host", "serve_legs",
           "serve_plant", "spec_with_duration"]
