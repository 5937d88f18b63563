"""Robot status on Zenoh: body state, gait phase and leg status, published at a limited rate.

:class:`StatusPublisher` declares its publishers once and publishes at most ``rate_hz`` times
per second of the caller's (simulated) clock; :class:`StatusSubscriber` is the other side,
used by ``naza status``: it keeps the latest message per key, measures rates per key
(:class:`comms.rate.RateMeter`) and counts rejected payloads.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import zenoh

from comms.keys import Keys
from comms.presence import LivelinessWatch
from comms.rate import RateLimiter, RateMeter, RateStats
from comms.schema import MessageError, RejectCounter, encode, validate
from comms.session import decoding_callback, undeclare_all

JSON = zenoh.Encoding.APPLICATION_JSON

DEFAULT_STATUS_RATE_HZ: float = 100.0
"""Default status rate (Hz of the caller's clock)."""

__all__ = ["DEFAULT_STATUS_RATE_HZ", "RateMeter", "RateStats", "StatusPublisher", "StatusSubscriber"]


def leg_status_message(t_s: float, leg: int, sensors: Any, reference: Any, cmd: Any, deadline_misses: int,
                       qp_failures: int) -> dict[str, Any]:
    """The ``leg_status`` fields of one leg's last control step.

    Args:
        t_s: plant time (s).
        leg: leg index.
        sensors: its reading (``lengths_m``, ``rates_mps``).
        reference: its reference (a :class:`legs.interfaces.LegReference`), or None.
        cmd: its command (a :class:`legs.interfaces.LegCommand`).
        deadline_misses: its count of control steps longer than the control period.
        qp_failures: its count of fallback steps.
    """
    err: float | None = None
    est = getattr(cmd, "pose_estimate", None)
    if est is not None and reference is not None and reference.leg_velocity_mps is None:
        d = float(np.linalg.norm(np.asarray(est[:3], dtype=float) - np.asarray(reference.pose[:3], dtype=float)))
        err = d if math.isfinite(d) else None
    return {"t_s": float(t_s), "leg": int(leg), "lengths_m": np.asarray(sensors.lengths_m, dtype=float),
            "rates_mps": np.asarray(sensors.rates_mps, dtype=float),
            "thrust_n": np.asarray(cmd.thrust_n, dtype=float), "tracking_error_m": err,
            "solve_us": max(0.0, float(getattr(cmd, "solve_time_us", 0.0))),
            "mpc_status": str(getattr(cmd, "status", ""))[:128], "deadline_misses": int(deadline_misses),
            "qp_failures": int(qp_failures)}


class StatusPublisher:
    """Publishes body state, gait phase and leg status at a limited rate.

    Args:
        session: the publishing node's session.
        keys: key builder of the robot.
        n_legs: number of legs (from the robot model); leg status is accepted for 0..n_legs-1.
        rate_hz: largest rate per simulated second (Hz).

    Raises:
        ValueError: n_legs < 1 or a bad rate.
    """

    def __init__(self, session: zenoh.Session, keys: Keys, n_legs: int,
                 rate_hz: float = DEFAULT_STATUS_RATE_HZ) -> None:
        if not isinstance(n_legs, int) or isinstance(n_legs, bool) or n_legs < 1:
            raise ValueError(f"n_legs must be an integer >= 1, got {n_legs!r}")
        self.keys = keys
        self.n_legs = n_legs
        self.limiter = RateLimiter(rate_hz)
        self._body = session.declare_publisher(keys.body_state, encoding=JSON)
        self._gait = session.declare_publisher(keys.gait_phase, encoding=JSON)
        self._legs = [session.declare_publisher(keys.leg_status(i), encoding=JSON) for i in range(n_legs)]
        self.published = 0
        """Messages sent so far."""

    def due(self, t_s: float) -> bool:
        """Would :meth:`publish` at ``t_s`` (s) send? Lets the caller skip building messages."""
        return self.limiter.is_due(t_s)

    def publish(
        self,
        t_s: float,
        body: Mapping[str, Any] | None = None,
        gait: Mapping[str, Any] | None = None,
        legs: Sequence[Mapping[str, Any]] = (),
        force: bool = False,
    ) -> bool:
        """Publish the given messages if the rate allows at ``t_s``.

        Every message is validated first (nothing is sent when one is invalid).

        Args:
            t_s: the caller's clock (s).
            body: a ``body_state`` message.
            gait: a ``gait_phase`` message.
            legs: ``leg_status`` messages; each goes to the key of its ``leg`` field.
            force: publish even if not due (the rate slot is still consumed).

        Returns:
            True when sent.

        Raises:
            MessageError: a message does not match its schema, or a leg index >= n_legs.
        """
        if not self.limiter.take(t_s) and not force:
            return False
        out: list[tuple[zenoh.Publisher, bytes]] = []
        if body is not None:
            out.append((self._body, encode("body_state", body)))
        if gait is not None:
            out.append((self._gait, encode("gait_phase", gait)))
        for msg in legs:
            fields = validate("leg_status", msg)
            leg = fields["leg"]
            if leg >= self.n_legs:
                raise MessageError("leg_status", "leg", "range", f"leg {leg} >= n_legs {self.n_legs}")
            out.append((self._legs[leg], encode("leg_status", fields)))
        for pub, payload in out:
            pub.put(payload, encoding=JSON)
        self.published += len(out)
        return True

    def close(self) -> None:
        """Undeclare the publishers."""
        undeclare_all((self._body, self._gait, *self._legs))


class StatusSubscriber:
    """Receives the status topics of one robot; thread-safe.

    Subscribes to body state, gait phase, every leg's status and every node's health, and
    watches the liveliness tokens.

    Args:
        session: the monitor's session.
        keys: key builder of the robot.
        on_message: called as ``on_message(key, kind, fields)`` on a Zenoh thread for each
            valid message (keep it short: hand the work to another thread).
        meter: rate meter to use (default: a new one).
        rejects: rejection counter to use (default: a new one).
    """

    def __init__(self, session: zenoh.Session, keys: Keys,
                 on_message: Callable[[str, str, dict[str, Any]], None] | None = None,
                 meter: RateMeter | None = None, rejects: RejectCounter | None = None) -> None:
        self.keys = keys
        self.meter = meter or RateMeter()
        self.rejects = rejects or RejectCounter()
        self._on_message = on_message
        self._latest: dict[str, tuple[str, dict[str, Any]]] = {}
        self._cond = threading.Condition()
        self.received = 0
        """Valid messages received."""
        self._subs = [
            session.declare_subscriber(key, decoding_callback(kind, self._handler(kind), self.rejects))
            for kind, key in (("body_state", keys.body_state), ("gait_phase", keys.gait_phase),
                              ("leg_status", keys.any_leg_status), ("node_health", keys.any_node_health))
        ]
        self.liveliness = LivelinessWatch(session, keys)

    def _handler(self, kind: str) -> Callable[[str, dict[str, Any]], None]:
        def handle(key: str, msg: dict[str, Any]) -> None:
            self.meter.tick(key)
            with self._cond:
                self._latest[key] = (kind, msg)
                self.received += 1
                self._cond.notify_all()
            if self._on_message is not None:
                self._on_message(key, kind, msg)

        return handle

    def latest(self) -> dict[str, tuple[str, dict[str, Any]]]:
        """The last message per key: ``{key: (kind, fields)}`` (a copy)."""
        with self._cond:
            return dict(self._latest)

    def wait_for(self, count: int, timeout_s: float) -> bool:
        """Block until at least ``count`` valid messages arrived; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: self.received >= count, timeout_s)

    def wait_for_keys(self, keys: Sequence[str], timeout_s: float) -> bool:
        """Block until a message arrived on each of ``keys``; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: all(k in self._latest for k in keys), timeout_s)

    def close(self) -> None:
        """Undeclare the subscribers."""
        self.liveliness.close()
        undeclare_all(self._subs)
