"""Zenoh sessions: a typed configuration, safe defaults, and a decoding subscriber callback.

Defaults keep everything on the loopback interface: a peer or router listens on
``tcp/127.0.0.1:7447`` unless told otherwise, multicast scouting is off, and the listen
endpoints are always written into the Zenoh config (Zenoh's own default listens on every
interface). A node that connects to another one listens on ``tcp/127.0.0.1:0`` (an ephemeral
loopback port), so that the peers it learns of by gossip can reach it directly.

A secured session (:attr:`SessionConfig.security`, :mod:`comms.security`) uses ``tls/`` for every
endpoint (the defaults become ``tls/127.0.0.1:7447`` and ``tls/127.0.0.1:0``), mutual TLS with
the robot's CA and Zenoh's access control by role. Listening on an address other machines can
reach without it logs a warning naming the endpoint, unless :attr:`SessionConfig.insecure`.

Usage::

    conf = SessionConfig(connect=("tcp/127.0.0.1:7447",))
    with open_session(conf) as session:
        ...
"""

from __future__ import annotations

import json
import logging
import re
import socket
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import zenoh

from comms.keys import DEFAULT_ROBOT, Keys, validate_name
from comms.schema import MAX_PAYLOAD_BYTES, MessageError, RejectCounter, decode
from comms.security import SecurityConfig, insecure_listen_warnings

log = logging.getLogger(__name__)

DEFAULT_PORT: int = 7447
"""Zenoh's usual port, where the robot's host node listens."""

DEFAULT_LISTEN: str = f"tcp/127.0.0.1:{DEFAULT_PORT}"
"""Listen endpoint of a peer or router when none is given."""

DEFAULT_CONNECT: str = DEFAULT_LISTEN
"""Endpoint the command-line tools connect to when none is given."""

EPHEMERAL_LISTEN: str = "tcp/127.0.0.1:0"
"""Listen endpoint of a node that connects to another one (any free loopback port)."""

SECURE_PROTOCOL: str = "tls"
"""The protocol of every endpoint of a secured session."""

REAL_TIME_QUEUE_BATCHES: int = 16
"""Batches of a link's real-time transmission queue (Zenoh's default: 2, its maximum: 16). Every
lockstep message is express (sent alone, one batch each), so with two batches the third message of
a tick's burst waits for the link to send the first one back (or is dropped after 1 ms)."""

PROTOCOLS: tuple[str, ...] = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
"""Endpoint protocols accepted (``<protocol>/<address>``)."""

MODES: tuple[str, ...] = ("peer", "client", "router")
"""Zenoh session modes."""

_HOST_PORT = re.compile(r"^(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9.\-_]+):(\d{1,5})$")


class EndpointError(ValueError):
    """An endpoint string is not ``<protocol>/<host>:<port>`` with a known protocol."""


class SessionConfigError(ValueError):
    """A session configuration is inconsistent."""


class SessionError(ConnectionError):
    """Zenoh could not open the session (port in use, nothing to connect to, ...)."""


def validate_endpoint(endpoint: object, purpose: str = "listen") -> str:
    """Check an endpoint such as ``tcp/127.0.0.1:7447``.

    Args:
        endpoint: the endpoint string.
        purpose: ``"listen"`` (port 0 allowed: any free port) or ``"connect"``.

    Returns:
        The endpoint, unchanged.

    Raises:
        EndpointError: unknown protocol, missing address, bad port; the message quotes it.
    """
    if not isinstance(endpoint, str):
        raise EndpointError(f"{purpose} endpoint must be a string, got {endpoint!r}")
    proto, sep, rest = endpoint.partition("/")
    if not sep or proto not in PROTOCOLS:
        raise EndpointError(
            f"{purpose} endpoint {endpoint!r} must start with one of "
            f"{', '.join(p + '/' for p in PROTOCOLS)} (e.g. tcp/127.0.0.1:{DEFAULT_PORT})"
        )
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    if not address:
        raise EndpointError(f"{purpose} endpoint {endpoint!r} has no address after {proto}/")
    if proto == "unixsock-stream":
        return endpoint
    m = _HOST_PORT.match(address)
    if m is None:
        raise EndpointError(f"{purpose} endpoint {endpoint!r}: address {address!r} must be <host>:<port>")
    port = int(m.group(2))
    lowest = 0 if purpose == "listen" else 1
    if not lowest <= port <= 65535:
        raise EndpointError(f"{purpose} endpoint {endpoint!r}: port {port} outside {lowest}..65535")
    return endpoint


