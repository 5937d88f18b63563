"""The deterministic plant/leg barrier: one plant node, one leg node per leg, in lockstep.

The robot's slave CPUs each run one leg controller; the simulation plays the robot. Per tick k
the :class:`PlantNode`

1. reads every leg's encoders (``plant.read()``) and publishes them with the tick number on
   ``naza/<robot>/leg/<i>/sensors``;
2. waits, up to ``deadline_s`` of wall time, for every leg's command *for tick k* on
   ``naza/<robot>/leg/<i>/cmd`` (resending the readings every ``resend_s`` to the legs that
   have not answered: a leg node answers a repeated tick with the command it already sent);
3. applies the commands (a missing one: the leg's last safe thrust is held and the miss is
   counted; ``max_consecutive_misses`` in a row triggers the safe stop) and advances the
   plant by one sample.

A :class:`LegNode` answers each sensors message with the command its controller computes
from it (same tick number). Because the plant applies a command only for the tick it was
computed for, and JSON round-trips floats exactly, a distributed run steps through the same
states as :func:`run_in_process`, which runs the same arithmetic in one loop.

A leg node whose liveliness token disappears (its process died, its session closed) stops
the plant at once through the safe-stop callback. Nothing here sleeps: waits are on
conditions with deadlines.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import zenoh

from comms.keys import Keys, validate_leg_index, validate_name
from comms.presence import LivelinessWatch, NodePresence
from comms.rate import RateLimiter
from comms.schema import RejectCounter, encode
from comms.session import decoding_callback
from comms.status import leg_status_message
from legs.interfaces import LegPlant, LegReference, LegSensors
from robot.tick import (ControlOutput, HostStep, LocalControl, PlantState, RobotPlant, TickRecord, WheelCommand,
                        leg_step, run_tick)

log = logging.getLogger(__name__)

JSON = zenoh.Encoding.APPLICATION_JSON

ReferenceFn = Callable[[float, int], LegReference]
"""``reference_fn(t_s, leg_index) -> LegReference``: the desired motion of a leg at plant time t_s."""


class LockstepError(RuntimeError):
    """The lockstep cannot go on (legs missing at start, stepping after a safe stop, ...)."""


# ------------------------------------------------------------------------------------
# contracts
class CommandLike(Protocol):
    """What a leg node needs of a controller's output (:class:`legs.interfaces.LegCommand` fits)."""

    thrust_n: np.ndarray
    """Actuator thrusts ``(n_actuators,)`` (N)."""


class ControllerLike(Protocol):
    """A leg controller (:class:`legs.controller.LegController` fits)."""

    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> Any:
        """One control cycle at plant time ``t_s``; returns a :class:`CommandLike`."""
        ...


class LegPlantsRobot:
    """A :class:`RobotPlant` made of independent single-leg plants (e.g. ``NumpyLegPlant``).

    Args:
        plants: one :class:`legs.interfaces.LegPlant` per leg, all with the same sample time.
        poses: initial platform pose ``(6,)`` of each leg (each plant is reset to it at t_s = 0).

    Raises:
        ValueError: no plants, mismatched sample times or pose count.
    """

    def __init__(self, plants: Sequence[LegPlant], poses: Sequence[np.ndarray]) -> None:
        if not plants:
            raise ValueError("LegPlantsRobot needs at least one leg plant")
        if len(poses) != len(plants):
            raise ValueError(f"got {len(poses)} initial poses for {len(plants)} leg plants")
        times = {float(p.sample_time_s) for p in plants}
        if len(times) != 1:
            raise ValueError(f"leg plants disagree on sample_time_s: {sorted(times)}")
        self.plants = list(plants)
        self.n_legs = len(self.plants)
        self.sample_time_s = times.pop()
        self._sensors = [p.reset(0.0, np.asarray(pose, dtype=float))
                         for p, pose in zip(self.plants, poses, strict=True)]
        self._thrusts: list[np.ndarray] | None = None

    def read(self) -> list[LegSensors]:
        """Last reading of every leg."""
        return list(self._sensors)

    def state(self) -> None:
        """Legs on a bench have no body."""
        return None

    def set_wheels(self, wheels: WheelCommand) -> None:
        """Legs on a bench have no wheels to command.

        Raises:
            LockstepError: always (a host drives only a robot with a body).
        """
        raise LockstepError("LegPlantsRobot has no wheels (a host needs a robot plant with a body)")

    def apply(self, thrusts: Sequence[np.ndarray]) -> None:
        """Store the thrusts ``(n_legs, n_actuators)`` (N) for the next :meth:`advance`."""
        if len(thrusts) != self.n_legs:
            raise ValueError(f"apply() got thrusts for {len(thrusts)} legs, the robot has {self.n_legs}")
        self._thrusts = [np.array(t, dtype=float) for t in thrusts]

    def advance(self) -> None:
        """Step every leg plant one sample with its stored thrusts."""
        if self._thrusts is None:
            raise LockstepError("advance() called before apply()")
        self._sensors = [p.step(t) for p, t in zip(self.plants, self._thrusts, strict=True)]


# ------------------------------------------------------------------------------------
# messages <-> objects
def sensors_message(tick: int, sensors: LegSensors, hold_thrust_n: np.ndarray) -> dict[str, Any]:
    """The ``leg_sensors`` fields of one reading (ground truth is not sent) and the leg's held thrust (N)."""
    return {"t_s": float(sensors.t_s), "tick": tick, "lengths_m": sensors.lengths_m, "rates_mps": sensors.rates_mps,
            "hold_thrust_n": hold_thrust_n}


def sensors_from_message(msg: Mapping[str, Any]) -> LegSensors:
    """A :class:`LegSensors` (no ground truth) from ``leg_sensors`` fields."""
    return LegSensors(msg["t_s"], np.array(msg["lengths_m"], dtype=float), np.array(msg["rates_mps"], dtype=float))


def wire_sensors(sensors: LegSensors) -> LegSensors:
    """What a leg node receives of a reading: t_s, lengths and rates, ground truth dropped."""
    return LegSensors(float(sensors.t_s), np.array(sensors.lengths_m, dtype=float),
                      np.array(sensors.rates_mps, dtype=float))


def reference_message(t_s: float, reference: LegReference) -> dict[str, Any]:
    """The ``leg_ref`` fields of a reference valid from ``t_s`` (s)."""
    return {"t_s": float(t_s), "pose": reference.pose, "pose_rate": reference.pose_rate,
            "leg_velocity_mps": reference.leg_velocity_mps}


def target_message(tick: int, t_s: float, reference: LegReference) -> dict[str, Any]:
    """The ``leg_target`` fields of the reference of tick ``tick`` at plant time ``t_s`` (s)."""
    return {"t_s": float(t_s), "tick": tick, "pose": reference.pose, "pose_rate": reference.pose_rate,
            "leg_velocity_mps": reference.leg_velocity_mps, "external_wrench_n": reference.external_wrench_n}


