"""The plant node: steps a robot in lockstep with one leg node per leg (and a host node).

Per tick k the :class:`PlantNode` runs :func:`robot.tick.run_tick` on its plant; the tick's
control is the network:

1. it publishes every leg's encoders with the tick number on ``naza/<robot>/leg/<i>/sensors``
   (and, with a host node, the plant state on ``naza/<robot>/plant/state``);
2. waits for every leg's command *for tick k* on ``naza/<robot>/leg/<i>/cmd`` (and the host's
   ``host_cmd``), resending to the nodes that have not answered after ``resend_s``, then after
   twice the previous gap each time (a node answers a repeated tick with what it already sent).
   How long is the config's ``timing``:
   ``"deterministic"`` (default) waits however long the commands take, up to the generous
   ``watchdog_s`` that catches a hung node, so a slow machine never changes the trajectory;
   ``"realtime"`` waits up to ``deadline_s`` of wall time from the second tick on (the first,
   the nodes' handshake, up to ``watchdog_s``);
3. applies the commands (a missing one: the leg's last safe thrust is held and the miss is
   counted; ``max_consecutive_misses`` in a row drops the leg or stops the plant safely) and
   advances the plant by one sample.

A leg node whose liveliness token disappears (its process died, its session closed) stops the
plant at once through the safe-stop callback, or is dropped from the barrier: in either timing
a dead node never stalls a tick. Nothing here sleeps: waits are on conditions with deadlines.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from comms.keys import Keys, check_leg_groups, validate_name
from comms.lockstep import LegLinkStats, LockstepConfig, LockstepError, LockstepTrace, SafeStop
from comms.messages import group_sensors_message, hold_host_step, host_step_from_message, sensors_message
from comms.presence import LivelinessWatch, NodePresence
from comms.rate import RateLimiter
from comms.schema import RejectCounter
from comms.session import undeclare_all
from comms.stage_log import StageLog
from comms.wire import codec, direct, lockstep_callback, lockstep_publisher
from legs.interfaces import LegSensors
from robot.tick import ControlOutput, HostStep, PlantState, RobotPlant, TickRecord, run_tick

log = logging.getLogger(__name__)

JSON = zenoh.Encoding.APPLICATION_JSON


RESEND_MAX_S = 1.0
"""Longest wall time between two resends of a tick's readings (s); the first comes after
``LockstepConfig.resend_s``, each next one after twice the previous gap."""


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
        config: timing and safety (defaults when None).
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
        stages: where to mark the tick's stages (:mod:`comms.stage_log`; default none kept).
        leg_groups: the legs each leg process serves (consecutive runs covering every leg once, e.g.
            ``[[0, 1, 2], [3, 4, 5]]``): each group's readings go out in one ``group_sensors`` message
            and its commands come back in one ``group_cmd`` (:mod:`comms.leg_group`); None (default):
            one ``leg_sensors`` and one ``leg_cmd`` per leg. The barrier, misses and leg loss stay per leg.

    Raises:
        ValueError: mismatched hold_thrusts or leg_nodes, leg groups that do not cover the legs.
        TypeError: ``host_node`` given and the plant has no body.
    """

    def __init__(
        self,
        session: zenoh.Session,
        plant: RobotPlant,
        keys: Keys | None = None,
        config: LockstepConfig | None = None,
        on_safe_stop: Callable[[SafeStop], None] | None = None,
        hold_thrusts: Sequence[np.ndarray] | None = None,
        leg_nodes: Sequence[str] | None = None,
        name: str = "plant",
        host_node: str | None = None,
        on_leg_lost: Callable[[int, str], None] | None = None,
        parameters: Mapping[str, Any] | None = None,
        on_record: Callable[[TickRecord], None] | None = None,
        stages: StageLog | None = None,
        leg_groups: Sequence[Sequence[int]] | None = None,
    ) -> None:
        keys = keys or Keys()
        self.stages = stages if stages is not None else StageLog(enabled=False)
        config = config or LockstepConfig()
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
        """Counters of the host node's commands (misses: ticks whose host_cmd did not come within the
        deadline or the watchdog)."""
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
        self.resend_events: list[tuple[int, float]] = []
        """(tick, wall time since the tick's first put, s) of the first resends (at most 100 kept): which
        ticks were slow enough to be sent again, and how slow."""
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
        self.leg_groups = None if leg_groups is None else check_leg_groups(leg_groups, self.n_legs)
        """The legs of each leg process, one message each way per group and tick (None: per leg)."""
        # a channel is what one readings message reaches: a leg, or a group of legs
        self._channels = self.leg_groups if self.leg_groups is not None else [[i] for i in range(self.n_legs)]
        self._channel_of_leg = [0] * self.n_legs
        for c, legs in enumerate(self._channels):
            for i in legs:
                self._channel_of_leg[i] = c
        if self.leg_groups is None:
            self._sensor_pubs = [lockstep_publisher(session, keys.leg_sensors(i)) for i in range(self.n_legs)]
            self._sensors_codec = codec("leg_sensors")
        else:
            self._sensor_pubs = [lockstep_publisher(session, keys.group_sensors(g)) for g in self.leg_groups]
            self._sensors_codec = codec("group_sensors")
        self._t_s = float(first[0].t_s)
        self._matching = [pub.declare_matching_listener(self._on_matching) for pub in self._sensor_pubs]
        if self.leg_groups is None:
            self._cmd_subs = [
                session.declare_subscriber(keys.leg_cmd(i), direct(self.stages.wrap(
                    lockstep_callback("leg_cmd", self._cmd_handler(i), self.rejects))))
                for i in range(self.n_legs)
            ]
        else:
            self._cmd_subs = [
                session.declare_subscriber(keys.group_cmd(g), direct(self.stages.wrap(
                    lockstep_callback("group_cmd", self._group_cmd_handler(g), self.rejects))))
                for g in self.leg_groups
            ]
        self._state_pub: zenoh.Publisher | None = None
        if self.host_node is not None:
            self._state_pub = lockstep_publisher(session, keys.plant_state)
            self._matching.append(self._state_pub.declare_matching_listener(self._on_matching))
            self._cmd_subs.append(session.declare_subscriber(
                keys.host_cmd, direct(self.stages.wrap(lockstep_callback("host_cmd", self._on_host_cmd,
                                                                         self.rejects)))))
        self.presence = NodePresence(session, keys, name, {
            "role": "plant", "n_legs": self.n_legs, "n_actuators": self.n_actuators,
            "sample_time_s": float(plant.sample_time_s), "timing": config.timing,
            "deadline_s": config.deadline_s, "watchdog_s": config.watchdog_s,
            "max_consecutive_misses": config.max_consecutive_misses, "leg_nodes": self.leg_nodes,
            "host_node": self.host_node, "leg_loss": config.leg_loss, "leg_groups": self.leg_groups,
            **(parameters or {}),
        })
        self.watch = LivelinessWatch(session, keys, self._on_liveliness)
        waiting = [*self.leg_nodes, *([self.host_node] if self.host_node else [])]
        self.presence.publish_health(0.0, "starting", f"waiting for {', '.join(waiting)}")

    # callbacks ------------------------------------------------------------------------
    def _cmd_handler(self, leg: int) -> Callable[[str, dict[str, Any]], None]:
        rx_mark = f"plant.leg{leg}_rx"

        def handle(key: str, msg: dict[str, Any]) -> None:
            tick = msg["tick"]
            self.stages.mark(rx_mark, tick, rx=True)
            self._answer(key, leg, tick, LegAnswer(np.array(msg["thrust_n"], dtype=float), float(msg["solve_us"]),
                                                   bool(msg["ok"]), str(msg["status"])))

        return handle

    def _group_cmd_handler(self, group: list[int]) -> Callable[[str, dict[str, Any]], None]:
        rx_marks = [f"plant.leg{i}_rx" for i in group]
        n_act = self.n_actuators

        def handle(key: str, msg: dict[str, Any]) -> None:
            tick = msg["tick"]
            for m in rx_marks:
                self.stages.mark(m, tick, rx=True)
            legs = msg["legs"]
            n = len(legs)
            if any(i not in group for i in legs) or len(set(legs)) != n:
                self.rejects.record(key, "legs", f"commands of legs {legs}, the group holds legs {group}")
                return
            if len(msg["thrust_n"]) != n_act * n or any(len(msg[k]) != n for k in ("solve_us", "ok", "status")):
                self.rejects.record(key, "length", f"commands of {n} legs need {n_act * n} thrusts and {n} of "
                                    "solve_us, ok and status")
                return
            thrust = np.array(msg["thrust_n"], dtype=float).reshape(n, n_act) if n else np.zeros((0, n_act))
            solve, ok, status = msg["solve_us"], msg["ok"], msg["status"]
            self._answers(key, tick, legs, [LegAnswer(thrust[j], float(solve[j]), bool(ok[j]), str(status[j]))
                                            for j in range(n)], np.abs(thrust).max(axis=1) if n else None)

        return handle

    def _answer(self, key: str, leg: int, tick: int, answer: LegAnswer) -> None:
        """One leg's command for ``tick`` has come (from a Zenoh thread): into the barrier, or counted."""
        self._answers(key, tick, [leg], [answer])

    def _answers(self, key: str, tick: int, legs: Sequence[int], answers: Sequence[LegAnswer],
                 peaks: np.ndarray | None = None) -> None:
        """The commands of ``legs`` for ``tick`` (one message): each into the barrier, or counted (one lock).

        ``peaks``: each answer's largest absolute thrust (N), when the caller has them (default computed).
        """
        limit = self.config.thrust_limit_n
        if limit is not None and peaks is None:
            peaks = np.array([np.max(np.abs(a.thrust_n)) for a in answers])
        keep: list[tuple[int, LegAnswer]] = []
        for j, (leg, answer) in enumerate(zip(legs, answers, strict=True)):
            peak = float(peaks[j]) if peaks is not None else 0.0
            if limit is not None and peak > limit:
                self.rejects.record(key, "range", f"thrust {peak:.1f} N over the limit {limit} N")
                with self._cond:
                    self.stats[leg].rejected += 1
                continue
            self.stages.mark(f"plant.leg{leg}_in", tick)
            keep.append((leg, answer))
        if not keep:
            return
        rejoined: list[int] = []
        future = took = False
        with self._cond:
            expected = self._pending
            for leg, answer in keep:
                st = self.stats[leg]
                if tick == expected:
                    if self._cmds[leg] is None:
                        self._cmds[leg] = answer
                        self._answered[leg] = tick
                        took = True
                        if leg in self.absent:
                            if self.absent[leg] == "misses":  # a hung leg answers in time again
                                del self.absent[leg]
                                rejoined.append(leg)
                                self._n_in += 1  # back in the barrier, and its answer is in
                        else:
                            self._n_in += 1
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
            if took and self._all_in():  # wake the stepping thread once, for the last answer
                self._cond.notify_all()
        if future:  # once per message; the per-leg ``rejected`` counters above count each of its legs
            self.rejects.record(key, "tick", f"command for tick {tick}, expected {expected}")
        for leg in rejoined:
            self._leg_event(leg, "rejoined")

    def _on_host_cmd(self, key: str, msg: dict[str, Any]) -> None:
        tick = msg["tick"]
        self.stages.mark("plant.host_rx", tick, rx=True)
        try:
            step = host_step_from_message(msg, self.n_legs)
        except ValueError as exc:
            self.rejects.record(key, "length", str(exc))
            return
        self.stages.mark("plant.host_in", tick)
        with self._cond:
            if tick == self._pending and self._host_cmd is None:
                self._host_cmd = step
                self._host_answered = tick
                if self._all_in():
                    self._cond.notify_all()
            elif tick == self._host_answered:
                self.host_stats.duplicates += 1
            elif (tick < self._pending) if self._pending is not None else (tick <= self.tick):
                self.host_stats.late += 1
            else:
                self.host_stats.rejected += 1

    def _all_in(self) -> bool:
        """Every command of the pending tick is in: each leg in the barrier's, and the host's (hold ``_cond``)."""
        return self._n_in >= self.n_legs - len(self.absent) and (self._state_pub is None or self._host_cmd is not None)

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
        unmatched = [i for c, p in enumerate(self._sensor_pubs) if not p.matching_status.matching
                     for i in self._channels[c]]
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
                        and self._sensor_pubs[self._channel_of_leg[leg]].matching_status.matching):
                    del self.absent[leg]
                    self.stats[leg].consecutive_misses = 0
                    back.append(leg)
        for leg in back:
            self._leg_event(leg, "rejoined")

    def _state_payload(self, k: int, state: PlantState) -> bytes:
        return codec("plant_state").encode({
            "t_s": state.t_s, "tick": k, "contacts": [bool(c) for c in state.contacts], "body_pose": state.body_pose,
            "body_twist": state.body_twist, "wheel_loads_n": [float(v) for v in state.wheel_loads_n],
            "legs_answering": list(self._answering), "fault": self.fault[:1024]})

    def _step(self, trace: LockstepTrace | None) -> bool:
        k = self.tick
        mark = self.stages.mark
        mark("plant.tick", k)
        if self.absent:
            self._rejoin_lost_legs()
        try:
            rec = run_tick(k, self.plant, self._control)
        except _Stopped:
            return False
        mark("plant.advanced", k)
        if trace is not None:
            trace.record(rec.t_s, rec.sensors, rec.out.thrust_n, rec.out.missed, self._latency)
        if self.on_record is not None:
            self.on_record(rec)
        mark("plant.recorded", k)
        self.tick = k + 1
        return True

    def _exchange(self, k: int, state: PlantState | None, sensors: Sequence[LegSensors]) -> ControlOutput:
        """The tick's control over the network: send readings (and the plant state), collect the answers.

        Raises:
            _Stopped: the plant stopped safely during the tick (nothing is applied).
        """
        t_s = float(sensors[0].t_s)
        self._t_s = t_s
        self.stages.mark("plant.begin", k)
        with_host = self._state_pub is not None
        payload_state = self._state_payload(k, state) if with_host and state is not None else None
        n = self.n_legs
        with self._cond:
            self._pending = k
            self._cmds = [None] * n
            self._n_in = 0
            self._host_cmd = None
        t0 = time.perf_counter()
        # every payload encoded first, then the plant state put and at once the readings: the host's
        # step (which the legs' targets wait for) starts first, and the readings do not wait for the
        # plant's thread to get a core back after the state's put (on a loaded machine the woken host
        # takes it, and the readings went out about 1 ms late, after the targets)
        enc = self._sensors_codec.encode
        if self.leg_groups is None:
            payloads = [enc(sensors_message(k, s, self._last[i])) for i, s in enumerate(sensors)]
        else:
            payloads = [enc(group_sensors_message(k, group, sensors, self._last)) for group in self.leg_groups]
        self.stages.mark("plant.encoded", k)
        if payload_state is not None and self._state_pub is not None:
            self._state_pub.put(payload_state)
            self.stages.mark("plant.state_sent", k)
        for pub, payload in zip(self._sensor_pubs, payloads, strict=True):
            pub.put(payload)
        self.stages.mark("plant.sent", k)
        # deterministic timing: the watchdog only catches a hung node (a slow one is waited for); in
        # real time the deadline, from the second tick on (LockstepConfig.wait_s)
        deadline = t0 + self.config.wait_s(k)
        gap = self.config.resend_s
        next_resend = t0 + gap if gap is not None else math.inf

        with self._cond:
            while not self._all_in() and self.safe_stop is None:
                now = time.perf_counter()
                left = deadline - now
                if left <= 0.0:
                    break
                if now >= next_resend:
                    if len(self.resend_events) < 100:
                        self.resend_events.append((k, now - t0))
                    for c, legs in enumerate(self._channels):
                        slow = [i for i in legs if self._cmds[i] is None and i not in self.absent]
                        if slow:
                            self._sensor_pubs[c].put(payloads[c])
                        for i in slow:
                            self.stats[i].resends += 1
                    if payload_state is not None and self._state_pub is not None:
                        # the host answers a repeated tick with its cached commands and targets
                        self._state_pub.put(payload_state)
                        self.host_stats.resends += 1
                    # each resend waits twice as long as the one before (at most RESEND_MAX_S): a tick
                    # that is slow because the machine is loaded is not made slower by a flood of resends
                    gap = min(2.0 * gap, max(RESEND_MAX_S, self.config.resend_s))  # type: ignore[operator]
                    next_resend = now + gap
                self._cond.wait(min(left, next_resend - now))
            self._latency = time.perf_counter() - t0
            self.stages.mark("plant.wake", k)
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
                st.miss(k)
                if i in absent:
                    thrusts.append(self._last[i])
                    continue
                st.consecutive_misses += 1
                if st.consecutive_misses >= self.config.max_consecutive_misses:
                    reason = (f"leg {i} ({self.leg_nodes[i]!r}) missed {st.consecutive_misses} commands in a row "
                              f"({self.config.describe_wait(k)}, tick {k})")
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
                hs.miss(k)
                hs.consecutive_misses += 1
                if hs.consecutive_misses >= self.config.max_consecutive_misses and trip is None:
                    trip = (f"host node {self.host_node!r} missed {hs.consecutive_misses} commands in a row "
                            f"({self.config.describe_wait(k)}, tick {k})", None)
            else:
                hs.consecutive_misses = 0
                self._host_last = host_cmd
        if not self.config.realtime:
            hung = [i for i in range(n) if missed[i] and i not in absent]
            if hung or (with_host and host_cmd is None):
                who = f"legs {hung}" if hung else ""
                if with_host and host_cmd is None:
                    who += (" and " if who else "") + f"host node {self.host_node!r}"
                log.error("plant node: tick %d: no command from %s within the %s: counted as missed, last "
                          "thrust held (the trajectory departs from the deterministic one)",
                          k, who, self.config.describe_wait(k))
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
        self.stages.mark("plant.out", k)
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
        undeclare_all(entities)