def with_protocol(endpoint: str, protocol: str) -> str:
    """``endpoint`` with its protocol replaced (``tcp/127.0.0.1:7447`` -> ``tls/127.0.0.1:7447``)."""
    return f"{protocol}/{endpoint.partition('/')[2]}"


def _endpoints(value: object, purpose: str) -> tuple[str, ...]:
    if isinstance(value, str):
        raise SessionConfigError(f"{purpose} endpoints must be a sequence of strings, got the string {value!r}")
    if not isinstance(value, Sequence):
        raise SessionConfigError(f"{purpose} endpoints must be a sequence of strings, got {value!r}")
    return tuple(validate_endpoint(e, purpose) for e in value)


@dataclass(frozen=True)
class SessionConfig:
    """How one node opens its Zenoh session.

    Raises:
        EndpointError: an endpoint is malformed.
        SessionConfigError: unknown mode, a client asked to listen, or a client with nothing
            to connect to.
    """

    mode: str = "peer"
    """"peer" (default), "client" (connects to a peer or router, never listens) or "router"."""
    listen: tuple[str, ...] | None = None
    """Listen endpoints; None: ``tcp/127.0.0.1:7447`` for a peer or router that connects to
    nothing, ``tcp/127.0.0.1:0`` for one that connects, none for a client."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to."""
    multicast_scouting: bool = False
    """Discover peers by UDP multicast (off: only the connect endpoints and gossip)."""
    robot: str = DEFAULT_ROBOT
    """Robot name, the second chunk of every key."""
    lease_ms: int | None = None
    """Transport lease (ms): how long a silent, not closed, link survives (a hung process);
    None keeps Zenoh's default (10 s). A killed process closes its links at once."""
    security: SecurityConfig | None = None
    """TLS identity and access rules (:mod:`comms.security`); None: plain links. Every endpoint
    of a secured session is ``tls/``, and a ``tls/`` endpoint needs one."""
    insecure: bool = False
    """Listen on a non-loopback endpoint without TLS and without a warning (a trusted network)."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise SessionConfigError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.listen is not None:
            object.__setattr__(self, "listen", _endpoints(self.listen, "listen"))
        object.__setattr__(self, "connect", _endpoints(self.connect, "connect"))
        if not isinstance(self.multicast_scouting, bool):
            raise SessionConfigError(f"multicast_scouting must be a bool, got {self.multicast_scouting!r}")
        validate_name(self.robot, "robot name")
        if self.mode == "client":
            if self.listen:
                raise SessionConfigError(f"a client does not listen; got listen endpoints {list(self.listen)}")
            if not self.connect and not self.multicast_scouting:
                raise SessionConfigError("a client needs a connect endpoint (or multicast scouting)")
        if self.lease_ms is not None and (
            not isinstance(self.lease_ms, int) or isinstance(self.lease_ms, bool) or self.lease_ms < 100
        ):
            raise SessionConfigError(f"lease_ms must be an integer >= 100 or None, got {self.lease_ms!r}")
        if self.security is not None and not isinstance(self.security, SecurityConfig):
            raise SessionConfigError(f"security must be a SecurityConfig or None, got {self.security!r}")
        for ep in (*(self.listen or ()), *self.connect):
            secure_ep = ep.partition("/")[0] == SECURE_PROTOCOL
            if self.security is not None and not secure_ep:
                raise SessionConfigError(f"endpoint {ep!r} is not {SECURE_PROTOCOL}/: a secured session uses "
                                         f"{SECURE_PROTOCOL}/ on every link "
                                         f"(e.g. {with_protocol(ep, SECURE_PROTOCOL)})")
            if self.security is None and secure_ep:
                raise SessionConfigError(f"endpoint {ep!r} needs a certificate: pass --secure DIR (naza certs)")

    @property
    def secure(self) -> bool:
        """Whether every link is TLS with mutual authentication and the robot's access rules."""
        return self.security is not None

    def listen_warnings(self) -> list[str]:
        """Warnings for plain listen endpoints other machines may reach (none when secure or insecure)."""
        if self.secure or self.insecure:
            return []
        return insecure_listen_warnings(self.listen_endpoints)

    @property
    def keys(self) -> Keys:
        """The key builder of :attr:`robot`."""
        return Keys(self.robot)

    @property
    def listen_endpoints(self) -> tuple[str, ...]:
        """The listen endpoints actually used (defaults resolved)."""
        if self.listen is not None:
            return self.listen
        if self.mode == "client":
            return ()
        ep = EPHEMERAL_LISTEN if self.connect else DEFAULT_LISTEN
        return (with_protocol(ep, SECURE_PROTOCOL) if self.secure else ep,)

    def to_zenoh(self) -> zenoh.Config:
        """The :class:`zenoh.Config` of this configuration (listen endpoints always explicit)."""
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen_endpoints)))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        conf.insert_json5("transport/link/tx/queue/size/real_time", json.dumps(REAL_TIME_QUEUE_BATCHES))
        if self.lease_ms is not None:
            conf.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        if self.security is not None:
            conf.insert_json5("transport/link/tls", json.dumps(self.security.tls()))
            conf.insert_json5("access_control", json.dumps(self.security.access_control(self.keys.root)))
        return conf

    @classmethod
    def connecting_to(cls, *endpoints: str, robot: str = DEFAULT_ROBOT, mode: str = "peer",
                      lease_ms: int | None = None, security: SecurityConfig | None = None) -> SessionConfig:
        """A node that connects to ``endpoints`` (a peer listens on an ephemeral loopback port)."""
        return cls(mode=mode, connect=tuple(endpoints), robot=robot, lease_ms=lease_ms, security=security)

    @classmethod
    def listening_on(cls, *endpoints: str, robot: str = DEFAULT_ROBOT, mode: str = "peer",
                     lease_ms: int | None = None, security: SecurityConfig | None = None) -> SessionConfig:
        """A node that listens on ``endpoints`` and connects to nothing."""
        return cls(mode=mode, listen=tuple(endpoints), robot=robot, lease_ms=lease_ms, security=security)