def host_cmd_message(tick: int, t_s: float, step: HostStep) -> dict[str, Any]:
    """The ``host_cmd`` fields of the host's decisions for tick ``tick`` at plant time ``t_s`` (s)."""
    return {"t_s": float(t_s), "tick": tick, "wheel_modes": list(step.wheels.modes),
            "wheel_speeds_radps": list(step.wheels.speeds_radps), "mode": step.mode, "body_ref": step.body_ref,
            "foot_ref": np.concatenate([r.pose for r in step.targets]), "stance_w": step.stance_w}


def host_step_from_message(msg: Mapping[str, Any], n_legs: int) -> HostStep:
    """A :class:`robot.tick.HostStep` from ``host_cmd`` fields (targets carry the poses only).

    Raises:
        ValueError: the per-leg arrays do not hold ``n_legs`` legs.
    """
    modes, speeds, stance = msg["wheel_modes"], msg["wheel_speeds_radps"], msg["stance_w"]
    foot = np.array(msg["foot_ref"], dtype=float)
    if len(modes) != n_legs or len(speeds) != n_legs or len(stance) != n_legs or foot.size != 6 * n_legs:
        raise ValueError(f"host command for {len(modes)} wheels, {len(stance)} stance weights and "
                         f"{foot.size // 6} feet; the robot has {n_legs} legs")
    foot = foot.reshape(n_legs, 6)
    return HostStep(tuple(LegReference(foot[i]) for i in range(n_legs)),
                    WheelCommand(tuple(modes), tuple(float(v) for v in speeds)), str(msg["mode"]),
                    np.array(msg["body_ref"], dtype=float), np.array(stance, dtype=float))


def hold_host_step(n_legs: int) -> HostStep:
    """What the plant records before the host's first command: wheels as reset, references unknown (NaN)."""
    return HostStep(tuple(LegReference(np.full(6, math.nan)) for _ in range(n_legs)),
                    WheelCommand(("locked",) * n_legs, (0.0,) * n_legs), "unknown", np.full(6, math.nan),
                    np.full(n_legs, math.nan))


def leg_cmd_message(tick: int, t_s: float, cmd: Any) -> dict[str, Any]:
    """The ``leg_cmd`` fields of a leg's command (a :class:`legs.interfaces.LegCommand`) for tick ``tick``."""
    return {"t_s": float(t_s), "tick": tick, "thrust_n": np.asarray(cmd.thrust_n, dtype=float),
            "solve_us": max(0.0, float(getattr(cmd, "solve_time_us", 0.0))), "ok": bool(getattr(cmd, "ok", True)),
            "status": str(getattr(cmd, "status", ""))[:128]}


def target_from_message(msg: Mapping[str, Any]) -> LegReference:
    """A :class:`LegReference` (external wrench included) from ``leg_target`` fields."""
    vel = msg["leg_velocity_mps"]
    wrench = msg["external_wrench_n"]
    return LegReference(np.array(msg["pose"], dtype=float), np.array(msg["pose_rate"], dtype=float),
                        None if vel is None else np.array(vel, dtype=float),
                        None if wrench is None else np.array(wrench, dtype=float))


def reference_from_message(msg: Mapping[str, Any]) -> LegReference:
    """A :class:`LegReference` from ``leg_ref`` fields."""
    vel = msg["leg_velocity_mps"]
    return LegReference(np.array(msg["pose"], dtype=float), np.array(msg["pose_rate"], dtype=float),
                        None if vel is None else np.array(vel, dtype=float))


# ------------------------------------------------------------------------------------
# traces
@dataclass
class LockstepTrace:
    """What the plant saw and applied, tick by tick (rows are ticks).

    Attributes:
        t_s: plant time of each tick's reading ``(n_ticks,)`` (s).
        lengths_m: readings ``(n_ticks, n_legs, n_actuators)`` (m).
        rates_mps: readings ``(n_ticks, n_legs, n_actuators)`` (m/s).
        thrust_n: thrusts applied ``(n_ticks, n_legs, n_actuators)`` (N).
        missed: True where a leg's command was missing and its last thrust held ``(n_ticks, n_legs)``.
        tick_latency_s: wall time from sending the readings to having every command ``(n_ticks,)`` (s).
        n_ticks: ticks recorded (rows beyond are unused).
    """

    t_s: np.ndarray
    lengths_m: np.ndarray
    rates_mps: np.ndarray
    thrust_n: np.ndarray
    missed: np.ndarray
    tick_latency_s: np.ndarray
    n_ticks: int = 0

    @classmethod
    def allocate(cls, n_ticks: int, n_legs: int, n_actuators: int) -> LockstepTrace:
        """Preallocated buffers for ``n_ticks`` ticks."""
        shape = (n_ticks, n_legs, n_actuators)
        return cls(np.zeros(n_ticks), np.zeros(shape), np.zeros(shape), np.zeros(shape),
                   np.zeros((n_ticks, n_legs), dtype=bool), np.zeros(n_ticks))

    def record(self, t_s: float, sensors: Sequence[LegSensors], thrusts: Sequence[np.ndarray],
               missed: Sequence[bool], latency_s: float) -> None:
        """Write the next row."""
        k = self.n_ticks
        self.t_s[k] = t_s
        for i, s in enumerate(sensors):
            self.lengths_m[k, i] = s.lengths_m
            self.rates_mps[k, i] = s.rates_mps
            self.thrust_n[k, i] = thrusts[i]
        self.missed[k] = missed
        self.tick_latency_s[k] = latency_s
        self.n_ticks = k + 1

    def trimmed(self) -> LockstepTrace:
        """A copy holding only the recorded rows."""
        n = self.n_ticks
        return LockstepTrace(self.t_s[:n].copy(), self.lengths_m[:n].copy(), self.rates_mps[:n].copy(),
                             self.thrust_n[:n].copy(), self.missed[:n].copy(), self.tick_latency_s[:n].copy(), n)

    def latency_summary_us(self) -> dict[str, float]:
        """Median, p99 and max tick latency (microseconds)."""
        lat = self.tick_latency_s[: self.n_ticks] * 1e6
        if lat.size == 0:
            return {"median_us": math.nan, "p99_us": math.nan, "max_us": math.nan}
        return {"median_us": float(np.median(lat)), "p99_us": float(np.percentile(lat, 99)),
                "max_us": float(lat.max())}


def max_abs_difference(a: LockstepTrace, b: LockstepTrace) -> float:
    """Largest absolute difference of times, readings and thrusts between two traces.

    Raises:
        ValueError: the traces hold different numbers of ticks or legs.
    """
    if a.n_ticks != b.n_ticks or a.lengths_m.shape[1:] != b.lengths_m.shape[1:]:
        raise ValueError(f"traces differ in size: {a.n_ticks} ticks x {a.lengths_m.shape[1:]} vs "
                         f"{b.n_ticks} ticks x {b.lengths_m.shape[1:]}")
    n = a.n_ticks
    if n == 0:
        return 0.0
    return float(max(np.max(np.abs(a.t_s[:n] - b.t_s[:n])), np.max(np.abs(a.lengths_m[:n] - b.lengths_m[:n])),
                     np.max(np.abs(a.rates_mps[:n] - b.rates_mps[:n])),
                     np.max(np.abs(a.thrust_n[:n] - b.thrust_n[:n]))))


