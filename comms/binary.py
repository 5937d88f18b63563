"""The lockstep's binary wire form: every field of a :class:`comms.schema.MessageSpec` packed flat.

A lockstep tick sends readings, the plant state, targets and commands: numbers, mostly arrays of
float64. As JSON each message cost 20-120 us of Python to encode or decode (the shortest repr of
every float, a check of every element): the five messages of a grouped tick, built, encoded,
decoded and unpacked, took 333-366 us of CPU, on the barrier's path. Packed flat from the spec
and checked with numpy against the same :class:`comms.schema.Field` limits (lengths, finiteness,
bounds, choices), they take 146-164 us (``python bench/distributed.py --codec-work --no-run``,
hot loop).

Layout of a payload (``<`` little-endian, no padding), built once per kind from its spec so that
a message is one ``struct`` call for its fixed part and one numpy array for all of its floats:

* the fixed part: ``b"NZB"``, the kind's code (``u8``, its index in :data:`BINARY_KINDS`), the
  spec's version (``u8``); one ``u16`` element count per array field and one ``u8`` flag per
  nullable field (0: null, 1: given), in wire order; then every scalar field in wire order
  (``float`` ``f8``, ``int`` ``i8``, ``bool`` ``u8`` 0 or 1);
* the elements of every ``float[]`` field, one after the other in wire order (``f8``), then of
  every ``int[]`` field (``i8``), then of every ``bool[]`` field (``u8`` 0 or 1);
* every string, in wire order (a ``str`` field, then each element of a ``str[]`` field): ``u16``
  byte count and UTF-8;
* nothing after the last string.

Floats travel as their IEEE 754 bits, so a record survives the trip bit for bit (as it does
through JSON's shortest repr). A payload that does not start with the header is decoded as JSON
by the schema (:class:`comms.wire.FastCodec`, exactly :func:`comms.schema.decode`'s verdict): a
lockstep key accepts both forms, and a malformed payload of either is refused and counted by its
problem (``size``, ``schema``, ``version``, ``length``, ``extra``, ``type``, ``nonfinite``,
``range``, ``choice``; a payload cut short is ``length`` of the field it cuts).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from comms.schema import MAX_PAYLOAD_BYTES, MESSAGES, Field, MessageError, validate

MAGIC = b"NZB"
"""First bytes of every binary payload (never the start of a JSON text)."""

BINARY_KINDS: tuple[str, ...] = ("leg_sensors", "leg_cmd", "leg_target", "plant_state", "host_cmd",
                                 "group_sensors", "group_cmd", "legs_target")
"""The kinds with a binary form (the lockstep's per-tick messages); index = the kind's code on the wire."""

_U16 = struct.Struct("<H")
_MAX_COUNT = 0xFFFF


class BinaryCodec:
    """Encode and decode one lockstep kind in the binary form (see the module docstring).

    :meth:`encode` takes the fields as :func:`comms.schema.encode` does (numpy arrays, lists,
    Python or numpy scalars) and raises the schema's own :class:`comms.schema.MessageError` for a
    message the schema refuses. :meth:`decode` returns the fields: float arrays as read-only
    float64 numpy arrays, int, bool and str arrays as lists, scalars as Python values.

    Args:
        kind: one of :data:`BINARY_KINDS`.
        max_bytes: largest payload :meth:`decode` accepts (bytes).
        json_decode: how a payload that is not binary is decoded (default the schema's
            :func:`comms.schema.decode`; :func:`comms.wire.codec` passes the same verdict, faster).
    """

    def __init__(self, kind: str, max_bytes: int = MAX_PAYLOAD_BYTES,
                 json_decode: Callable[[bytes], dict[str, Any]] | None = None) -> None:
        if kind not in BINARY_KINDS:
            raise ValueError(f"{kind!r} has no binary form (kinds with one: {list(BINARY_KINDS)})")
        self.kind = kind
        spec = MESSAGES[kind]
        self.spec = spec
        self.max_bytes = int(max_bytes)
        if json_decode is None:
            from comms.schema import decode as schema_decode

            def json_decode(payload: bytes) -> dict[str, Any]:
                return schema_decode(kind, payload, self.max_bytes)
        self._json_decode = json_decode
        self.normalised = 0
        """Messages :meth:`encode` had the schema check or normalise (not plain: e.g. numpy scalars,
        integers in float fields); the lockstep's own messages never need it."""
        fields = spec.fields
        for f in fields:
            if f.type == "object" or (f.type not in (*_SCALAR, "str")
                                      and not (f.type.endswith("[]") and f.type[:-2] in _ARRAY)):
                raise ValueError(f"{kind}: field {f.name!r} of type {f.type!r}: no binary form")
            if f.nullable and f.type != "float[]":
                # the layout has a null flag only where decode reads it: float arrays
                raise ValueError(f"{kind}: nullable field {f.name!r} of type {f.type!r}: no binary form "
                                 f"(only float[] fields may be null)")
        self._fields = fields
        self._names = tuple(f.name for f in fields)
        self._arrays = tuple(f for f in fields if f.type.endswith("[]"))
        self._nullable = tuple(f for f in fields if f.nullable)
        self._scalars = tuple(f for f in fields if f.type in ("float", "int", "bool"))
        self._by_elem = {e: tuple(f for f in self._arrays if f.type[:-2] == e) for e in _ARRAY}
        self._strings = tuple(f for f in fields if f.type in ("str", "str[]"))
        self._code = BINARY_KINDS.index(kind)
        self._fixed = struct.Struct("<3sBB" + "H" * len(self._arrays) + "B" * len(self._nullable)
                                    + "".join(_SCALAR[f.type] for f in self._scalars))
        self._bounded_floats = tuple(f for f in self._by_elem["float"]
                                     if f.minimum is not None or f.maximum is not None)

    # encode ------------------------------------------------------------------------------
    def encode(self, message: Mapping[str, Any]) -> bytes:
        """The binary payload of ``message``.

        Raises:
            MessageError: the message does not match its schema (the schema's error).
        """
        payload = self._pack(message)
        if payload is None:
            # something unusual (a wrong type, a bad value, a missing or extra field, an integer in
            # a float field...): the schema says what is wrong, or normalises what it accepts
            fields = validate(self.kind, message)
            self.normalised += 1
            payload = self._pack(fields)
            if payload is None:  # pragma: no cover - the checks below are the schema's
                raise MessageError(self.kind, "", "type", "the schema accepts the message, the binary form does not")
        return payload

    def _pack(self, message: Mapping[str, Any]) -> bytes | None:
        if len(message) != len(self._names):
            return None
        try:
            return self._pack_fields(message)
        except (KeyError, TypeError, ValueError, OverflowError, struct.error):
            return None

    def _pack_fields(self, message: Mapping[str, Any]) -> bytes | None:
        counts: list[int] = []
        values: dict[str, Any] = {}
        for f in self._arrays:
            v = message[f.name]
            if v is None:
                if not f.nullable:
                    return None
                counts.append(0)
                values[f.name] = None
                continue
            elem = f.type[:-2]
            if elem == "float":
                if type(v) is np.ndarray:
                    if v.dtype != np.float64 or v.ndim != 1:
                        return None
                elif type(v) is list and all(type(x) is float for x in v):
                    v = np.array(v, dtype=np.float64)
                else:
                    return None
            elif type(v) is not list or not all(type(x) is _PY[elem] for x in v):
                return None
            n = len(v)
            if not ((f.length is None or n == f.length) and f.min_length <= n <= f.max_length and n <= _MAX_COUNT):
                return None
            counts.append(n)
            values[f.name] = v
        flags = [0 if message[f.name] is None else 1 for f in self._nullable]
        scalars = []
        for f in self._scalars:
            v = message[f.name]
            if type(v) is not _PY[f.type]:
                return None
            if f.type == "float" and not math.isfinite(v):
                return None
            if (f.minimum is not None and v < f.minimum) or (f.maximum is not None and v > f.maximum):
                return None
            scalars.append(v)
        parts = [self._fixed.pack(MAGIC, self._code, self.spec.version, *counts, *flags, *scalars)]
        floats = [values[f.name] for f in self._by_elem["float"] if values[f.name] is not None]
        if floats:
            block = np.concatenate(floats) if len(floats) > 1 else floats[0]
            if not np.isfinite(block).all():
                return None
            for f in self._bounded_floats:
                a = values[f.name]
                if a is not None and a.size and ((f.minimum is not None and a.min() < f.minimum)
                                                 or (f.maximum is not None and a.max() > f.maximum)):
                    return None
            parts.append(block.astype("<f8", copy=False).tobytes())
        for f in self._by_elem["int"]:
            v = values[f.name]
            if v:
                if (f.minimum is not None and min(v) < f.minimum) or (f.maximum is not None and max(v) > f.maximum):
                    return None
                parts.append(struct.pack(f"<{len(v)}q", *v))
        for f in self._by_elem["bool"]:
            if values[f.name]:
                parts.append(bytes(values[f.name]))
        for f in self._strings:
            texts = [message[f.name]] if f.type == "str" else values[f.name]
            for t in texts:
                if type(t) is not str or (f.choices is not None and t not in f.choices):
                    return None
                if f.type == "str" and not f.min_length <= len(t) <= f.max_length:
                    return None
                b = t.encode("utf-8")
                parts.append(_U16.pack(len(b)))
                parts.append(b)
        return b"".join(parts)

    # decode ------------------------------------------------------------------------------
    def decode(self, payload: bytes | bytearray | memoryview) -> dict[str, Any]:
        """The fields of a payload (binary, or JSON as :func:`comms.schema.decode` takes it).

        Raises:
            MessageError: the payload is refused (its problem and field named).
        """
        data = bytes(payload)
        size = len(data)
        if size > self.max_bytes:
            raise MessageError(self.kind, "", "size", f"{size} bytes exceed the limit of {self.max_bytes} bytes")
        if data[:3] != MAGIC:
            return self._json_decode(data)
        kind = self.kind
        if size < 5:
            raise MessageError(kind, "", "length", f"{size} bytes: shorter than the binary header")
        code, version = data[3], data[4]
        if code != self._code:
            other = BINARY_KINDS[code] if code < len(BINARY_KINDS) else f"code {code}"
            raise MessageError(kind, "schema", "schema", f"expected {kind!r}, got {other!r} (binary)")
        if version != self.spec.version:
            raise MessageError(kind, "v", "version", f"expected version {self.spec.version}, got {version}")
        if size < self._fixed.size:
            raise MessageError(kind, "", "length", f"{size} bytes: shorter than the fixed part "
                               f"({self._fixed.size} bytes)")
        vals = self._fixed.unpack_from(data, 0)
        na, nn = len(self._arrays), len(self._nullable)
        counts = dict(zip((f.name for f in self._arrays), vals[3:3 + na], strict=True))
        given = dict(zip((f.name for f in self._nullable), vals[3 + na:3 + na + nn], strict=True))
        out: dict[str, Any] = {}
        for f, v in zip(self._scalars, vals[3 + na + nn:], strict=True):
            if f.type == "bool":
                if v > 1:
                    raise MessageError(kind, f.name, "type", f"bool byte {v}, expected 0 or 1")
                v = v == 1
            elif f.type == "float" and not math.isfinite(v):
                raise MessageError(kind, f.name, "nonfinite", f"{v!r} is not a finite number")
            else:
                _check_bounds(kind, f, f.name, v)
            out[f.name] = v
        for f in self._arrays:
            n = counts[f.name]
            if f.nullable:
                flag = given[f.name]
                if flag > 1:
                    raise MessageError(kind, f.name, "type", f"null flag {flag}, expected 0 or 1")
                if flag == 0:
                    if n:
                        raise MessageError(kind, f.name, "length", f"a null field with {n} elements")
                    out[f.name] = None
                    continue
            if f.length is not None and n != f.length:
                raise MessageError(kind, f.name, "length", f"expected {f.length} elements, got {n}")
            if not f.min_length <= n <= f.max_length:
                raise MessageError(kind, f.name, "length", f"expected {f.min_length}..{f.max_length} elements, got {n}")
        pos = self._fixed.size
        # every float array: one block, one finiteness check
        floats = [f for f in self._by_elem["float"] if f.name not in out]
        nf = sum(counts[f.name] for f in floats)
        if floats:
            if pos + 8 * nf > size:
                raise MessageError(kind, floats[0].name, "length", f"the payload ends inside the float arrays "
                                   f"({size} bytes)")
            block = np.frombuffer(data, dtype="<f8", count=nf, offset=pos)
            pos += 8 * nf
            finite = np.isfinite(block).all()
            k = 0
            for f in floats:
                n = counts[f.name]
                a = block[k:k + n]
                if not finite and not np.isfinite(a).all():
                    j = int(np.flatnonzero(~np.isfinite(a))[0])
                    raise MessageError(kind, f"{f.name}[{j}]", "nonfinite", f"{a[j]!r} is not a finite number")
                if (f.minimum is not None or f.maximum is not None) and n:
                    for j in np.flatnonzero((a < f.minimum if f.minimum is not None else False)
                                            | (a > f.maximum if f.maximum is not None else False))[:1]:
                        _check_bounds(kind, f, f"{f.name}[{int(j)}]", float(a[j]))
                out[f.name] = a
                k += n
        for f in self._by_elem["int"]:
            n = counts[f.name]
            if pos + 8 * n > size:
                raise MessageError(kind, f.name, "length", f"the payload ends inside the field ({size} bytes)")
            values = np.frombuffer(data, dtype="<i8", count=n, offset=pos).tolist()
            pos += 8 * n
            for j, x in enumerate(values):
                _check_bounds(kind, f, f"{f.name}[{j}]", x)
            out[f.name] = values
        for f in self._by_elem["bool"]:
            n = counts[f.name]
            if pos + n > size:
                raise MessageError(kind, f.name, "length", f"the payload ends inside the field ({size} bytes)")
            raw = data[pos:pos + n]
            pos += n
            if raw.strip(b"\x00\x01"):
                j = next(j for j, b in enumerate(raw) if b > 1)
                raise MessageError(kind, f"{f.name}[{j}]", "type", f"bool byte {raw[j]}, expected 0 or 1")
            out[f.name] = [b == 1 for b in raw]
        for f in self._strings:
            if f.type == "str":
                s, pos = _text(kind, f.name, data, pos)
                if not f.min_length <= len(s) <= f.max_length:
                    raise MessageError(kind, f.name, "length",
                                       f"string length {len(s)} outside {f.min_length}..{f.max_length}")
                if f.choices is not None and s not in f.choices:
                    raise MessageError(kind, f.name, "choice", f"{s!r} is not one of {list(f.choices)}")
                out[f.name] = s
                continue
            texts = []
            for j in range(counts[f.name]):
                s, pos = _text(kind, f"{f.name}[{j}]", data, pos)
                if f.choices is not None and s not in f.choices:
                    raise MessageError(kind, f"{f.name}[{j}]", "choice", f"{s!r} is not one of {list(f.choices)}")
                texts.append(s)
            out[f.name] = texts
        if pos != size:
            raise MessageError(kind, "", "extra", f"{size - pos} bytes after the last field")
        return {name: out[name] for name in self._names}


_SCALAR = {"float": "d", "int": "q", "bool": "B"}
_ARRAY = ("float", "int", "bool", "str")
_PY = {"float": float, "int": int, "bool": bool, "str": str}


def _check_bounds(kind: str, f: Field, where: str, x: float | int) -> None:
    if f.minimum is not None and x < f.minimum:
        raise MessageError(kind, where, "range", f"{x!r} below the minimum {f.minimum}")
    if f.maximum is not None and x > f.maximum:
        raise MessageError(kind, where, "range", f"{x!r} above the maximum {f.maximum}")


def _text(kind: str, where: str, data: bytes, pos: int) -> tuple[str, int]:
    """A ``u16`` byte count and that many bytes of UTF-8 at ``pos``; the position after them."""
    if pos + 2 > len(data):
        raise MessageError(kind, where, "length", f"the payload ends inside the field ({len(data)} bytes)")
    n = _U16.unpack_from(data, pos)[0]
    end = pos + 2 + n
    if end > len(data):
        raise MessageError(kind, where, "length", f"the payload ends inside the field ({len(data)} bytes)")
    try:
        return data[pos + 2:end].decode("utf-8"), end
    except UnicodeDecodeError:
        raise MessageError(kind, where, "type", "not UTF-8 text") from None


__all__ = ["BINARY_KINDS", "MAGIC", "BinaryCodec"]
