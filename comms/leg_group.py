"""A leg process serving several legs with one message each way per tick: :class:`LegGroupNode`.

A robot run whose plant groups its legs (``PlantNode(leg_groups=...)``; ``run_distributed`` groups
them as its leg processes serve them) sends each group's readings in one ``group_sensors``
message on ``naza/<robot>/group/<a>-<b>/sensors``, the host sends every leg's target in one
``legs_target`` message on ``naza/<robot>/legs/target``, and each leg process answers with one
``group_cmd`` on ``naza/<robot>/group/<a>-<b>/cmd``. Per tick that is ``1 + 2 G + 2`` messages
for G leg processes (5 with one process of six legs, 7 with two of three) instead of 20.

The legs stay what they are: one :class:`comms.leg_node.LegNode` per leg (its controller, reset
and seed, its counters, status topic, info queryable and liveliness token ``leg<i>``), with its
transport left to the group; the plant's per-leg barrier, misses, leg loss and rejoin are
unchanged. The group pairs readings and targets by tick, runs its legs' control steps one after
the other (:meth:`comms.leg_node.LegNode.command`: the same :func:`robot.tick.leg_step`) and puts
one command; a resent reading is answered with the same payload, without a second control step.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from typing import Any

import zenoh

from comms.keys import Keys, group_chunk
from comms.leg_node import LegNode
from comms.lockstep import ControllerLike
from comms.messages import group_cmd_message, leg_sensors_of_group, targets_from_legs_message
from comms.schema import RejectCounter
from comms.session import undeclare_all
from comms.stage_log import StageLog
from comms.wire import codec, direct, lockstep_callback, lockstep_publisher
from legs.config import N_ACTUATORS
from legs.interfaces import LegReference, LegSensors


class LegGroupNode:
    """The consecutive legs ``legs`` of one leg process, one message each way per tick.

    Args:
        session: the leg process's session.
        legs: the legs served, consecutive and ascending (``[0, 1, 2]``).
        controllers: one leg controller per leg of ``legs``, in the same order.
        keys: key builder of the robot.
        status_rate_hz: every leg's status rate (Hz of plant time).
        parameters: extra parameters of every leg's info queryable.
        stages: where to mark the tick's stages (:mod:`comms.stage_log`; default none kept).
        start_readings: per leg of ``legs``, the reading its controller resets on at tick 0 (None: the tick's).

    Raises:
        KeyNameError: ``legs`` not one run of consecutive legs.
        ValueError: as many controllers (and start readings) as legs are needed.
    """

    def __init__(self, session: zenoh.Session, legs: Sequence[int], controllers: Sequence[ControllerLike],
                 keys: Keys | None = None, status_rate_hz: float = 100.0, parameters: Mapping[str, Any] | None = None,
                 stages: StageLog | None = None, start_readings: Sequence[LegSensors | None] | None = None) -> None:
        keys = keys or Keys()
        self.keys = keys
        self.legs = list(legs)
        self.chunk = group_chunk(self.legs)
        if len(controllers) != len(self.legs):
            raise ValueError(f"legs {self.chunk}: {len(controllers)} controllers for {len(self.legs)} legs")
        starts = list(start_readings) if start_readings is not None else [None] * len(self.legs)
        if len(starts) != len(self.legs):
            raise ValueError(f"legs {self.chunk}: {len(starts)} start readings for {len(self.legs)} legs")
        self.stages = stages if stages is not None else StageLog(enabled=False)
        self._marks = [(f"leg{i}.sensors_rx", f"leg{i}.target_rx", f"leg{i}.encoded", f"leg{i}.sent")
                       for i in self.legs]
        self.rejects = RejectCounter()
        self.last_tick = -1
        """Tick of the last readings answered."""
        self.repeats = 0
        """Commands sent again because the plant resent a tick's readings."""
        self.stale = 0
        """Readings for a tick before the last one, or for the last one when it got no command (ignored)."""
        self.stale_targets = 0
        """Target messages for a tick already answered or being computed (ignored)."""
        self.restarts = 0
        """Times a plant started over at tick 0."""
        self._lock = threading.Lock()
        self._io = threading.Lock()
        self._closed = False
        self._pair_sensors: dict[str, Any] | None = None
        self._pair_target: tuple[int, list[LegReference]] | None = None
        self._computing = -1
        self._last_payload: bytes | None = None
        self.nodes: list[LegNode] = []
        self._cmd_codec = codec("group_cmd")
        self._cmd_pub = lockstep_publisher(session, keys.group_cmd(self.legs))
        self._subs = [
            session.declare_subscriber(keys.group_sensors(self.legs), direct(self.stages.wrap(
                lockstep_callback("group_sensors", self._on_sensors, self.rejects)))),
            session.declare_subscriber(keys.legs_target, direct(self.stages.wrap(
                lockstep_callback("legs_target", self._on_target, self.rejects)))),
        ]
        # the legs' liveliness tokens (which the plant and the host wait for) come after the subscribers
        self.nodes = [LegNode(session, i, controllers[j], keys, targets=True, seed_from_plant=True,
                              status_rate_hz=status_rate_hz, parameters={**(parameters or {}), "group": self.chunk},
                              stages=self.stages, start_reading=starts[j], transport=False)
                      for j, i in enumerate(self.legs)]

    # the tick ---------------------------------------------------------------------------
    def _on_sensors(self, key: str, msg: dict[str, Any]) -> None:
        tick = msg["tick"]
        for m in self._marks:
            self.stages.mark(m[0], tick, rx=True)
        n = len(self.legs)
        if msg["legs"] != self.legs:
            self.rejects.record(key, "legs", f"readings of legs {msg['legs']}, this process serves {self.legs}")
            return
        if any(len(msg[k]) != N_ACTUATORS * n for k in ("lengths_m", "rates_mps", "hold_thrust_n")):
            self.rejects.record(key, "length", f"readings of {n} legs need {N_ACTUATORS * n} numbers per array")
            return
        if not self.nodes:
            return  # still starting (the plant sends nothing before the legs' tokens)
        repeat: bytes | None = None
        ready = None
        with self._lock:
            if tick == 0 and self.last_tick > 0:  # a plant started over: so do the legs
                self._restart()
            if tick <= self.last_tick:
                if tick == self.last_tick and self._last_payload is not None:
                    repeat = self._last_payload
                    self.repeats += 1
                else:
                    self.stale += 1
                old = True
            else:
                old = False
                self._pair_sensors = msg
                ready = self._take_pair()
        if old:
            if repeat is not None:
                self._put(repeat)  # the plant resent: answer again
            return
        if ready is not None:
            self._compute(*ready)

    def _on_target(self, key: str, msg: dict[str, Any]) -> None:
        tick = msg["tick"]
        for m in self._marks:
            self.stages.mark(m[1], tick, rx=True)
        try:
            refs = targets_from_legs_message(msg, self.legs)
        except ValueError as exc:
            self.rejects.record(key, "length", str(exc))
            return
        with self._lock:
            if tick <= self.last_tick or tick == self._computing:
                self.stale_targets += 1
                return
            self._pair_target = (tick, refs)
            ready = self._take_pair()
        if ready is not None:
            self._compute(*ready)

    def _restart(self) -> None:
        self.last_tick = -1
        self._last_payload = None
        self._pair_sensors = None
        self._pair_target = None
        self._computing = -1
        self.restarts += 1
        for node in self.nodes:
            node.restart()

    def _take_pair(self) -> tuple[dict[str, Any], list[LegReference]] | None:
        """Readings and targets of the same tick, once both are in (call with ``_lock`` held)."""
        sens, tgt = self._pair_sensors, self._pair_target
        if sens is None or tgt is None:
            return None
        if tgt[0] < sens["tick"]:
            self._pair_target = None  # targets for a tick whose readings never came
            return None
        if tgt[0] != sens["tick"] or self._computing == tgt[0]:
            return None
        self._computing = tgt[0]
        self._pair_sensors = None
        self._pair_target = None
        return sens, tgt[1]

    def _compute(self, msg: dict[str, Any], refs: list[LegReference]) -> None:
        tick = msg["tick"]
        answers = []
        for j, node in enumerate(self.nodes):
            fields = node.command(leg_sensors_of_group(msg, j, N_ACTUATORS), refs[j])
            if fields is not None:
                answers.append((node.leg, fields))
        payload = self._cmd_codec.encode(group_cmd_message(tick, msg["t_s"], answers))
        last = self._marks[-1]    # the group's encode and put, marked on its last leg (the bench's stage table)
        self.stages.mark(last[2], tick)
        self._put(payload)
        self.stages.mark(last[3], tick)
        answered = {leg for leg, _ in answers}
        for node in self.nodes:
            if node.leg in answered:
                node.sent(tick, None)
        with self._lock:
            self.last_tick = tick
            self._last_payload = payload

    def _put(self, payload: bytes) -> None:
        with self._io:  # no put on an undeclared publisher (close() takes the same lock)
            if not self._closed:
                self._cmd_pub.put(payload)

    def close(self) -> None:
        """Withdraw the legs' presence and undeclare everything (safe while callbacks still run)."""
        undeclare_all(self._subs)
        for node in self.nodes:
            node.close()
        with self._io:
            self._closed = True
            undeclare_all((self._cmd_pub,))


__all__ = ["LegGroupNode"]
