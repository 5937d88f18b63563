"""The leg node: one leg's controller (the robot's slave CPU) answering the plant node's readings.

A :class:`LegNode` answers each sensors message with the command its controller computes from it
(:func:`robot.tick.leg_step`, same tick number). Because the plant applies a command only for the
tick it was computed for, and JSON round-trips floats exactly, a distributed run steps through
the same states as :func:`comms.lockstep.run_in_process` and the in-process robot run.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Mapping
from typing import Any

import numpy as np
import zenoh

from comms.keys import Keys, validate_leg_index, validate_name
from comms.lockstep import ControllerLike, LockstepError, ReferenceFn
from comms.messages import leg_cmd_message, reference_from_message, sensors_from_message, target_from_message
from comms.presence import NodePresence
from comms.rate import RateLimiter
from comms.schema import RejectCounter, encode
from comms.session import decoding_callback, undeclare_all
from comms.stage_log import StageLog
from comms.status import leg_status_message
from comms.wire import codec, direct, lockstep_callback, lockstep_publisher
from legs.interfaces import LegReference, LegSensors
from robot.tick import leg_step

log = logging.getLogger(__name__)

JSON = zenoh.Encoding.APPLICATION_JSON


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
        targets: take the references per tick from the host node (``leg_target``).
        seed_from_plant: on (re)start, seed the controller with the plant's held thrust.
        stages: where to mark the tick's stages (:mod:`comms.stage_log`; default none kept).
        start_reading: the reading the controller resets on at tick 0 (the plant's start, as the
            in-process run resets it); default, and for any later first reading (a restarted
            node), the tick's own reading.
        transport: subscribe to the leg's sensors (and target) and publish its command; False for a
            leg of a :class:`comms.leg_group.LegGroupNode`, which carries the readings, targets and
            commands of all its legs in one message each and calls :meth:`command`.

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
        stages: StageLog | None = None,
        start_reading: LegSensors | None = None,
        transport: bool = True,
    ) -> None:
        self.leg = validate_leg_index(leg)
        self.start_reading = start_reading
        self.stages = stages if stages is not None else StageLog(enabled=False)
        self._marks = {m: f"leg{leg}.{m}" for m in ("sensors_rx", "target_rx", "start", "stepped", "encoded", "sent")}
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
        self._status_due: tuple[Any, ...] | None = None
        self._last_payload: bytes | None = None
        self._status = RateLimiter(status_rate_hz)
        self._lock = threading.Lock()
        self._done = threading.Condition(self._lock)
        self._io = threading.Lock()
        self._closed = False
        self._status_pub = session.declare_publisher(keys.leg_status(leg), encoding=JSON)
        def wrap(cb: Any) -> Any:
            return direct(self.stages.wrap(cb))

        self._cmd_pub: zenoh.Publisher | None = None
        self._subs: list[Any] = []
        if transport:
            self._cmd_pub = lockstep_publisher(session, keys.leg_cmd(leg))
            self._subs.append(session.declare_subscriber(
                keys.leg_sensors(leg), wrap(lockstep_callback("leg_sensors", self._on_sensors, self.rejects))))
        if transport and targets:
            self._subs.append(session.declare_subscriber(keys.leg_target(leg),
                                                         wrap(lockstep_callback("leg_target", self._on_target,
                                                                                self.rejects))))
        elif transport and reference_fn is None:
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
        tick = msg["tick"]
        self.stages.mark(self._marks["sensors_rx"], tick, rx=True)
        with self._lock:
            if tick == 0 and self.last_tick > 0:  # a plant started over: so does this node
                self.restart()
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
            self._compute(msg, None)
        elif ready is not None:
            self._compute(*ready)

    def restart(self) -> None:
        """A plant started over: the next reading is a first one (call with ``_lock`` held, or from the group)."""
        self.last_tick = -1
        self._last_payload = None
        self._pair_sensors = None
        self._pair_target = None
        self._computing = -1
        self.restarts += 1

    def _on_target(self, key: str, msg: dict[str, Any]) -> None:
        tick = msg["tick"]
        self.stages.mark(self._marks["target_rx"], tick, rx=True)
        ref = target_from_message(msg)
        with self._lock:
            if tick <= self.last_tick or tick == self._computing:
                self.stale_targets += 1
                return
            self._pair_target = (tick, ref)
            self.references += 1
            ready = self._take_pair()
        if ready is not None:
            self._compute(*ready)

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

    def _compute(self, msg: dict[str, Any], target: LegReference | None) -> None:
        fields = self.command(msg, target)
        if fields is None:
            return
        tick = msg["tick"]
        payload = codec("leg_cmd").encode(fields)
        self.stages.mark(self._marks["encoded"], tick)
        if self._cmd_pub is not None:
            self._put(self._cmd_pub, payload)
        self.stages.mark(self._marks["sent"], tick)
        self.sent(tick, payload)

    def sent(self, tick: int, payload: bytes | None) -> None:
        """The command of ``tick`` is out (``payload``: what a resent reading is answered with)."""
        with self._done:
            self.last_tick = tick
            self._last_payload = payload
            self.commands += 1
            self._done.notify_all()
        due, self._status_due = self._status_due, None
        if due is not None:
            self._publish_status(*due)

    def command(self, msg: dict[str, Any], target: LegReference | None) -> dict[str, Any] | None:
        """Run the controller on ``leg_sensors`` fields (and the tick's target): the ``leg_cmd`` fields.

        The controller is reset on a first reading (and seeded with the plant's held thrust), the
        counters and the status follow; call :meth:`sent` once the command is out. None when the
        controller raised (reported and counted; the plant holds the leg's last thrust).
        """
        tick = msg["tick"]
        if self.last_tick >= 0 and tick > self.last_tick + 1:
            self.skipped += tick - self.last_tick - 1
        marks, stages = self._marks, self.stages
        stages.mark(marks["start"], tick)
        sensors = sensors_from_message(msg)
        t_s = sensors.t_s
        ctrl = self.controller
        try:
            if self.last_tick < 0 and hasattr(ctrl, "reset"):
                start = self.start_reading if tick == 0 and self.start_reading is not None else sensors
                ctrl.reset(t_s, start)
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
            stages.mark(marks["stepped"], tick)
            fields = leg_cmd_message(tick, t_s, cmd)
        except Exception as exc:  # noqa: BLE001 - report and let the plant hold the last thrust
            with self._lock:
                self.last_tick = tick
                self._last_payload = None
                self.errors += 1
            self._report_error(t_s, exc)
            return None
        with self._done:
            if self.sample_time_s is not None and getattr(cmd, "solve_time_us", 0.0) > self.sample_time_s * 1e6:
                self.deadline_misses += 1
            if not getattr(cmd, "ok", True):
                self.qp_failures += 1
        if self._status.take(t_s):     # published once the command is out (sent)
            self._status_due = (t_s, sensors, ref, cmd)
        return fields

    def _report_error(self, t_s: float, exc: Exception) -> None:
        kind = type(exc).__name__
        log.debug("leg %d controller error", self.leg, exc_info=True)
        if kind not in self._error_reported:
            self._error_reported.add(kind)
            log.error("leg %d: controller raised %s at t=%.4f s: %s (no command sent; further ones counted)",
                      self.leg, kind, t_s, exc)
            self.presence.publish_health(t_s, "error", f"controller raised {kind}: {exc}")

    def _publish_status(self, t_s: float, sensors: LegSensors, ref: LegReference | None, cmd: Any) -> None:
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
                pub.put(payload)

    def wait_for_tick(self, tick: int, timeout_s: float) -> bool:
        """Block until the command of ``tick`` was sent; False on timeout."""
        with self._done:
            return self._done.wait_for(lambda: self.last_tick >= tick, timeout_s)

    def close(self) -> None:
        """Withdraw the presence and undeclare everything (safe while callbacks still run)."""
        self.presence.close()
        undeclare_all(self._subs)
        with self._io:
            self._closed = True
            undeclare_all((*([self._cmd_pub] if self._cmd_pub is not None else []), self._status_pub))
