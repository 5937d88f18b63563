"""The host node: the robot's host CPU on Zenoh (gait planner, state machine, leg watchdog).

Per lockstep tick k the :class:`HostNode`

1. receives the plant's ``plant_state`` of tick k (contacts, body pose and twist, which legs
   answered the previous tick, the plant's own fault);
2. runs its :class:`robot.supervisor.HostSupervisor` (the host under safe stop / resume, the
   same object an in-process run ticks through :func:`robot.tick.run_tick`) on exactly those
   numbers;
3. sends every leg node its ``leg_target`` of tick k and the plant the ``host_cmd`` of tick k
   (wheel modes and speeds, and the references for the plant's trace).

A ``plant_state`` for a tick already answered (the plant resends when an answer is slow) is
answered again with the same payloads, without ticking the host a second time, so a resend
never changes the trajectory.

The host watches every leg node's liveliness token. When one disappears (or the plant reports
that a leg missed too many ticks) it commands :meth:`HostController.safe_stop` at the next
tick: the gait freezes, every foot holds where it is, the body stays up; the fault goes out on
``naza/<robot>/node/host/health`` at once and on the body-state / gait-phase status topics
(mode ``safe_stop``). While stopped, the host's clock stands still; when every leg node is
alive again and every leg has answered for ``rejoin_settle_s`` of plant time, the host resumes
(:meth:`HostController.resume`) on a clock shifted by the time spent stopped, so the gait goes
on from the instant it froze.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from comms.keys import Keys, validate_name
from comms.messages import host_cmd_message, legs_target_message, target_message
from comms.presence import LivelinessWatch, NodePresence
from comms.schema import RejectCounter
from comms.session import undeclare_all
from comms.stage_log import StageLog
from comms.status import DEFAULT_STATUS_RATE_HZ, StatusPublisher
from comms.udp import UdpStatusSender
from comms.wire import codec, direct, lockstep_callback, lockstep_publisher
from robot.host import HostController
from robot.supervisor import HostFault, HostSupervisor, SupervisorConfig
from robot.tick import HostStage, PlantState

log = logging.getLogger(__name__)

JSON = zenoh.Encoding.APPLICATION_JSON


@dataclass(frozen=True)
class HostNodeConfig:
    """Behaviour of the host node."""

    status_rate_hz: float = DEFAULT_STATUS_RATE_HZ
    """Body state and gait phase rate (Hz of plant time)."""
    supervisor: SupervisorConfig = SupervisorConfig()
    """When the host resumes after a safe stop (``resume_on_rejoin``, ``rejoin_settle_s``)."""
    start_timeout_s: float = 30.0
    """How long :meth:`HostNode.wait_for_links` waits for every leg's target subscriber (s)."""

    def __post_init__(self) -> None:
        for name in ("status_rate_hz", "start_timeout_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
                raise ValueError(f"{name} must be a number > 0, got {v!r}")


class HostNode:
    """Runs a :class:`robot.host.HostController` against a remote plant node and leg nodes.

    The host must be reset (standing at the plant's initial state) before the first tick.

    Args:
        session: the host node's own session.
        host: the host controller (its robot model gives the number of legs).
        keys: key builder of the robot.
        leg_nodes: liveliness names of the leg nodes, index = leg; default ``leg<i>``.
        config: behaviour.
        name: this node's name (default ``host``).
        parameters: extra parameters for the info queryable.
        udp: when given, body state and gait phase also go to the UDP monitor (its own rate).
        stages: where to mark the tick's stages (:mod:`comms.stage_log`; default none kept).
        stage: builds the host stage a tick calls from the supervisor (a :class:`robot.tick.HostStage`,
            e.g. :class:`robot.terrain_gait.TerrainAdaptiveHost` around it); default the supervisor.
        one_target_message: send every leg's target of a tick in one ``legs_target`` message (the
            leg processes of a plant that groups its legs read it) instead of one ``leg_target`` per leg.
    """

    def __init__(
        self,
        session: zenoh.Session,
        host: HostController,
        keys: Keys | None = None,
        leg_nodes: Sequence[str] | None = None,
        config: HostNodeConfig = HostNodeConfig(),
        name: str = "host",
        parameters: Mapping[str, Any] | None = None,
        udp: UdpStatusSender | None = None,
        stages: StageLog | None = None,
        stage: Callable[[HostSupervisor], HostStage] | None = None,
        one_target_message: bool = False,
    ) -> None:
        self.host = host
        self.stages = stages if stages is not None else StageLog(enabled=False)
        self.udp = udp
        self.keys = keys or Keys()
        self.config = config
        self.name = validate_name(name, "node name")
        self.n_legs = int(host.robot.n_legs)
        names = list(leg_nodes) if leg_nodes is not None else [f"leg{i}" for i in range(self.n_legs)]
        if len(names) != self.n_legs:
            raise ValueError(f"leg_nodes has {len(names)} names for {self.n_legs} legs")
        self.leg_nodes = [validate_name(n, "node name") for n in names]
        self._leg_of_node = {n: i for i, n in enumerate(self.leg_nodes)}
        self.rejects = RejectCounter()
        self.ticks = 0
        """Host ticks run (one per plant tick)."""
        self.repeats = 0
        """Plant states answered again from the cache (the plant resent a tick)."""
        self.stale = 0
        """Plant states for a tick before the last one (ignored)."""
        self.errors = 0
        """Ticks the host controller raised on (no answer sent)."""
        self.last_tick = -1
        """Tick of the last plant state answered."""
        self.t_plant_s = 0.0
        """Plant time of the last tick (s)."""
        self._lock = threading.Lock()
        self._done = threading.Condition(self._lock)
        self._io = threading.Lock()
        self._closed = False
        self._cache: list[tuple[zenoh.Publisher, bytes]] = []
        self.supervisor = HostSupervisor(
            host, config.supervisor,
            legs_alive=lambda: all(n in self.watch.alive for n in self.leg_nodes), on_fault=self._reported)
        """Safe stop, resume and the paused clock (the same supervisor an in-process run ticks)."""
        self.stage: HostStage = self.supervisor if stage is None else stage(self.supervisor)
        """What a tick steps: the supervisor, or a stage around it (the gait's adaptation to the ground)."""
        self._last_mode = host.mode
        self.one_target_message = bool(one_target_message)
        """Every target of a tick goes out in one ``legs_target`` message."""
        self._target_codec, self._cmd_codec = codec("leg_target"), codec("host_cmd")
        self._target_pubs = ([lockstep_publisher(session, self.keys.legs_target)] if one_target_message else
                             [lockstep_publisher(session, self.keys.leg_target(i)) for i in range(self.n_legs)])
        self._cmd_pub = lockstep_publisher(session, self.keys.host_cmd)
        self.status = StatusPublisher(session, self.keys, self.n_legs, config.status_rate_hz)
        self._sub = session.declare_subscriber(self.keys.plant_state, direct(self.stages.wrap(
            lockstep_callback("plant_state", self._on_state, self.rejects))))
        self.watch = LivelinessWatch(session, self.keys, self._on_liveliness)
        params: dict[str, Any] = {"role": "host", "n_legs": self.n_legs, "leg_nodes": self.leg_nodes,
                                  "status_rate_hz": float(config.status_rate_hz),
                                  "resume_on_rejoin": config.supervisor.resume_on_rejoin,
                                  "rejoin_settle_s": float(config.supervisor.rejoin_settle_s),
                                  "mission_steps": len(host.mission.steps)}
        params.update(parameters or {})
        self._params = params
        self._session = session
        self.presence: NodePresence | None = None

    # lifecycle ------------------------------------------------------------------------
    def wait_for_links(self, timeout_s: float | None = None) -> None:
        """Block until every leg's target key and the host-command key have a subscriber, then go live.

        The liveliness token (which the plant waits for) is declared only then, so the plant's
        first tick finds the host's links to the legs open.

        Raises:
            TimeoutError: some subscribers are missing after ``timeout_s`` (default
                ``config.start_timeout_s``); the message names the keys.
        """
        timeout = self.config.start_timeout_s if timeout_s is None else timeout_s
        end = time.monotonic() + timeout
        pubs = [*self._target_pubs, self._cmd_pub]
        pace = threading.Event()
        # one target message for every leg: matched once any leg process subscribed, so wait for every
        # leg node's token too (each declares it after its subscribers, on the same link)
        def ready() -> bool:
            return (all(p.matching_status.matching for p in pubs)
                    and (not self.one_target_message or all(n in self.watch.alive for n in self.leg_nodes)))

        while not ready() and time.monotonic() < end:
            pace.wait(0.01)
        missing = [str(p.key_expr) for p in pubs if not p.matching_status.matching]
        if missing:
            raise TimeoutError(f"host node: no subscriber on {missing} within {timeout} s")
        self.presence = NodePresence(self._session, self.keys, self.name, self._params)
        self.presence.publish_health(0.0, "ok", f"ready: mode {self.host.mode.value}")

    def wait_for_tick(self, tick: int, timeout_s: float) -> bool:
        """Block until the host answered ``tick``; False on timeout."""
        with self._done:
            return self._done.wait_for(lambda: self.last_tick >= tick, timeout_s)

    def close(self) -> None:
        """Withdraw the presence and undeclare everything (safe while callbacks still run)."""
        if self.presence is not None:
            self.presence.close()
        self.watch.close()
        undeclare_all((self._sub,))
        with self._io:
            self._closed = True
            self.status.close()
            undeclare_all((*self._target_pubs, self._cmd_pub))

    # faults -------------------------------------------------------------------------
    def _health(self, state: str, detail: str) -> None:
        if self.presence is not None:
            try:
                self.presence.publish_health(self.t_plant_s, state, detail)
            except Exception:  # noqa: BLE001 - reporting must not break the host
                log.warning("host node could not publish its health", exc_info=True)

    @property
    def faults(self) -> list[HostFault]:
        """Every fault seen, in order."""
        return self.supervisor.faults

    @property
    def stops(self) -> list[tuple[float, str]]:
        """(plant time, reason) of every safe stop commanded."""
        return self.supervisor.stops

    @property
    def resumes(self) -> list[float]:
        """Plant time of every resume."""
        return self.supervisor.resumes

    def _on_liveliness(self, name: str, alive: bool) -> None:
        leg = self._leg_of_node.get(name)
        if leg is None or alive:
            return
        fault = self.supervisor.report_fault(f"leg node {name!r} (leg {leg}) lost: its liveliness token was "
                                             "withdrawn", leg, "liveliness")
        self._reported(fault)

    def _reported(self, fault: HostFault) -> None:
        log.error("host node: %s; safe stop", fault.reason)
        self._health("error", f"safe stop: {fault.reason}")

    # the tick -----------------------------------------------------------------------
    def _on_state(self, key: str, msg: dict[str, Any]) -> None:
        tick = msg["tick"]
        self.stages.mark("host.rx", tick, rx=True)
        self.stages.mark("host.in", tick)
        with self._lock:
            if tick == self.last_tick and self._cache:
                self.repeats += 1
                cached = list(self._cache)
            elif tick <= self.last_tick and tick != 0:
                self.stale += 1
                return
            else:
                cached = None
        if cached is not None:
            self._send(cached)
            return
        if (len(msg["contacts"]) != self.n_legs or len(msg["legs_answering"]) != self.n_legs
                or len(msg["wheel_loads_n"]) != self.n_legs):
            self.rejects.record(key, "length", f"plant state for {len(msg['contacts'])} legs, "
                                f"the robot has {self.n_legs}")
            return
        try:
            self._tick(msg)  # sends the tick's targets and host_cmd itself
        except Exception as exc:  # noqa: BLE001 - report, let the plant hold, count
            with self._lock:
                self.errors += 1
                first = self.errors == 1
            if first:
                log.error("host node: the host raised %s at tick %d: %s", type(exc).__name__, tick, exc)
                self._health("error", f"host raised {type(exc).__name__}: {exc}")
            return

    def _tick(self, msg: dict[str, Any]) -> list[tuple[zenoh.Publisher, bytes]]:
        """Step the host on a plant state, send its answers, cache them (for a resent tick), publish status."""
        tick = msg["tick"]
        t_plant = msg["t_s"]
        self.t_plant_s = t_plant
        state = PlantState(t_plant, np.array(msg["contacts"], dtype=bool), np.array(msg["body_pose"], dtype=float),
                           np.array(msg["body_twist"], dtype=float), np.array(msg["wheel_loads_n"], dtype=float),
                           tuple(bool(v) for v in msg["legs_answering"]), msg["fault"])
        resumes = len(self.supervisor.resumes)
        step = self.stage.step(state)
        self.stages.mark("host.stepped", tick)
        if len(self.supervisor.resumes) > resumes:
            self._health("ok", f"resumed: {step.mode} (every leg node answers again)")
        # per leg, each target goes out as soon as it is encoded: leg 0 starts its step while the host
        # encodes the others. One target message: it and host_cmd are encoded first and put back to
        # back (on a loaded machine the woken leg process takes the host's core at the first put).
        # The status (best effort) only after every answer is out.
        payloads: list[tuple[zenoh.Publisher, bytes]] = []
        enc = self._target_codec.encode
        with self._io:
            if self.one_target_message:
                payloads.append((self._target_pubs[0], codec("legs_target").encode(
                    legs_target_message(tick, t_plant, step.targets))))
                payloads.append((self._cmd_pub, self._cmd_codec.encode(host_cmd_message(tick, t_plant, step))))
                for n, (pub, payload) in enumerate(payloads):
                    if not self._closed:
                        pub.put(payload)
                    if n == 0:
                        self.stages.mark("host.first_sent", tick)
            for i, ref in enumerate(() if self.one_target_message else step.targets):
                payloads.append((self._target_pubs[i], enc(target_message(tick, t_plant, ref))))
                if not self._closed:
                    self._target_pubs[i].put(payloads[-1][1])
                if i == 0:
                    self.stages.mark("host.first_sent", tick)
            if not self.one_target_message:
                payloads.append((self._cmd_pub, self._cmd_codec.encode(host_cmd_message(tick, t_plant, step))))
                if not self._closed:
                    self._cmd_pub.put(payloads[-1][1])
        self.stages.mark("host.sent", tick)
        with self._done:
            self.last_tick = tick
            self._cache = payloads
            self.ticks += 1
            self._done.notify_all()
        host = self.host
        changed = host.mode is not self._last_mode
        self._last_mode = host.mode
        if changed or self.status.due(t_plant):
            gait, phase, in_swing = self.supervisor.gait_status(t_plant)
            body = {"t_s": t_plant, "pose": msg["body_pose"], "twist": msg["body_twist"], "mode": host.mode.value}
            gait_msg = {"t_s": t_plant, "gait": gait, "phase": phase, "in_swing": [bool(v) for v in in_swing]}
            self.status.publish(t_plant, body=body, gait=gait_msg, force=changed)
            if self.udp is not None:
                try:
                    self.udp.publish(t_plant, body=body, gait=gait_msg)
                except OSError:
                    self.rejects.record("udp", "send", "the monitor socket refused a datagram")
        return payloads

    def _send(self, payloads: list[tuple[zenoh.Publisher, bytes]]) -> None:
        with self._io:
            if self._closed:
                return
            for pub, payload in payloads:
                pub.put(payload)