# ------------------------------------------------------------------------------------
# plant side
@dataclass(frozen=True)
class LockstepConfig:
    """Timing and safety of the plant node."""

    deadline_s: float = 0.1
    """Wall time the plant waits for every leg's command per tick (s). On the robot this is the
    0.5 ms period; in simulation it only bounds how long a dead leg can stall a tick."""
    max_consecutive_misses: int = 3
    """Missed commands in a row of one leg that trigger the safe stop."""
    start_timeout_s: float = 10.0
    """How long :meth:`PlantNode.wait_for_legs` waits for every leg node (s)."""
    thrust_limit_n: float | None = None
    """When set, a command with |thrust| above it is rejected (counted) and treated as missing (N)."""
    watch_liveliness: bool = True
    """Stop safely as soon as a leg node's liveliness token disappears."""
    health_rate_hz: float = 10.0
    """Largest rate of "degraded" health messages (Hz of plant time)."""
    resend_s: float | None = 0.02
    """Wall time after which a tick's readings are sent again to the legs whose command is
    still missing, and again after as long, until the deadline (s); None: never. Zenoh can drop
    the first messages on a link that was just opened (seen with zenoh 1.10 on loopback, even
    once the publisher matches); leg nodes answer a repeated tick with the command they already
    computed, so resending never changes the trajectory."""

    leg_loss: str = "stop"
    """What a lost leg (liveliness withdrawn, or ``max_consecutive_misses`` in a row) does:
    ``stop`` the plant (safe stop), or ``hold``: take the leg out of the barrier, hold its last
    thrust, report it (``plant_state.fault``, health, ``on_leg_lost``) and go on with the other
    legs; the leg rejoins when its node is alive and subscribed again (or answers in time)."""

    def __post_init__(self) -> None:
        if self.leg_loss not in ("stop", "hold"):
            raise ValueError(f"leg_loss must be 'stop' or 'hold', got {self.leg_loss!r}")
        for name in ("deadline_s", "start_timeout_s", "health_rate_hz"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        v = self.max_consecutive_misses
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ValueError(f"max_consecutive_misses must be an integer >= 1, got {v!r}")
        if self.thrust_limit_n is not None and not (
            isinstance(self.thrust_limit_n, (int, float)) and math.isfinite(self.thrust_limit_n)
            and self.thrust_limit_n > 0
        ):
            raise ValueError(f"thrust_limit_n must be None or a finite number > 0, got {self.thrust_limit_n!r}")
        if self.resend_s is not None and not (
            isinstance(self.resend_s, (int, float)) and math.isfinite(self.resend_s) and self.resend_s > 0
        ):
            raise ValueError(f"resend_s must be None or a finite number > 0, got {self.resend_s!r}")


@dataclass(frozen=True)
class SafeStop:
    """Why and when the plant node stopped."""

    reason: str
    """Human-readable reason, naming the leg."""
    leg: int | None
    """Leg that caused it (None: not leg-specific)."""
    tick: int
    """Tick being processed when it happened."""
    detected_s: float
    """``time.perf_counter()`` when it was detected (s), to measure detection latency."""


@dataclass
class LegLinkStats:
    """Per-leg counters of the plant node."""

    misses: int = 0
    """Ticks whose command did not arrive by the deadline (last thrust held)."""
    consecutive_misses: int = 0
    """Current run of misses."""
    late: int = 0
    """Ticks whose command arrived after the tick was over (discarded; counted once per tick)."""
    duplicates: int = 0
    """Repeated commands for a tick already answered (discarded; a leg node repeats its command
    when the readings are resent)."""
    resends: int = 0
    """Readings sent again because the command was slow to come (see ``LockstepConfig.resend_s``)."""
    rejected: int = 0
    """Commands for a future tick or over the thrust limit (discarded)."""
    miss_ticks: list[int] = field(default_factory=list)
    """Ticks of the first misses (at most 100 kept)."""


@dataclass(frozen=True)
class LegAnswer:
    """A leg node's command for one tick as the plant received it."""

    thrust_n: np.ndarray
    """Actuator thrusts ``(n_actuators,)`` (N)."""
    solve_us: float
    """Wall time of the leg's control step (us)."""
    ok: bool
    """The step needed no fallback."""
    status: str
    """The velocity loop's status text."""


class _Stopped(Exception):
    """The plant stopped safely during a tick."""


class _BarrierControl:
    """The plant node as the tick's :class:`robot.tick.Control`: the answers come over the network."""

    def __init__(self, node: PlantNode) -> None:
        self.step = node._exchange


class PlantNode:
    """Steps a :class:`RobotPlant` in lockstep with one remote leg node per leg (and a host node).

    Without a host node the leg nodes take their references from a function or a topic. With
    ``host_node`` set (robot runs), the plant must have a body (``plant.state()``): every tick it
    also publishes ``plant_state`` (contacts, body pose and twist) to the host node, and waits
    for the host's ``host_cmd`` of the same tick (wheel commands) as well as every leg's
    command; the host answers each leg directly with its ``leg_target`` of the tick.

    Args:
        session: the plant node's own session.
        plant: the robot to step.
        keys: key builder of the robot (default robot ``naza``).
        config: timing and safety.
        on_safe_stop: called once with a :class:`SafeStop` (from the stepping thread or a
            Zenoh thread) when the plant stops: a leg node disappears or misses too many ticks
            in a row (``leg_loss="stop"``), or the host node does.
        hold_thrusts: thrust ``(n_actuators,)`` to hold for each leg before its first command
            arrives (N); default zeros. Sent with every reading (``hold_thrust_n``).
        leg_nodes: liveliness names of the leg nodes, index = leg; default ``leg0``, ``leg1``...
        name: this node's name.
        host_node: liveliness name of the host node (robot runs), or None.
        on_leg_lost: called as ``on_leg_lost(leg, reason)`` when ``leg_loss="hold"`` drops a
            leg from the barrier (from the stepping thread or a Zenoh thread).
        parameters: extra parameters for the info queryable (JSON-able).
        on_record: called with every completed tick's record (readings, the host's decisions as the
            plant received them, commands, misses): a robot run's trace is complete at the plant.

    Raises:
        ValueError: mismatched hold_thrusts or leg_nodes.
        TypeError: ``host_node`` given and the plant has no body.
    """

    def __init__(
        self,
        session: zenoh.Session,
        plant: RobotPlant,
        keys: Keys | None = None,
        config: LockstepConfig = LockstepConfig(),
        on_safe_stop: Callable[[SafeStop], None] | None = None,
        hold_thrusts: Sequence[np.ndarray] | None = None,
        leg_nodes: Sequence[str] | None = None,
        name: str = "plant",
        host_node: str | None = None,
        on_leg_lost: Callable[[int, str], None] | None = None,
        parameters: Mapping[str, Any] | None = None,
        on_record: Callable[[TickRecord], None] | None = None,
    ) -> None:
        keys = keys or Keys()
        self.plant = plant
        self.keys = keys
        self.config = config
        self.n_legs = int(plant.n_legs)
        first = plant.read()
        if len(first) != self.n_legs:
            raise ValueError(f"plant.read() returned {len(first)} legs, plant.n_legs is {self.n_legs}")
        self.n_actuators = int(np.asarray(first[0].lengths_m).size)
        if hold_thrusts is None:
            self._last = [np.zeros(self.n_actuators) for _ in range(self.n_legs)]
        else:
            if len(hold_thrusts) != self.n_legs:
                raise ValueError(f"hold_thrusts has {len(hold_thrusts)} entries for {self.n_legs} legs")
            self._last = [np.array(t, dtype=float) for t in hold_thrusts]
        names = list(leg_nodes) if leg_nodes is not None else [f"leg{i}" for i in range(self.n_legs)]
        if len(names) != self.n_legs:
            raise ValueError(f"leg_nodes has {len(names)} names for {self.n_legs} legs")
        self.leg_nodes = [validate_name(n, "node name") for n in names]
        self._leg_of_node = {n: i for i, n in enumerate(self.leg_nodes)}
        self.host_node = None if host_node is None else validate_name(host_node, "node name")
        if self.host_node is not None and plant.state() is None:
            raise TypeError(f"a plant node with a host node needs a plant with a body (state() not None); "
                            f"got {type(plant).__name__}")
        self._on_safe_stop = on_safe_stop
        self._on_leg_lost = on_leg_lost
        self.rejects = RejectCounter()
        self.stats = [LegLinkStats() for _ in range(self.n_legs)]
        self.host_stats = LegLinkStats()
        """Counters of the host node's commands (misses: ticks whose host_cmd did not come in time)."""
        self.tick = 0
        """Number of the next tick."""
        self.safe_stop: SafeStop | None = None
        """Set once the plant stopped safely."""
        self.absent: dict[int, str] = {}
        """Legs dropped from the barrier (``leg_loss="hold"``): leg -> why ("lost" or "misses")."""
        self.leg_events: list[tuple[float, int, str]] = []
        """(``time.perf_counter()``, leg, "lost: ..." / "misses: ..." / "rejoined") of every change."""
        self.fault = ""
        """The last fault the plant reported to the host (repeated misses); empty when none."""
        self._cond = threading.Condition()
        self._pending: int | None = None
        self._cmds: list[LegAnswer | None] = [None] * self.n_legs
        self._n_in = 0
        self._answered = [-1] * self.n_legs  # last tick each leg answered in time
        self._late_tick = [-1] * self.n_legs  # last tick each leg answered too late
        self._answering = [True] * self.n_legs
        self._readmit: set[int] = set()
        self._host_cmd: HostStep | None = None
        self._host_last: HostStep | None = None
        self._no_host = hold_host_step(self.n_legs)
        self._control = _BarrierControl(self)
        self._latency = 0.0
        self.on_record = on_record
        """Called with every completed tick's :class:`robot.tick.TickRecord` (from the stepping thread)."""
        self._host_answered = -1
        self._armed = False
        self._closed = False
        self._health_limiter = RateLimiter(config.health_rate_hz)
        self._sensor_pubs = [
            session.declare_publisher(keys.leg_sensors(i), encoding=JSON, priority=zenoh.Priority.REAL_TIME,
                                      express=True)
            for i in range(self.n_legs)
        ]
        self._t_s = float(first[0].t_s)
        self._matching = [pub.declare_matching_listener(self._on_matching) for pub in self._sensor_pubs]
        self._cmd_subs = [
            session.declare_subscriber(keys.leg_cmd(i),
                                       decoding_callback("leg_cmd", self._cmd_handler(i), self.rejects))
            for i in range(self.n_legs)
        ]
        self._state_pub: zenoh.Publisher | None = None
        if self.host_node is not None:
            self._state_pub = session.declare_publisher(keys.plant_state, encoding=JSON,
                                                        priority=zenoh.Priority.REAL_TIME, express=True)
            self._matching.append(self._state_pub.declare_matching_listener(self._on_matching))
            self._cmd_subs.append(session.declare_subscriber(
                keys.host_cmd, decoding_callback("host_cmd", self._on_host_cmd, self.rejects)))
        self.presence = NodePresence(session, keys, name, {
            "role": "plant", "n_legs": self.n_legs, "n_actuators": self.n_actuators,
            "sample_time_s": float(plant.sample_time_s), "deadline_s": config.deadline_s,
            "max_consecutive_misses": config.max_consecutive_misses, "leg_nodes": self.leg_nodes,
            "host_node": self.host_node, "leg_loss": config.leg_loss, **(parameters or {}),
        })
        self.watch = LivelinessWatch(session, keys, self._on_liveliness)
        waiting = [*self.leg_nodes, *([self.host_node] if self.host_node else [])]
        self.presence.publish_health(0.0, "starting", f"waiting for {', '.join(waiting)}")

    # callbacks ------------------------------------------------------------------------
    def _cmd_handler(self, leg: int) -> Callable[[str, dict[str, Any]], None]:
        limit = self.config.thrust_limit_n

        def handle(key: str, msg: dict[str, Any]) -> None:
            tick = msg["tick"]
            thrust = np.array(msg["thrust_n"], dtype=float)
            answer = LegAnswer(thrust, float(msg["solve_us"]), bool(msg["ok"]), str(msg["status"]))
            if limit is not None and float(np.max(np.abs(thrust))) > limit:
                self.rejects.record(key, "range", f"thrust {np.max(np.abs(thrust)):.1f} N over the limit {limit} N")
                with self._cond:
                    self.stats[leg].rejected += 1
                return
            rejoined = False
            with self._cond:
                st = self.stats[leg]
                expected = self._pending
                future = False
                if tick == expected:
                    if self._cmds[leg] is None:
                        self._cmds[leg] = answer
                        self._answered[leg] = tick
                        if leg in self.absent:
                            if self.absent[leg] == "misses":  # a hung leg answers in time again
                                del self.absent[leg]
                                rejoined = True
                        else:
                            self._n_in += 1
                        self._cond.notify_all()
                    else:
                        st.duplicates += 1
                elif (tick < expected) if expected is not None else (tick <= self.tick):
                    # (between ticks, self.tick is still the tick being applied)
                    if tick == self._answered[leg] or tick == self._late_tick[leg]:
                        st.duplicates += 1
                    else:
                        st.late += 1
                        self._late_tick[leg] = tick
                        if self.absent.get(leg) == "misses":
                            self._readmit.add(leg)  # it answers again: back in the barrier next tick
                else:
                    st.rejected += 1
                    future = True
            if future:
                self.rejects.record(key, "tick", f"command for tick {tick}, expected {expected}")
            if rejoined:
                self._leg_event(leg, "rejoined")

        return handle

    def _on_host_cmd(self, key: str, msg: dict[str, Any]) -> None:
        tick = msg["tick"]
        try:
            step = host_step_from_message(msg, self.n_legs)
        except ValueError as exc:
            self.rejects.record(key, "length", str(exc))
            return
        with self._cond:
            if tick == self._pending and self._host_cmd is None:
                self._host_cmd = step
                self._host_answered = tick
                self._cond.notify_all()
            elif tick == self._host_answered:
                self.host_stats.duplicates += 1
            elif (tick < self._pending) if self._pending is not None else (tick <= self.tick):
                self.host_stats.late += 1
            else:
                self.host_stats.rejected += 1

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        with self._cond:
            self._cond.notify_all()

    def _on_liveliness(self, name: str, alive: bool) -> None:
        if name == self.host_node:
            if not alive and self._armed:
                self._stop(f"host node {name!r} lost: its liveliness token was withdrawn", None)
            return
        leg = self._leg_of_node.get(name)
        if leg is None or not self._armed or not self.config.watch_liveliness:
            return
        if alive:
            with self._cond:
                self._cond.notify_all()  # a lost leg may rejoin at the next tick
            return
        reason = f"leg node {name!r} (leg {leg}) lost: its liveliness token was withdrawn"
        if self.config.leg_loss == "hold":
            self._drop(leg, "lost", reason)
        else:
            self._stop(reason, leg)

    def _leg_event(self, leg: int, what: str) -> None:
        self.leg_events.append((time.perf_counter(), leg, what))
        if what == "rejoined":
            with self._cond:
                if not any(why == "misses" for why in self.absent.values()):
                    self.fault = ""  # the plant's fault lasts while a leg is out for missing ticks
            log.warning("plant node: leg %d (%r) rejoined the barrier", leg, self.leg_nodes[leg])
            self.presence.publish_health(self._t_s, "ok", f"leg {leg} ({self.leg_nodes[leg]!r}) rejoined")

    def _drop(self, leg: int, why: str, reason: str) -> None:
        """Take a leg out of the barrier: its last thrust is held and no tick waits for it."""
        with self._cond:
            if leg in self.absent:
                return
            self.absent[leg] = why
            if self._pending is not None and self._cmds[leg] is None:
                self._cond.notify_all()
        self._leg_event(leg, f"{why}: {reason}")
        log.error("plant node: %s; its last thrust is held", reason)
        try:
            self.presence.publish_health(self._t_s, "degraded", f"{reason}; last thrust held")
        except Exception:  # noqa: BLE001 - reporting must not prevent the callback
            log.warning("could not publish the degraded health message", exc_info=True)
        if self._on_leg_lost is not None:
            self._on_leg_lost(leg, reason)

    def _stop(self, reason: str, leg: int | None) -> None:
        with self._cond:
            if self.safe_stop is not None:
                return
            self.safe_stop = SafeStop(reason, leg, self.tick, time.perf_counter())
            self._cond.notify_all()
        log.error("plant node safe stop: %s", reason)
        try:
            self.presence.publish_health(self._t_s, "error", f"safe stop: {reason}")
        except Exception:  # noqa: BLE001 - reporting must not prevent the stop callback
            log.warning("could not publish the safe-stop health message", exc_info=True)
        if self._on_safe_stop is not None:
            self._on_safe_stop(self.safe_stop)

    # lifecycle ------------------------------------------------------------------------
    def wait_for_legs(self, timeout_s: float | None = None) -> None:
        """Block until every leg node (and the host node) is alive and subscribed, then arm the liveliness stop.

        Raises:
            LockstepError: some nodes did not show up within ``timeout_s`` (default
                ``config.start_timeout_s``); the message names them.
        """
        timeout = self.config.start_timeout_s if timeout_s is None else timeout_s
        end = time.monotonic() + timeout
        wanted = [*self.leg_nodes, *([self.host_node] if self.host_node else [])]
        missing = self.watch.wait_for(wanted, timeout)
        if missing:
            what = "leg nodes" if self.host_node is None or self.host_node not in missing else "nodes"
            raise LockstepError(f"{what} {sorted(missing)} did not appear within {timeout} s "
                                f"(liveliness {self.keys.any_alive})")
        pubs = [*self._sensor_pubs, *([self._state_pub] if self._state_pub is not None else [])]
        # the token is declared after the subscriber; still check that each key is matched
        with self._cond:
            self._cond.wait_for(lambda: all(p.matching_status.matching for p in pubs),
                                max(0.0, end - time.monotonic()))
        unmatched = [i for i, p in enumerate(self._sensor_pubs) if not p.matching_status.matching]
        if unmatched:
            raise LockstepError(f"no subscriber on the sensors key of legs {unmatched} within {timeout} s")
        if self._state_pub is not None and not self._state_pub.matching_status.matching:
            raise LockstepError(f"no subscriber on {self.keys.plant_state} within {timeout} s")
        self._armed = True
        self.presence.publish_health(self._t_s, "ok", "all nodes present")

    def step(self, trace: LockstepTrace | None = None) -> bool:
        """One lockstep tick: publish readings, collect commands, apply, advance.

        Args:
            trace: when given, the tick is recorded into it.

        Returns:
            False when the plant has stopped safely (nothing was applied).

        Raises:
            LockstepError: called after a safe stop.
        """
        if self.safe_stop is not None:
            raise LockstepError(f"the plant node stopped safely: {self.safe_stop.reason}")
        return self._step(trace)

    def _rejoin_lost_legs(self) -> None:
        """Dropped legs come back into the barrier.

        A dead node's leg once a node is alive and subscribed again; a slow one's once a
        command of it arrived again (even late; it is waited for from then on, and dropped
        again after ``max_consecutive_misses``).
        """
        back = []
        alive = self.watch.alive
        with self._cond:
            readmit, self._readmit = self._readmit, set()
            for leg, why in list(self.absent.items()):
                if (why == "misses" and leg in readmit) or (
                        why == "lost" and self.leg_nodes[leg] in alive
                        and self._sensor_pubs[leg].matching_status.matching):
                    del self.absent[leg]
                    self.stats[leg].consecutive_misses = 0
                    back.append(leg)
        for leg in back:
            self._leg_event(leg, "rejoined")

    def _state_payload(self, k: int, state: PlantState) -> bytes:
        return encode("plant_state", {
            "t_s": state.t_s, "tick": k, "contacts": [bool(c) for c in state.contacts], "body_pose": state.body_pose,
            "body_twist": state.body_twist, "wheel_loads_n": [float(v) for v in state.wheel_loads_n],
            "legs_answering": list(self._answering), "fault": self.fault[:1024]})

    def _step(self, trace: LockstepTrace | None) -> bool:
        k = self.tick
        if self.absent:
            self._rejoin_lost_legs()
        try:
            rec = run_tick(k, self.plant, self._control)
        except _Stopped:
            return False
        if trace is not None:
            trace.record(rec.t_s, rec.sensors, rec.out.thrust_n, rec.out.missed, self._latency)
        if self.on_record is not None:
            self.on_record(rec)
        self.tick = k + 1
        return True

    def _exchange(self, k: int, state: PlantState | None, sensors: Sequence[LegSensors]) -> ControlOutput:
        """The tick's control over the network: send readings (and the plant state), collect the answers.

        Raises:
            _Stopped: the plant stopped safely during the tick (nothing is applied).
        """
        t_s = float(sensors[0].t_s)
        self._t_s = t_s
        payloads = [encode("leg_sensors", sensors_message(k, s, self._last[i])) for i, s in enumerate(sensors)]
        with_host = self._state_pub is not None
        payload_state = self._state_payload(k, state) if with_host and state is not None else None
        n = self.n_legs
        with self._cond:
            self._pending = k
            self._cmds = [None] * n
            self._n_in = 0
            self._host_cmd = None
        t0 = time.perf_counter()
        if payload_state is not None and self._state_pub is not None:
            self._state_pub.put(payload_state, encoding=JSON)
        for pub, payload in zip(self._sensor_pubs, payloads, strict=True):
            pub.put(payload, encoding=JSON)
        deadline = t0 + self.config.deadline_s
        resend = self.config.resend_s
        next_resend = t0 + resend if resend is not None else math.inf

        def waiting() -> bool:
            return (self._n_in < n - len(self.absent)) or (with_host and self._host_cmd is None)

        with self._cond:
            while waiting() and self.safe_stop is None:
                now = time.perf_counter()
                left = deadline - now
                if left <= 0.0:
                    break
                if now >= next_resend:
                    for i in range(n):
                        if self._cmds[i] is None and i not in self.absent:
                            self._sensor_pubs[i].put(payloads[i], encoding=JSON)
                            self.stats[i].resends += 1
                    if payload_state is not None and self._state_pub is not None:
                        # the host answers a repeated tick with its cached commands and targets
                        self._state_pub.put(payload_state, encoding=JSON)
                        self.host_stats.resends += 1
                    next_resend = now + resend  # type: ignore[operator]
                self._cond.wait(min(left, next_resend - now))
            self._latency = time.perf_counter() - t0
            cmds = self._cmds
            host_cmd = self._host_cmd
            self._pending = None
            stopped = self.safe_stop is not None
            absent = dict(self.absent)
        if stopped:
            raise _Stopped()
        thrusts: list[np.ndarray] = []
        solve_us = np.full(n, math.nan)
        ok = np.ones(n, dtype=bool)
        status = ["missed"] * n
        missed = np.zeros(n, dtype=bool)
        trip: tuple[str, int | None] | None = None
        drops: list[tuple[int, str]] = []
        for i in range(n):
            st = self.stats[i]
            cmd = cmds[i]
            if cmd is None:
                missed[i] = True
                st.misses += 1
                if len(st.miss_ticks) < 100:
                    st.miss_ticks.append(k)
                if i in absent:
                    thrusts.append(self._last[i])
                    continue
                st.consecutive_misses += 1
                if st.consecutive_misses >= self.config.max_consecutive_misses:
                    reason = (f"leg {i} ({self.leg_nodes[i]!r}) missed {st.consecutive_misses} commands in a row "
                              f"(deadline {self.config.deadline_s} s, tick {k})")
                    if self.config.leg_loss == "hold":
                        drops.append((i, reason))
                    elif trip is None:
                        trip = (reason, i)
                thrusts.append(self._last[i])
            else:
                st.consecutive_misses = 0
                self._last[i] = cmd.thrust_n
                thrusts.append(cmd.thrust_n)
                solve_us[i], ok[i], status[i] = cmd.solve_us, cmd.ok, cmd.status
        self._answering = [not m for m in missed]
        if with_host:
            hs = self.host_stats
            if host_cmd is None:
                hs.misses += 1
                hs.consecutive_misses += 1
                if len(hs.miss_ticks) < 100:
                    hs.miss_ticks.append(k)
                if hs.consecutive_misses >= self.config.max_consecutive_misses and trip is None:
                    trip = (f"host node {self.host_node!r} missed {hs.consecutive_misses} commands in a row "
                            f"(deadline {self.config.deadline_s} s, tick {k})", None)
            else:
                hs.consecutive_misses = 0
                self._host_last = host_cmd
        if missed.any() and self._health_limiter.take(t_s):
            late = [i for i in range(n) if missed[i] and i not in absent]
            gone = [i for i in range(n) if i in absent]
            text = f"tick {k}: late commands from legs {late}" if late else f"tick {k}"
            if gone:
                text += f"; legs {gone} out of the barrier"
            self.presence.publish_health(t_s, "degraded", text + "; last thrust held")
        if trip is not None:
            self._stop(*trip)
            raise _Stopped()
        for i, reason in drops:
            self.fault = reason
            self._drop(i, "misses", reason)
        host = self._host_last if with_host else None
        if with_host and host is None:
            host = self._no_host  # no host command yet: the wheels stay as they are, references unknown
        return ControlOutput(host, np.array(thrusts, dtype=float), solve_us, ok, tuple(status), missed)

    def run(self, n_ticks: int, on_tick: Callable[[int], None] | None = None) -> LockstepTrace:
        """Run up to ``n_ticks`` ticks (fewer if the plant stops safely) and return their trace.

        Args:
            n_ticks: ticks to run.
            on_tick: called with the tick number after each completed tick.
        """
        trace = LockstepTrace.allocate(n_ticks, self.n_legs, self.n_actuators)
        for _ in range(n_ticks):
            if self.safe_stop is not None or not self._step(trace):
                break
            if on_tick is not None:
                on_tick(self.tick - 1)
        return trace.trimmed()

    def close(self) -> None:
        """Disarm the liveliness stop, withdraw the presence and undeclare everything (idempotent)."""
        self._armed = False
        if self._closed:
            return
        self._closed = True
        self.watch.close()
        self.presence.close()
        entities: list[Any] = [*self._matching, *self._cmd_subs, *self._sensor_pubs,
                               *([self._state_pub] if self._state_pub is not None else [])]
        for entity in entities:
            try:
                entity.undeclare()
            except zenoh.ZError:
                pass


# ------------------------------------------------------------------------------------
# leg side
class LegNode:
    """Runs one leg's controller on the sensors the plant sends, and answers with its command.

    A plant that starts over (tick 0 after later ticks) resets the node: the controller is
    reset on the new first reading, so successive runs are alike.

    References come from ``reference_fn(t_s, leg)`` (deterministic) or, when it is None, from
    the ``naza/<robot>/leg/<i>/ref`` topic (sample and hold: the latest reference received is
    used; ``initial_reference`` until the first arrives). The node also publishes the leg's
    status at ``status_rate_hz`` of plant time.

    Args:
        session: the leg node's own session.
        leg: leg index.
        controller: the leg controller; when it has ``reset(t_s, sensors)``, it is called on
            the first reading.
        keys: key builder of the robot.
        reference_fn: reference per plant time and leg, or None for the ref topic.
        initial_reference: reference used before the first ref message (required without
            ``reference_fn``).
        name: node name (default ``leg<i>``).
        status_rate_hz: leg status rate (Hz of plant time).
        sample_time_s: control period (s) for counting deadline misses; default the
            controller's ``config.sample_time_s`` when it has one.
        parameters: extra parameters for the info queryable.

    Raises:
        ValueError: neither reference_fn nor initial_reference.
    """

    def __init__(
        self,
        session: zenoh.Session,
        leg: int,
        controller: ControllerLike,
        keys: Keys | None = None,
        reference_fn: ReferenceFn | None = None,
        initial_reference: LegReference | None = None,
        name: str | None = None,
        status_rate_hz: float = 100.0,
        sample_time_s: float | None = None,
        parameters: Mapping[str, Any] | None = None,
        targets: bool = False,
        seed_from_plant: bool = False,
    ) -> None:
        self.leg = validate_leg_index(leg)
        keys = keys or Keys()
        self.targets = bool(targets)
        """References come per tick from the host node (``leg_target``), paired with the readings by tick."""
        self.seed_from_plant = bool(seed_from_plant)
        """On (re)start, seed the controller (``seed_thrust``) with the plant's held thrust."""
        if targets and (reference_fn is not None or initial_reference is not None):
            raise ValueError(f"leg {leg}: targets=True takes the references from {keys.leg_target(leg)}; "
                             "give no reference_fn or initial_reference")
        if not targets and reference_fn is None and initial_reference is None:
            raise ValueError(f"leg {leg}: give a reference_fn or an initial_reference (used until the first "
                             f"message on {keys.leg_ref(leg)})")
        self.controller = controller
        self.keys = keys
        self.reference_fn = reference_fn
        self._reference = initial_reference
        self.name = validate_name(name or f"leg{leg}", "node name")
        cfg = getattr(controller, "config", None)
        self.sample_time_s = sample_time_s if sample_time_s is not None else getattr(cfg, "sample_time_s", None)
        self.rejects = RejectCounter()
        self.last_tick = -1
        """Tick of the last sensors message answered."""
        self.commands = 0
        """Commands sent."""
        self.deadline_misses = 0
        """Leg control steps whose wall time (the command's ``solve_time_us``) exceeded the sample period."""
        self.errors = 0
        """Readings the controller raised on (no command was sent)."""
        self.stale = 0
        """Sensors messages for a tick before the last one, or for the last one when it got no
        command (ignored)."""
        self.skipped = 0
        """Ticks that never reached this node (gaps in the tick numbers)."""
        self.qp_failures = 0
        """Commands with ``ok`` False (when the controller has no ``failures`` counter)."""
        self.references = 0
        """Reference messages received on the ref topic."""
        self.repeats = 0
        """Commands sent again because the plant resent a tick's readings."""
        self.restarts = 0
        """Times a plant started over at tick 0 (the controller is reset on its first reading)."""
        self.stale_targets = 0
        """Target messages for a tick already answered or being computed (ignored)."""
        self.seeds = 0
        """Times the controller was seeded with the plant's held thrust."""
        self._pair_sensors: dict[str, Any] | None = None
        self._pair_target: tuple[int, LegReference] | None = None
        self._computing = -1
        self._last_payload: bytes | None = None
        self._status = RateLimiter(status_rate_hz)
        self._lock = threading.Lock()
        self._done = threading.Condition(self._lock)
        self._io = threading.Lock()
        self._closed = False
        self._cmd_pub = session.declare_publisher(keys.leg_cmd(leg), encoding=JSON, priority=zenoh.Priority.REAL_TIME,
                                                  express=True)
        self._status_pub = session.declare_publisher(keys.leg_status(leg), encoding=JSON)
        self._subs = [session.declare_subscriber(keys.leg_sensors(leg),
                                                 decoding_callback("leg_sensors", self._on_sensors, self.rejects))]
        if targets:
            self._subs.append(session.declare_subscriber(keys.leg_target(leg),
                                                         decoding_callback("leg_target", self._on_target,
                                                                           self.rejects)))
        elif reference_fn is None:
            self._subs.append(session.declare_subscriber(keys.leg_ref(leg),
                                                         decoding_callback("leg_ref", self._on_ref, self.rejects)))
        params: dict[str, Any] = {"role": "leg", "leg": leg,
                                  "controller": str(getattr(controller, "name", type(controller).__name__)),
                                  "sample_time_s": self.sample_time_s,
                                  "reference": (keys.leg_target(leg) if targets else
                                                "function" if reference_fn is not None else keys.leg_ref(leg)),
                                  "status_rate_hz": float(status_rate_hz)}
        params.update(parameters or {})
        self.presence = NodePresence(session, keys, self.name, params)
        self._error_reported: set[str] = set()
        self.presence.publish_health(0.0, "ok", "waiting for sensors")

    def _on_ref(self, key: str, msg: dict[str, Any]) -> None:
        ref = reference_from_message(msg)
        with self._done:
            self._reference = ref
            self.references += 1
            self._done.notify_all()

    def wait_for_references(self, count: int, timeout_s: float) -> bool:
        """Block until ``count`` reference messages were received; False on timeout."""
        with self._done:
            return self._done.wait_for(lambda: self.references >= count, timeout_s)

    def _on_sensors(self, key: str, msg: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        tick = msg["tick"]
        with self._lock:
            if tick == 0 and self.last_tick > 0:  # a plant started over: so does this node
                self.last_tick = -1
                self._last_payload = None
                self._pair_sensors = None
                self._pair_target = None
                self._computing = -1
                self.restarts += 1
            repeat: bytes | None = None
            if tick <= self.last_tick:
                if tick == self.last_tick and self._last_payload is not None:
                    repeat = self._last_payload
                    self.repeats += 1
                else:
                    self.stale += 1
                old = True
            else:
                old = False
                ready = None
                if self.targets:
                    self._pair_sensors = msg
                    ready = self._take_pair()
        if old:
            if repeat is not None:
                self._put(self._cmd_pub, repeat)  # the plant resent: answer again
            return
        if not self.targets:
            self._compute(t0, msg, None)
        elif ready is not None:
            self._compute(t0, *ready)

    def _on_target(self, key: str, msg: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        tick = msg["tick"]
        ref = target_from_message(msg)
        with self._lock:
            if tick <= self.last_tick or tick == self._computing:
                self.stale_targets += 1
                return
            self._pair_target = (tick, ref)
            self.references += 1
            ready = self._take_pair()
        if ready is not None:
            self._compute(t0, *ready)

    def _take_pair(self) -> tuple[dict[str, Any], LegReference] | None:
        """Sensors and target of the same tick, once both are in (call with ``_lock`` held)."""
        sens, tgt = self._pair_sensors, self._pair_target
        if sens is None or tgt is None:
            return None
        if tgt[0] < sens["tick"]:
            self._pair_target = None  # a target for a tick whose readings never came
            return None
        if tgt[0] != sens["tick"] or self._computing == tgt[0]:
            return None
        self._computing = tgt[0]
        self._pair_sensors = None
        self._pair_target = None
        return sens, tgt[1]

    def _compute(self, t0: float, msg: dict[str, Any], target: LegReference | None) -> None:
        tick = msg["tick"]
        if self.last_tick >= 0 and tick > self.last_tick + 1:
            self.skipped += tick - self.last_tick - 1
        sensors = sensors_from_message(msg)
        t_s = sensors.t_s
        ctrl = self.controller
        try:
            if self.last_tick < 0 and hasattr(ctrl, "reset"):
                ctrl.reset(t_s, sensors)
                if self.seed_from_plant and hasattr(ctrl, "seed_thrust"):
                    ctrl.seed_thrust(np.array(msg["hold_thrust_n"], dtype=float))
                    self.seeds += 1
            ref: LegReference | None
            if target is not None:
                ref = target
            elif self.reference_fn is not None:
                ref = self.reference_fn(t_s, self.leg)
            else:
                with self._lock:
                    ref = self._reference
            if ref is None:  # pragma: no cover - the constructor requires one of the two
                raise LockstepError(f"leg {self.leg}: no reference")
            cmd = leg_step(ctrl, ref, sensors)
            thrust = np.asarray(cmd.thrust_n, dtype=float)
            payload = encode("leg_cmd", leg_cmd_message(tick, t_s, cmd))
        except Exception as exc:  # noqa: BLE001 - report and let the plant hold the last thrust
            with self._lock:
                self.last_tick = tick
                self._last_payload = None
                self.errors += 1
            self._report_error(t_s, exc)
            return
        self._put(self._cmd_pub, payload)
        with self._done:
            self.last_tick = tick
            self._last_payload = payload
            self.commands += 1
            if self.sample_time_s is not None and getattr(cmd, "solve_time_us", 0.0) > self.sample_time_s * 1e6:
                self.deadline_misses += 1
            if not getattr(cmd, "ok", True):
                self.qp_failures += 1
            self._done.notify_all()
        if self._status.take(t_s):
            self._publish_status(t_s, sensors, ref, cmd, thrust)

    def _report_error(self, t_s: float, exc: Exception) -> None:
        kind = type(exc).__name__
        log.debug("leg %d controller error", self.leg, exc_info=True)
        if kind not in self._error_reported:
            self._error_reported.add(kind)
            log.error("leg %d: controller raised %s at t=%.4f s: %s (no command sent; further ones counted)",
                      self.leg, kind, t_s, exc)
            self.presence.publish_health(t_s, "error", f"controller raised {kind}: {exc}")

    def _publish_status(self, t_s: float, sensors: LegSensors, ref: LegReference | None, cmd: Any,
                        thrust: np.ndarray) -> None:
        failures = getattr(self.controller, "failures", None)
        msg = leg_status_message(t_s, self.leg, sensors, ref, cmd, self.deadline_misses,
                                 int(failures) if isinstance(failures, int) else self.qp_failures)
        try:
            self._put(self._status_pub, encode("leg_status", msg))
        except Exception as exc:  # noqa: BLE001 - status is best effort
            self.rejects.record(self.keys.leg_status(self.leg), "status", str(exc))

    def _put(self, pub: zenoh.Publisher, payload: bytes) -> None:
        # publishers must not be undeclared while a callback thread uses them (pyo3 raises
        # "Already borrowed"): puts and close() serialise on _io
        with self._io:
            if not self._closed:
                pub.put(payload, encoding=JSON)

    def wait_for_tick(self, tick: int, timeout_s: float) -> bool:
        """Block until the command of ``tick`` was sent; False on timeout."""
        with self._done:
            return self._done.wait_for(lambda: self.last_tick >= tick, timeout_s)

    def close(self) -> None:
        """Withdraw the presence and undeclare everything (safe while callbacks still run)."""
        self.presence.close()
        for sub in self._subs:
            try:
                sub.undeclare()
            except zenoh.ZError:
                pass
        with self._io:
            self._closed = True
            for pub in (self._cmd_pub, self._status_pub):
                try:
                    pub.undeclare()
                except zenoh.ZError:
                    pass


# ------------------------------------------------------------------------------------
def run_in_process(
    plant: RobotPlant,
    controllers: Sequence[ControllerLike],
    reference_fn: ReferenceFn,
    n_ticks: int,
) -> LockstepTrace:
    """The same ticks as a :class:`PlantNode` with :class:`LegNode` s, in one loop, no messaging.

    :func:`robot.tick.run_tick` with a :class:`robot.tick.LocalControl`; each controller sees
    exactly what a leg node sees (t_s, lengths, rates; no ground truth) and is reset on the
    first reading, as a leg node does.

    Args:
        plant: the robot to step.
        controllers: one per leg, index = leg.
        reference_fn: reference per plant time and leg.
        n_ticks: ticks to run.

    Returns:
        The trace; ``tick_latency_s`` is the wall time of the whole tick.

    Raises:
        ValueError: controllers and legs disagree in number.
    """
    n = int(plant.n_legs)
    if len(controllers) != n:
        raise ValueError(f"got {len(controllers)} controllers for {n} legs")
    first = plant.read()
    trace = LockstepTrace.allocate(n_ticks, n, int(np.asarray(first[0].lengths_m).size))
    control = LocalControl(None, controllers, reference_fn)
    wire = _WireSensors(plant)
    for k in range(n_ticks):
        if k == 0:
            for ctrl, s in zip(controllers, plant.read(), strict=True):
                if hasattr(ctrl, "reset"):
                    w = wire_sensors(s)
                    ctrl.reset(w.t_s, w)
        t0 = time.perf_counter()
        rec = run_tick(k, wire, control)
        trace.record(rec.t_s, rec.sensors, rec.out.thrust_n, rec.out.missed, time.perf_counter() - t0)
    return trace.trimmed()


class _WireSensors:
    """A plant whose readings lose their ground truth, as a leg node receives them."""

    def __init__(self, plant: RobotPlant) -> None:
        self.plant = plant
        self.n_legs = plant.n_legs
        self.sample_time_s = plant.sample_time_s

    def read(self) -> list[LegSensors]:
        return [wire_sensors(s) for s in self.plant.read()]

    def state(self) -> PlantState | None:
        return self.plant.state()

    def set_wheels(self, wheels: WheelCommand) -> None:
        self.plant.set_wheels(wheels)

    def apply(self, thrusts: np.ndarray) -> None:
        self.plant.apply(thrusts)

    def advance(self) -> None:
        self.plant.advance()
