"""The UDP status link of the robot's slave CPU: JSON datagrams with sequence numbers.

Alongside Zenoh, a node can stream its status as UDP datagrams to a monitor (a laptop, a
ground station) that runs no Zenoh. Each datagram is one ``udp_envelope`` message of
:mod:`comms.schema`: a sequence number (+1 per datagram of the sender), the sender's wall
clock, and one wrapped ``body_state``, ``gait_phase``, ``leg_status`` or ``node_health``
message. :class:`UdpMonitor` counts, per sender, lost datagrams (gaps in the sequence),
out-of-order ones (a number below the highest seen that was not seen yet: it had been counted
lost, and is then counted back) and duplicates.

The datagrams are also what PlotJuggler's UDP server reads as it is (protocol JSON, "use field
[timestamp]"): ``timestamp`` is the message's own time (simulated time in simulation), and
``plot`` holds the message's numbers as flat named fields (:func:`plot_fields`: ``body/roll_rad``,
``gait/phase``, ``leg2/thrust_0_n``), so the series of six legs do not mix; docs/comms.md has the
setup.

Port :data:`DEFAULT_MONITOR_PORT` (47447, UDP) on 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Self

from comms.rate import RateLimiter
from comms.schema import MessageError, RejectCounter, decode, encode

DEFAULT_MONITOR_PORT: int = 47447
"""UDP port of the status monitor (``naza monitor``)."""

DEFAULT_MONITOR_HOST: str = "127.0.0.1"
"""Where datagrams go, and where the monitor binds, unless told otherwise."""

MAX_DATAGRAM_BYTES: int = 65507
"""Largest UDP payload over IPv4 (bytes)."""

SEEN_WINDOW: int = 4096
"""Sequence numbers remembered per sender to tell duplicates from late arrivals."""

RESTART_GAP: int = 4 * SEEN_WINDOW
"""A sequence number this far below the highest seen means the sender restarted."""


_AXES = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
_TWIST = ("vx_mps", "vy_mps", "vz_mps", "wx_radps", "wy_radps", "wz_radps")
_ELEMENT_NAMES: dict[str, tuple[str, ...] | str] = {
    "pose": _AXES, "twist": _TWIST, "lengths_m": "length_{}_m", "rates_mps": "rate_{}_mps",
    "thrust_n": "thrust_{}_n", "in_swing": "swing_{}",
}
"""How the elements of an array field are named in :func:`plot_fields` (a format takes the index)."""


def plot_fields(kind: str, message: Mapping[str, Any]) -> dict[str, float]:
    """The numbers of a status message as flat fields for plotting tools: ``<source>/<name>``.

    The source is ``body`` (``body_state``), ``gait`` (``gait_phase``), ``leg<i>`` (``leg_status``)
    or ``node_<name>`` (``node_health``); arrays give one field per element (``body/roll_rad``,
    ``leg2/thrust_0_n``, ``gait/swing_3``; others ``<field>_<i>``), booleans 0 or 1; strings,
    nulls and ``t_s`` (the datagram's ``timestamp``) are left out.
    """
    if kind == "leg_status":
        source = f"leg{int(message['leg'])}"
    elif kind == "node_health":
        source = f"node_{message['node']}"
    else:
        source = {"body_state": "body", "gait_phase": "gait"}.get(kind, kind)
    out: dict[str, float] = {}
    for name, value in message.items():
        if name in ("t_s", "leg") or value is None or isinstance(value, str):
            continue
        if isinstance(value, (bool, int, float)):
            out[f"{source}/{name}"] = float(value)
            continue
        names = _ELEMENT_NAMES.get(name)
        for i, v in enumerate(value):
            if isinstance(v, str) or v is None:
                continue
            label = names[i] if isinstance(names, tuple) else (names.format(i) if names else f"{name}_{i}")
            out[f"{source}/{label}"] = float(v)
    return out


class _UdpSocket:
    """Owner of one UDP socket, closed by :meth:`close` or on leaving a ``with`` block."""

    _sock: socket.socket

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class UdpStatusSender(_UdpSocket):
    """Sends status messages as JSON datagrams, at most ``rate_hz`` per second of the caller's clock.

    Args:
        host: destination address (default loopback).
        port: destination UDP port.
        rate_hz: largest rate of :meth:`publish` (Hz of the caller's clock, > 0).

    Raises:
        ValueError: bad port or rate.
    """

    def __init__(self, host: str = DEFAULT_MONITOR_HOST, port: int = DEFAULT_MONITOR_PORT,
                 rate_hz: float = 100.0) -> None:
        if not isinstance(port, int) or isinstance(port, bool) or not 1 <= port <= 65535:
            raise ValueError(f"port must be an integer in 1..65535, got {port!r}")
        self.address = (host, port)
        self.limiter = RateLimiter(rate_hz)
        self.seq = 0
        """Sequence number of the next datagram."""
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, kind: str, message: Mapping[str, Any]) -> int:
        """Send one message now (no rate limit); return its sequence number.

        Raises:
            MessageError: the message does not match its schema, or the datagram is too big.
            OSError: the socket refused (e.g. no route).
        """
        t_s = message.get("t_s")
        plot = plot_fields(kind, {k: _to_list(v) for k, v in message.items()})
        payload = encode("udp_envelope", {"seq": self.seq, "timestamp": float(t_s) if t_s is not None else time.time(),
                                          "wall_time_s": time.time(), "kind": kind, "msg": message, "plot": plot})
        if len(payload) > MAX_DATAGRAM_BYTES:
            raise MessageError("udp_envelope", "", "size",
                               f"{len(payload)} bytes exceed the UDP limit of {MAX_DATAGRAM_BYTES} bytes")
        seq = self.seq
        self._sock.sendto(payload, self.address)
        self.seq += 1
        return seq

    def publish(self, t_s: float, body: Mapping[str, Any] | None = None, gait: Mapping[str, Any] | None = None,
                legs: Sequence[Mapping[str, Any]] = ()) -> bool:
        """Send the given messages (one datagram each) if the rate allows at ``t_s`` (s)."""
        if not self.limiter.take(t_s):
            return False
        if body is not None:
            self.send("body_state", body)
        if gait is not None:
            self.send("gait_phase", gait)
        for msg in legs:
            self.send("leg_status", msg)
        return True


def _to_list(value: Any) -> Any:
    tolist = getattr(value, "tolist", None)
    return tolist() if tolist is not None else value


@dataclass
class SenderStats:
    """Sequence bookkeeping of one sender (by its address)."""

    received: int = 0
    """Valid datagrams received (duplicates included)."""
    lost: int = 0
    """Sequence numbers skipped and not (yet) received."""
    out_of_order: int = 0
    """Datagrams that arrived after a higher sequence number."""
    duplicates: int = 0
    """Datagrams whose sequence number was already received."""
    restarts: int = 0
    """Times the sequence fell back far (the sender restarted): counting starts over."""
    highest_seq: int = -1
    """Highest sequence number seen."""
    first_wall_s: float = 0.0
    """Receiver's wall clock at the first datagram (s)."""
    last_wall_s: float = 0.0
    """Receiver's wall clock at the last datagram (s)."""
    _seen: set[int] = field(default_factory=set, repr=False)
    _order: deque[int] = field(default_factory=deque, repr=False)

    def accept(self, seq: int) -> str:
        """Account for sequence number ``seq``; return "new", "out_of_order" or "duplicate"."""
        if self.highest_seq >= 0 and seq < self.highest_seq - RESTART_GAP:
            self.restarts += 1
            self.highest_seq = -1
            self._seen.clear()
            self._order.clear()
        if seq in self._seen:
            self.duplicates += 1
            return "duplicate"
        self._remember(seq)
        if self.highest_seq < 0 or seq > self.highest_seq:
            if self.highest_seq >= 0:
                self.lost += seq - self.highest_seq - 1
            self.highest_seq = seq
            return "new"
        if seq < self.highest_seq - SEEN_WINDOW:
            # too old to know whether it was seen: call it out of order, not counted back
            self.out_of_order += 1
            return "out_of_order"
        self.out_of_order += 1
        self.lost = max(0, self.lost - 1)
        return "out_of_order"

    def _remember(self, seq: int) -> None:
        self._seen.add(seq)
        self._order.append(seq)
        if len(self._order) > SEEN_WINDOW:
            self._seen.discard(self._order.popleft())

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary, with the receive rate (Hz)."""
        span = self.last_wall_s - self.first_wall_s
        rate = (self.received - 1) / span if self.received > 1 and span > 0 else None
        return {"received": self.received, "lost": self.lost, "out_of_order": self.out_of_order,
                "duplicates": self.duplicates, "restarts": self.restarts, "highest_seq": self.highest_seq,
                "rate_hz": rate}


@dataclass(frozen=True)
class Datagram:
    """One valid datagram as the monitor hands it on."""

    sender: tuple[str, int]
    """(host, port) of the sender."""
    seq: int
    """Its sequence number."""
    wall_time_s: float
    """Sender's wall clock when sent (s)."""
    kind: str
    """Kind of the wrapped message."""
    msg: dict[str, Any]
    """The wrapped message's fields."""
    order: str
    """"new", "out_of_order" or "duplicate"."""


class UdpMonitor(_UdpSocket):
    """Receives status datagrams and keeps sequence statistics per sender.

    Args:
        port: UDP port to bind (0: any free port, see :attr:`port`).
        host: address to bind (default loopback; "0.0.0.0" listens on every interface).
        rejects: rejection counter (default: a new one); a malformed datagram is counted
            under the key ``udp/<host>:<port>`` and its problem.
        receive_buffer_bytes: kernel receive buffer asked for (bytes).

    Raises:
        OSError: the port is in use.
    """

    def __init__(self, port: int = DEFAULT_MONITOR_PORT, host: str = DEFAULT_MONITOR_HOST,
                 rejects: RejectCounter | None = None, receive_buffer_bytes: int = 4 * 1024 * 1024) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            # a larger kernel buffer rides out bursts while Python is busy (capped by net.core.rmem_max)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer_bytes)
            self._sock.bind((host, port))
        except OSError:
            self._sock.close()
            raise
        self.port: int = self._sock.getsockname()[1]
        """The bound port."""
        self.rejects = rejects or RejectCounter()
        self.senders: dict[tuple[str, int], SenderStats] = {}
        self._lock = threading.Lock()

    def receive(self, timeout_s: float) -> Datagram | None:
        """Wait up to ``timeout_s`` (s) for one datagram; None on timeout or a rejected one."""
        self._sock.settimeout(max(timeout_s, 1e-6))
        try:
            data, addr = self._sock.recvfrom(MAX_DATAGRAM_BYTES + 1)
        except (TimeoutError, socket.timeout):
            return None
        sender = (str(addr[0]), int(addr[1]))
        try:
            env = decode("udp_envelope", data, MAX_DATAGRAM_BYTES)
        except MessageError as exc:
            self.rejects.reject(f"udp/{sender[0]}:{sender[1]}", exc)
            return None
        now = time.time()
        with self._lock:
            stats = self.senders.get(sender)
            if stats is None:
                stats = self.senders[sender] = SenderStats(first_wall_s=now)
            stats.received += 1
            stats.last_wall_s = now
            order = stats.accept(env["seq"])
        return Datagram(sender, env["seq"], env["wall_time_s"], env["kind"], env["msg"], order)

    def run(self, duration_s: float, on_datagram: Callable[[Datagram], None] | None = None,
            stop: threading.Event | None = None) -> int:
        """Receive for ``duration_s`` wall seconds (or until ``stop`` is set); return the count."""
        end = time.monotonic() + duration_s
        n = 0
        while stop is None or not stop.is_set():
            left = end - time.monotonic()
            if left <= 0:
                break
            dg = self.receive(min(left, 0.1))
            if dg is not None:
                n += 1
                if on_datagram is not None:
                    on_datagram(dg)
        return n

    def summary(self) -> dict[str, Any]:
        """Per-sender statistics and rejection counts, JSON-friendly."""
        with self._lock:
            senders = {f"{h}:{p}": s.as_dict() for (h, p), s in self.senders.items()}
        return {"port": self.port, "senders": senders, "rejected": self.rejects.by_problem()}


def datagram_json(dg: Datagram) -> str:
    """One JSON line for ``naza monitor --json``."""
    return json.dumps({"sender": f"{dg.sender[0]}:{dg.sender[1]}", "seq": dg.seq, "wall_time_s": dg.wall_time_s,
                       "kind": dg.kind, "order": dg.order, "msg": dg.msg}, separators=(",", ":"))
