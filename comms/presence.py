"""What every node shows of itself: a liveliness token, an info queryable, a health topic.

A :class:`NodePresence` declares, on the node's own session,

* the liveliness token ``naza/<robot>/alive/<name>`` (gone as soon as the session closes or
  its process dies: that is how a killed node is noticed);
* the queryable ``naza/<robot>/node/<name>/info`` answering a ``node_info`` message (the
  package version and the node's parameters);
* the publisher ``naza/<robot>/node/<name>/health`` (``node_health`` messages).

:func:`alive_nodes` and :func:`query_info` are the other side.
"""

from __future__ import annotations

import importlib.metadata
import logging
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import zenoh

from comms.keys import Keys, validate_name
from comms.schema import decode, encode
from comms.session import undeclare_all

log = logging.getLogger(__name__)

JSON = zenoh.Encoding.APPLICATION_JSON


def package_version() -> str:
    """Version of the installed ``bit-naza`` distribution ("0.0.0" when not installed)."""
    try:
        return importlib.metadata.version("bit-naza")
    except importlib.metadata.PackageNotFoundError:
        return "0.0.0"


class NodePresence:
    """Liveliness token, info queryable and health publisher of one node.

    Args:
        session: the node's own Zenoh session.
        keys: key builder of the robot.
        name: node name (one key chunk, validated).
        parameters: the node's parameters, a JSON-able mapping (SI units in the names); the
            info queryable answers them.

    Raises:
        KeyNameError: bad node name.
        MessageError: parameters are not JSON-able (NaN, non-string keys, ...).
    """

    def __init__(self, session: zenoh.Session, keys: Keys, name: str, parameters: Mapping[str, Any]) -> None:
        self.name = validate_name(name, "node name")
        self.keys = keys
        self.version = package_version()
        self._info = encode("node_info", {"node": self.name, "version": self.version,
                                          "parameters": dict(parameters)})
        self._info_key = keys.node_info(self.name)
        self._health = session.declare_publisher(keys.node_health(self.name), encoding=JSON)
        self._queryable = session.declare_queryable(self._info_key, self._on_query)
        self._token = session.liveliness().declare_token(keys.alive(self.name))
        self._closed = False
        self._lock = threading.Lock()

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            query.reply(self._info_key, self._info, encoding=JSON)
        except Exception:  # noqa: BLE001 - a callback must never raise into zenoh
            log.warning("node %s could not answer an info query", self.name, exc_info=True)

    def publish_health(self, t_s: float, state: str, detail: str = "") -> None:
        """Publish a ``node_health`` message.

        Args:
            t_s: the node's clock (simulated time when it runs on one) (s).
            state: one of :data:`comms.schema.HEALTH_STATES`.
            detail: free text (at most 1024 characters; longer is cut).

        Raises:
            MessageError: unknown state.
        """
        payload = encode("node_health", {"t_s": float(t_s), "node": self.name, "state": state,
                                         "detail": detail[:1024]})
        with self._lock:
            if not self._closed:
                self._health.put(payload, encoding=JSON)

    def close(self) -> None:
        """Withdraw the token and the queryable (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        undeclare_all((self._token, self._queryable, self._health))


def alive_nodes(session: zenoh.Session, keys: Keys, timeout_s: float = 1.0) -> list[str]:
    """Names of the nodes whose liveliness token is present, sorted.

    Collects for the whole ``timeout_s``: in peer mode, a new session reaches the peers it
    learns of by gossip (and their tokens) only some time after it opened.

    Args:
        session: any session of the network.
        keys: key builder of the robot.
        timeout_s: how long to collect (s).
    """
    watch = LivelinessWatch(session, keys)
    try:
        threading.Event().wait(timeout_s)  # collect for the whole window (there is no "all answered" event)
        return sorted(watch.alive)
    finally:
        watch.close()


def query_info(session: zenoh.Session, keys: Keys, name: str, timeout_s: float = 1.0) -> dict[str, Any]:
    """Ask node ``name`` for its ``node_info`` (version and parameters).

    Waits for the node's liveliness token first, then queries (again, until ``timeout_s``,
    when the query found no queryable yet: routes to a peer appear shortly after its token).

    Raises:
        TimeoutError: no valid reply within ``timeout_s`` (s), naming the node.
        MessageError: the reply does not match the node_info schema.
    """
    key = keys.node_info(name)
    end = time.monotonic() + timeout_s
    watch = LivelinessWatch(session, keys)
    pace = threading.Event()
    try:
        watch.wait_for({name}, timeout_s)
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            for reply in session.get(key, timeout=left):
                if reply.ok is not None:
                    return decode("node_info", reply.ok.payload.to_bytes())
            pace.wait(min(0.02, max(0.0, end - time.monotonic())))
    finally:
        watch.close()
    raise TimeoutError(f"node {name!r} did not answer on {key} within {timeout_s} s")


class LivelinessWatch:
    """Tracks which nodes are alive and calls back when one appears or disappears.

    Args:
        session: any session of the network.
        keys: key builder of the robot.
        on_change: called as ``on_change(name, alive)`` from a Zenoh thread (exceptions are
            logged, never raised into Zenoh).
    """

    def __init__(self, session: zenoh.Session, keys: Keys,
                 on_change: Callable[[str, bool], None] | None = None) -> None:
        self.keys = keys
        self._on_change = on_change
        self._alive: set[str] = set()
        self._cond = threading.Condition()
        self._sub = session.liveliness().declare_subscriber(keys.any_alive, self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        name = self.keys.node_of_alive(str(sample.key_expr))
        if name is None:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            if alive:
                self._alive.add(name)
            else:
                self._alive.discard(name)
            self._cond.notify_all()
        if self._on_change is not None:
            try:
                self._on_change(name, alive)
            except Exception:  # noqa: BLE001 - a callback must never raise into zenoh
                log.warning("liveliness callback failed for %s", name, exc_info=True)

    @property
    def alive(self) -> set[str]:
        """Names currently alive (a copy)."""
        with self._cond:
            return set(self._alive)

    def wait_for(self, names: set[str] | list[str], timeout_s: float) -> set[str]:
        """Block until every name in ``names`` is alive; return the ones still missing."""
        wanted = set(names)
        with self._cond:
            self._cond.wait_for(lambda: wanted <= self._alive, timeout_s)
            return wanted - self._alive

    def close(self) -> None:
        """Stop watching."""
        undeclare_all((self._sub,))
