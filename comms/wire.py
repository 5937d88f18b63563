"""The lockstep's hot path on Zenoh: how its per-tick messages are published and received.

Every lockstep message (readings, plant state, targets, commands) goes out on a publisher with
``priority=REAL_TIME``, ``express=True`` (sent at once, not batched with later messages) and
``congestion_control=BLOCK`` (never dropped), and
is received by a *direct* callback: zenoh-python runs a plain Python callable on a Python thread
of its own per subscriber, fed through a channel (``indirect``), so every message would cost a
thread wake-up and a hand-over of the GIL between those threads; a direct callback runs on the
Zenoh thread that read the message from its link. The lockstep's callbacks are short (decode,
store, notify; a leg node's control step) and never wait on Zenoh, which a direct callback must
not do.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from math import isfinite
from typing import Any

import numpy as np
import zenoh

from comms.binary import BINARY_KINDS, BinaryCodec
from comms.schema import MAX_PAYLOAD_BYTES, MESSAGES, Field, RejectCounter, decode, encode

JSON = zenoh.Encoding.APPLICATION_JSON
"""Encoding of a JSON payload (:mod:`comms.schema`: one JSON object)."""

BINARY = zenoh.Encoding.APPLICATION_OCTET_STREAM
"""Encoding of the lockstep's payloads (:mod:`comms.binary`)."""