def open_session(config: SessionConfig) -> zenoh.Session:
    """Open a Zenoh session (use it as a context manager, or close it).

    A plain session listening where other machines can reach it logs a warning per endpoint
    first (:meth:`SessionConfig.listen_warnings`; logging's last-resort handler prints it on
    stderr when the program configured none).

    Raises:
        SessionError: Zenoh refused (address in use, a client found nothing to connect to, a
            peer that refused this node's certificate or presented none, ...).
    """
    for text in config.listen_warnings():
        log.warning("%s", text)
    try:
        return zenoh.open(config.to_zenoh())
    except zenoh.ZError as exc:
        hint = ""
        if config.secure and config.connect:
            hint = (f" (secured as {config.security.name!r}: the peer may have refused this certificate, or "
                    "presented one this node's CA did not sign)")
        raise SessionError(
            f"cannot open a zenoh {config.mode} session (listen {list(config.listen_endpoints)}, "
            f"connect {list(config.connect)}): {exc}{hint}"
        ) from exc


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A ``tcp/<host>:<port>`` endpoint on a port that was free a moment ago (for tests).

    The port is found by binding a socket to port 0 and closing it: another process may take
    it in between, which is unlikely on a test machine.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port = sock.getsockname()[1]
    return f"tcp/{host}:{port}"


def undeclare_all(entities: Iterable[Any]) -> None:
    """Undeclare each Zenoh entity (publisher, subscriber, queryable, liveliness token) in turn.

    A ``zenoh.ZError`` is passed over: it means the session is already closed, and with it
    every entity is gone anyway.
    """
    for entity in entities:
        try:
            entity.undeclare()
        except zenoh.ZError:
            pass


def decoding_callback(
    kind: str,
    handler: Callable[[str, dict[str, Any]], None],
    rejects: RejectCounter,
    max_bytes: int = MAX_PAYLOAD_BYTES,
    decoder: Callable[[bytes], dict[str, Any]] | None = None,
) -> Callable[[zenoh.Sample], None]:
    """A subscriber callback that decodes ``kind`` messages and never raises into Zenoh.

    Malformed payloads are counted in ``rejects`` by their problem; an exception of the
    handler itself is counted as ``handler`` (and logged once per key).

    Args:
        kind: message kind expected on the subscribed keys.
        handler: called as ``handler(key, fields)`` for every valid message.
        rejects: the rejection counter.
        max_bytes: largest accepted payload (bytes).
        decoder: decodes a payload as ``comms.schema.decode(kind, payload, max_bytes)`` does
            (same verdicts; :func:`comms.wire.lockstep_callback` passes its fast codec).
    """
    if decoder is None:
        def decoder(payload: bytes) -> dict[str, Any]:
            return decode(kind, payload, max_bytes)

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            msg = decoder(sample.payload.to_bytes())
        except MessageError as exc:
            rejects.reject(key, exc)
            return
        except Exception as exc:  # noqa: BLE001 - a callback must never raise into zenoh
            rejects.record(key, "payload", f"{type(exc).__name__}: {exc}")
            return
        try:
            handler(key, msg)
        except Exception as exc:  # noqa: BLE001 - a callback must never raise into zenoh
            rejects.record(key, "handler", f"{type(exc).__name__}: {exc}")
            log.debug("handler failed on %s", key, exc_info=True)

    return on_sample
