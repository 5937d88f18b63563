"""The deterministic lockstep: its contracts, its trace, and the same ticks in one loop.

The robot's slave CPUs each run one leg controller; the simulation plays the robot. The plant
node (:mod:`comms.plant_node`) steps the robot in lockstep with one leg node per leg
(:mod:`comms.leg_node`) and, in robot runs, a host node (:mod:`comms.host_node`); the messages
are in :mod:`comms.messages`. :func:`run_in_process` runs the same ticks
(:func:`robot.tick.run_tick`) in one loop, and :class:`LegPlantsRobot` is a robot made of
single-leg plants, for legs on a bench.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from comms.checks import check_positive
from comms.messages import wire_sensors
from legs.interfaces import LegPlant, LegReference, LegSensors
from robot.tick import LegControllerLike, LocalControl, PlantState, RobotPlant, WheelCommand, run_tick

ReferenceFn = Callable[[float, int], LegReference]
"""``reference_fn(t_s, leg_index) -> LegReference``: the desired motion of a leg at plant time t_s."""


class LockstepError(RuntimeError):
    """The lockstep cannot go on (legs missing at start, stepping after a safe stop, ...)."""


# ------------------------------------------------------------------------------------
# contracts
ControllerLike = LegControllerLike
"""A leg controller as the lockstep needs it: :class:`robot.tick.LegControllerLike` (``update`` only)."""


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


TIMINGS = ("deterministic", "realtime")
"""The barrier's timing modes (:attr:`LockstepConfig.timing`)."""


@dataclass(frozen=True)
class LockstepConfig:
    """Timing and safety of the plant node.

    Two timings of the barrier (``timing``):

    * ``"deterministic"`` (the default; simulation runs): every tick waits for the command of
      every leg in the barrier (and the host's) however long it takes, so the trajectory is the
      in-process one on any machine under any load. A dead node is detected by its liveliness
      token; a hung one (alive, silent) by ``watchdog_s`` of wall time, after which the tick
      counts as missed and the miss logic below applies. A slow command is never a miss.
    * ``"realtime"`` (real-time runs, fault drills): every tick waits at most ``deadline_s`` of
      wall time; a command that comes later is a miss: the leg's last thrust is held.

    Raises:
        ValueError: a setting out of range (the message names it and its value).
    """

    timing: str = "deterministic"
    """``"deterministic"`` (wait for every command, ``watchdog_s`` catches a hung node) or
    ``"realtime"`` (a wall-clock ``deadline_s`` per tick; late commands are misses)."""
    deadline_s: float = 0.1
    """``timing="realtime"`` only: wall time the plant waits for every leg's command per tick
    (s). On the robot this is the 0.5 ms period."""
    watchdog_s: float = 30.0
    """``timing="deterministic"`` only: wall time a tick waits for a missing command before the
    node counts as hung and the tick as missed (s). Generous: it must never fire because the
    machine is slow, only when a node has stopped answering."""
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
    still missing, and again after twice the previous gap each time (at most
    ``comms.plant_node.RESEND_MAX_S``), until the deadline or watchdog (s); None: never.
    Zenoh can drop the first messages on a link that was just opened (seen with zenoh 1.10 on
    loopback, even once the publisher matches); leg nodes answer a repeated tick with the
    command they already computed, so resending never changes the trajectory."""

    leg_loss: str = "stop"
    """What a lost leg (liveliness withdrawn, or ``max_consecutive_misses`` in a row) does:
    ``stop`` the plant (safe stop), or ``hold``: take the leg out of the barrier, hold its last
    thrust, report it (``plant_state.fault``, health, ``on_leg_lost``) and go on with the other
    legs; the leg rejoins when its node is alive and subscribed again (or answers in time)."""

    def __post_init__(self) -> None:
        if self.timing not in TIMINGS:
            raise ValueError(f"timing must be 'deterministic' or 'realtime', got {self.timing!r}")
        if self.leg_loss not in ("stop", "hold"):
            raise ValueError(f"leg_loss must be 'stop' or 'hold', got {self.leg_loss!r}")
        for name in ("deadline_s", "watchdog_s", "start_timeout_s", "health_rate_hz"):
            check_positive(name, getattr(self, name))
        v = self.max_consecutive_misses
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ValueError(f"max_consecutive_misses must be an integer >= 1, got {v!r}")
        check_positive("thrust_limit_n", self.thrust_limit_n, optional=True)
        check_positive("resend_s", self.resend_s, optional=True)

    @property
    def realtime(self) -> bool:
        """True for ``timing="realtime"``."""
        return self.timing == "realtime"

    @property
    def tick_wait_s(self) -> float:
        """The longest wall time a tick waits for its commands (s): ``deadline_s`` in real time, else ``watchdog_s``."""
        return self.deadline_s if self.realtime else self.watchdog_s

    def wait_s(self, tick: int) -> float:
        """The longest wall time tick ``tick`` waits for its commands (s).

        :attr:`tick_wait_s`, but the watchdog for tick 0: in real time the first tick is the nodes'
        handshake (their first messages on their routes, their first compiled-kernel calls).
        """
        return self.watchdog_s if tick == 0 else self.tick_wait_s

    def describe_wait(self, tick: int | None = None) -> str:
        """``"deadline 0.1 s"`` or ``"watchdog 30 s"``: the bound a missed command ran into.

        For messages; ``tick`` None stands for any tick after the first.
        """
        if self.realtime and tick != 0:
            return f"deadline {self.deadline_s:g} s"
        return f"watchdog {self.watchdog_s:g} s"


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
    """Ticks whose command did not arrive by the deadline (``timing="realtime"``) or the watchdog
    (``timing="deterministic"``), or whose leg was out of the barrier (last thrust held)."""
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

    def miss(self, tick: int) -> None:
        """Count a missed command of ``tick`` (its tick kept among the first 100)."""
        self.misses += 1
        if len(self.miss_ticks) < 100:
            self.miss_ticks.append(tick)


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
    wire = _WireSensors(plant)
    first = wire.read()
    trace = LockstepTrace.allocate(n_ticks, n, int(np.asarray(first[0].lengths_m).size))
    control = LocalControl(None, controllers, reference_fn)
    for ctrl, s in zip(controllers, first, strict=True):   # a leg node resets on its first reading
        if hasattr(ctrl, "reset"):
            ctrl.reset(s.t_s, s)
    for k in range(n_ticks):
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