def lockstep_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher for one lockstep key: binary (:mod:`comms.binary`), real-time priority, express, blocking.

    ``CongestionControl.BLOCK``: when the link's real-time queue is full, a put waits for a free
    batch instead of dropping the message after 1 ms (Zenoh's default, ``DROP``); a dropped
    reading or command would cost the tick a resend (``LockstepConfig.resend_s``). The session
    gives that queue :data:`comms.session.REAL_TIME_QUEUE_BATCHES` batches.
    """
    return session.declare_publisher(key, encoding=BINARY, priority=zenoh.Priority.REAL_TIME, express=True,
                                     congestion_control=zenoh.CongestionControl.BLOCK)


def direct(callback: Callable[[Any], None]) -> Any:
    """``callback`` run on the Zenoh thread that received the sample (no Python thread of its own)."""
    return zenoh.handlers.Callback(callback, indirect=False)


# ------------------------------------------------------------------------------------
# the codec of the hot path: the schema's own, with a fast lane for plainly valid messages
class FastCodec:
    """:func:`comms.schema.encode` / :func:`comms.schema.decode` of one message kind, faster.

    The schema's codec checks every field through generic code (about 25-50 us a message on
    this project's machine, twenty messages a tick). This one checks a message with a check
    built once from the same :class:`comms.schema.MessageSpec` (exact field set, types, lengths,
    finiteness, bounds, choices) and, when anything is unusual (an integer in a float field, a
    numpy scalar, a wrong type, a NaN, a bad length, an unknown field, malformed JSON...), hands
    the message to the schema's codec, which returns the same result or raises its precise
    :class:`comms.schema.MessageError`. So a payload is accepted or refused exactly as
    :func:`comms.schema.decode` would, with the same fields (tested on every kind, with every
    kind of bad payload), and :meth:`encode` returns :func:`comms.schema.encode`'s bytes.

    Args:
        kind: message kind (a key of :data:`comms.schema.MESSAGES`).
        max_bytes: largest payload :meth:`decode` accepts (bytes).
    """

    def __init__(self, kind: str, max_bytes: int = MAX_PAYLOAD_BYTES) -> None:
        spec = MESSAGES[kind]
        self.kind = kind
        self.spec = spec
        self.max_bytes = int(max_bytes)
        self._names = tuple(f.name for f in spec.fields)
        self._checks = tuple((f.name, _field_check(f)) for f in spec.fields)
        self._n_wire = len(spec.fields) + 2
        self._schema = spec.schema
        self._version = spec.version
        if any(check is None for _, check in self._checks):
            raise ValueError(f"{kind}: a field type without a fast check")

    def _plain_ok(self, obj: dict[str, Any]) -> bool:
        try:
            for name, check in self._checks:
                if not check(obj[name]):
                    return False
        except (KeyError, TypeError, ValueError):
            return False
        return True

    def decode(self, payload: bytes | bytearray | memoryview) -> dict[str, Any]:
        """The fields of a payload (no ``schema``/``v``), as :func:`comms.schema.decode` returns them.

        Raises:
            MessageError: what :func:`comms.schema.decode` raises for this payload.
        """
        if len(payload) <= self.max_bytes:
            try:
                obj = json.loads(bytes(payload).decode("utf-8"), parse_constant=_refuse_constant)
            except (UnicodeDecodeError, ValueError, RecursionError):
                obj = None
            if (type(obj) is dict and len(obj) == self._n_wire and obj.get("schema") == self._schema
                    and type(obj.get("v")) is int and obj["v"] == self._version and self._plain_ok(obj)):
                return {name: obj[name] for name in self._names}
        return decode(self.kind, payload, self.max_bytes)

    def encode(self, message: dict[str, Any]) -> bytes:
        """:func:`comms.schema.encode` of ``message`` (numpy arrays accepted), the same bytes.

        Raises:
            MessageError: the message does not match its schema.
        """
        if len(message) == len(self._names):
            try:
                wire: dict[str, Any] = {"schema": self._schema, "v": self._version}
                for name in self._names:
                    v = message[name]
                    wire[name] = v.tolist() if type(v) is np.ndarray else v
                if self._plain_ok(wire):
                    return json.dumps(wire, allow_nan=False, separators=(",", ":")).encode()
            except (KeyError, TypeError, ValueError):
                pass
        return encode(self.kind, message)


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"non-standard JSON constant {name}")


def _field_check(f: Field) -> Callable[[Any], bool] | None:
    """A predicate that is True only for a value the schema accepts unchanged (False: ask the schema)."""
    lo, hi, nullable = f.minimum, f.maximum, f.nullable

    def in_bounds(x: Any) -> bool:
        return (lo is None or x >= lo) and (hi is None or x <= hi)

    def scalar(ok: Callable[[Any], bool]) -> Callable[[Any], bool]:
        if nullable:
            return lambda v: v is None or ok(v)
        return ok

    t = f.type
    if t == "float":
        return scalar(lambda v: type(v) is float and isfinite(v) and in_bounds(v))
    if t == "int":
        return scalar(lambda v: type(v) is int and in_bounds(v))
    if t == "bool":
        return scalar(lambda v: type(v) is bool)
    if t == "str":
        choices, a, b = f.choices, f.min_length, f.max_length
        return scalar(lambda v: type(v) is str and a <= len(v) <= b and (choices is None or v in choices))
    if t == "object":
        return lambda v: False  # free-form: always the schema's own check
    if not t.endswith("[]"):
        return None
    elem = t[:-2]
    exact, a, b = f.length, f.min_length, f.max_length

    def sized(v: Any) -> bool:
        n = len(v)
        return (exact is None or n == exact) and a <= n <= b

    if elem == "float":
        bounded = lo is not None or hi is not None

        def ok_floats(v: Any) -> bool:
            return (type(v) is list and sized(v) and all(type(x) is float for x in v) and all(map(isfinite, v))
                    and (not bounded or all(map(in_bounds, v))))

        return scalar(ok_floats)
    if elem == "int":
        return scalar(lambda v: type(v) is list and sized(v) and all(type(x) is int for x in v)
                      and all(map(in_bounds, v)))
    if elem == "bool":
        return scalar(lambda v: type(v) is list and sized(v) and all(type(x) is bool for x in v))
    if elem == "str":
        choices = f.choices
        return scalar(lambda v: type(v) is list and sized(v)
                      and all(type(x) is str and (choices is None or x in choices) for x in v))
    return None


_CODECS: dict[str, FastCodec | BinaryCodec] = {}


def codec(kind: str) -> FastCodec | BinaryCodec:
    """The hot-path codec of ``kind`` (built once, default payload limit).

    A lockstep kind (:data:`comms.binary.BINARY_KINDS`) gets its :class:`comms.binary.BinaryCodec`:
    it encodes the binary form and decodes both forms (a payload that is not binary with this
    kind's :class:`FastCodec`, i.e. the schema's JSON verdict). Any other kind its :class:`FastCodec`.
    """
    c = _CODECS.get(kind)
    if c is None:
        c = _CODECS[kind] = (BinaryCodec(kind, json_decode=FastCodec(kind).decode) if kind in BINARY_KINDS
                             else FastCodec(kind))
    return c


def lockstep_callback(kind: str, handler: Callable[[str, dict[str, Any]], None],
                      rejects: RejectCounter) -> Callable[[zenoh.Sample], None]:
    """:func:`comms.session.decoding_callback` with the hot-path codec of ``kind`` (:func:`codec`).

    Decodes every ``kind`` message and calls ``handler(key, fields)``; never raises into Zenoh:
    a malformed payload is counted in ``rejects`` by its problem, an exception of the handler as
    ``handler``.
    """
    from comms.session import decoding_callback

    return decoding_callback(kind, handler, rejects, decoder=codec(kind).decode)
