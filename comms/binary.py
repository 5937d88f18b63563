"""The lockstep's binary wire form: every field of a :class:`comms.schema.MessageSpec` packed flat.

A lockstep tick sends readings, the plant state, targets and commands: numbers, mostly arrays of
float64. As JSON each of them cost 30-120 us of Python to encode or decode (the shortest repr of
every float, then a check of every element), 600 us per tick of the grouped run, on the path of
the barrier. Packed, a message is encoded and decoded in a few microseconds: every field in the
spec's order, little-endian, each array a count and its elements, checked with numpy (lengths,
finiteness, bounds, choices) against the same :class:`comms.schema.Field` limits as the JSON form.

Layout of a payload (``<`` little-endian, no padding):

* header: ``b"NZB"``, the kind's code (``u8``, its index in :data:`BINARY_KINDS`), the spec's
  version (``u8``);
* then each field in wire order: ``float`` ``f8``; ``int`` ``i8``; ``bool`` ``u8`` (0 or 1);
  ``str`` ``u16`` byte count and UTF-8; an array ``u16`` element count and the elements
  (``f8``, ``i8``, ``u8`` 0/1, or each string as above); a nullable field a ``u8`` flag first
  (0: null, 1: the value follows);
* nothing after the last field.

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

_U8 = struct.Struct("<B")
_U16 = struct.Struct("<H")
_F8 = struct.Struct("<d")
_I8 = struct.Struct("<q")
_HEADER = struct.Struct("<3sBB")
_MAX_COUNT = 0xFFFF


class _Cut(Exception):
    """The payload ended inside a field."""


class BinaryCodec:
    """Encode and decode one lockstep kind in the binary form (see the module docstring).

    :meth:`encode` takes the fields as :func:`comms.schema.encode` does (numpy arrays, lists,
    Python or numpy scalars) and raises the schema's own :class:`comms.schema.MessageError` for a
    message the schema refuses. :meth:`decode` returns the fields: float arrays as read-only
    float64 numpy arrays, int, bool and str arrays as lists, scalars as Python values.

    Args:
        kind: one of :data:`BINARY_KINDS`.
        max_bytes: largest payload :meth:`decode` accepts (bytes).
        json_decode: how a payload that is not binary is decoded (the schema's JSON verdict).
    """

    def __init__(self, kind: str, max_bytes: int = MAX_PAYLOAD_BYTES,
                 json_decode: Callable[[bytes], dict[str, Any]] | None = None) -> None:
        if kind not in BINARY_KINDS:
            raise ValueError(f"{kind!r} has no binary form (kinds with one: {list(BINARY_KINDS)})")
        self.kind = kind
        spec = MESSAGES[kind]
        self.spec = spec
        self.max_bytes = int(max_bytes)
        self._header = _HEADER.pack(MAGIC, BINARY_KINDS.index(kind), spec.version)
        if json_decode is None:
            from comms.schema import decode as schema_decode

            def json_decode(payload: bytes) -> dict[str, Any]:
                return schema_decode(kind, payload, self.max_bytes)
        self._json_decode = json_decode
        for f in spec.fields:
            if f.type == "object":
                raise ValueError(f"{kind}: field {f.name!r} is free-form (object): no binary form")
        self._fields = spec.fields
        self._names = frozenset(f.name for f in spec.fields)
        self._enc = tuple((f.name, _encoder(kind, f)) for f in spec.fields)
        self._dec = tuple((f.name, _decoder(kind, f)) for f in spec.fields)
        self.normalised = 0
        """Messages :meth:`encode` had the schema check or normalise (not plain: e.g. numpy scalars,
        integers in float fields); the lockstep's own messages should never need it."""

    # encode ------------------------------------------------------------------------------
    def encode(self, message: Mapping[str, Any]) -> bytes:
        """The binary payload of ``message``.

        Raises:
            MessageError: the message does not match its schema (the schema's error).
        """
        parts = self._pack(message)
        if parts is None:
            # something unusual (a wrong type, a bad value, a missing or extra field, an integer in
            # a float field...): the schema says what is wrong, or normalises what it accepts
            fields = validate(self.kind, message)
            self.normalised += 1
            parts = self._pack(fields)
            if parts is None:  # pragma: no cover - the checks below are the schema's
                raise MessageError(self.kind, "", "type", "the schema accepts the message, the binary form does not")
        return b"".join(parts)

    def _pack(self, message: Mapping[str, Any]) -> list[bytes] | None:
        if len(message) != len(self._enc):
            return None
        parts = [self._header]
        try:
            for name, enc in self._enc:
                if not enc(message[name], parts):
                    return None
        except (KeyError, TypeError, ValueError, OverflowError, struct.error):
            return None
        return parts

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
        if size < _HEADER.size:
            raise MessageError(self.kind, "", "length", f"{size} bytes: shorter than the binary header")
        _, code, version = _HEADER.unpack_from(data, 0)
        if code != self._header[3]:
            other = BINARY_KINDS[code] if code < len(BINARY_KINDS) else f"code {code}"
            raise MessageError(self.kind, "schema", "schema", f"expected {self.kind!r}, got {other!r} (binary)")
        if version != self.spec.version:
            raise MessageError(self.kind, "v", "version", f"expected version {self.spec.version}, got {version}")
        out: dict[str, Any] = {}
        pos = _HEADER.size
        name = ""
        try:
            for name, dec in self._dec:
                out[name], pos = dec(data, pos)
        except _Cut:
            raise MessageError(self.kind, name, "length", f"the payload ends inside the field ({size} bytes)") from None
        if pos != size:
            raise MessageError(self.kind, "", "extra", f"{size - pos} bytes after the last field")
        return out


# ------------------------------------------------------------------------------------
# per field: an encoder appending to a list of parts (False: ask the schema), a decoder
def _encoder(kind: str, f: Field) -> Callable[[Any, list[bytes]], bool]:
    lo, hi = f.minimum, f.maximum
    t = f.type
    if t == "float":
        def enc_float(v: Any, parts: list[bytes]) -> bool:
            if type(v) is not float or not math.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
                return False
            parts.append(_F8.pack(v))
            return True
        return _nullable(f, enc_float)
    if t == "int":
        def enc_int(v: Any, parts: list[bytes]) -> bool:
            if type(v) is not int or (lo is not None and v < lo) or (hi is not None and v > hi):
                return False
            parts.append(_I8.pack(v))
            return True
        return _nullable(f, enc_int)
    if t == "bool":
        def enc_bool(v: Any, parts: list[bytes]) -> bool:
            if type(v) is not bool:
                return False
            parts.append(b"\x01" if v else b"\x00")
            return True
        return _nullable(f, enc_bool)
    if t == "str":
        def enc_str(v: Any, parts: list[bytes]) -> bool:
            if type(v) is not str or not f.min_length <= len(v) <= f.max_length or (
                    f.choices is not None and v not in f.choices):
                return False
            b = v.encode("utf-8")
            parts.append(_U16.pack(len(b)))
            parts.append(b)
            return True
        return _nullable(f, enc_str)
    elem = t[:-2]
    exact, a, b = f.length, f.min_length, f.max_length

    def sized(n: int) -> bool:
        return (exact is None or n == exact) and a <= n <= b and n <= _MAX_COUNT

    if elem == "float":
        def enc_floats(v: Any, parts: list[bytes]) -> bool:
            if type(v) is np.ndarray:
                if v.dtype != np.float64 or v.ndim != 1:
                    return False
                arr = v
            elif type(v) is list:
                if not all(type(x) is float for x in v):
                    return False
                arr = np.array(v, dtype=np.float64)
            else:
                return False
            n = arr.size
            if not sized(n) or not np.isfinite(arr).all():
                return False
            if (lo is not None and n and arr.min() < lo) or (hi is not None and n and arr.max() > hi):
                return False
            parts.append(_U16.pack(n))
            parts.append(arr.astype("<f8", copy=False).tobytes())
            return True
        return _nullable(f, enc_floats)
    if elem == "int":
        def enc_ints(v: Any, parts: list[bytes]) -> bool:
            if type(v) is not list or not sized(len(v)) or not all(type(x) is int for x in v):
                return False
            if (lo is not None and any(x < lo for x in v)) or (hi is not None and any(x > hi for x in v)):
                return False
            parts.append(_U16.pack(len(v)))
            parts.append(struct.pack(f"<{len(v)}q", *v))
            return True
        return _nullable(f, enc_ints)
    if elem == "bool":
        def enc_bools(v: Any, parts: list[bytes]) -> bool:
            if type(v) is not list or not sized(len(v)) or not all(type(x) is bool for x in v):
                return False
            parts.append(_U16.pack(len(v)))
            parts.append(bytes(v))
            return True
        return _nullable(f, enc_bools)
    if elem == "str":
        choices = f.choices

        def enc_strs(v: Any, parts: list[bytes]) -> bool:
            if type(v) is not list or not sized(len(v)) or not all(
                    type(x) is str and (choices is None or x in choices) for x in v):
                return False
            parts.append(_U16.pack(len(v)))
            for x in v:
                bx = x.encode("utf-8")
                parts.append(_U16.pack(len(bx)))
                parts.append(bx)
            return True
        return _nullable(f, enc_strs)
    raise ValueError(f"{kind}: field {f.name!r} of type {t!r}: no binary form")


def _nullable(f: Field, enc: Callable[[Any, list[bytes]], bool]) -> Callable[[Any, list[bytes]], bool]:
    if not f.nullable:
        return enc

    def enc_or_null(v: Any, parts: list[bytes]) -> bool:
        if v is None:
            parts.append(b"\x00")
            return True
        parts.append(b"\x01")
        return enc(v, parts)
    return enc_or_null


Decoder = Callable[[bytes, int], tuple[Any, int]]


def _u16(data: bytes, pos: int) -> int:
    if pos + 2 > len(data):
        raise _Cut
    return _U16.unpack_from(data, pos)[0]


def _decoder(kind: str, f: Field) -> Decoder:
    name, lo, hi = f.name, f.minimum, f.maximum
    t = f.type

    def err(problem: str, detail: str, where: str = name) -> MessageError:
        return MessageError(kind, where, problem, detail)

    def check_number(x: float | int, where: str = name) -> None:
        if lo is not None and x < lo:
            raise err("range", f"{x!r} below the minimum {lo}", where)
        if hi is not None and x > hi:
            raise err("range", f"{x!r} above the maximum {hi}", where)

    def check_count(n: int) -> None:
        if f.length is not None and n != f.length:
            raise err("length", f"expected {f.length} elements, got {n}")
        if not f.min_length <= n <= f.max_length:
            raise err("length", f"expected {f.min_length}..{f.max_length} elements, got {n}")

    def text(data: bytes, pos: int, where: str = name) -> tuple[str, int]:
        n = _u16(data, pos)
        end = pos + 2 + n
        if end > len(data):
            raise _Cut
        try:
            return data[pos + 2:end].decode("utf-8"), end
        except UnicodeDecodeError:
            raise err("type", "not UTF-8 text", where) from None

    def flag(data: bytes, pos: int, what: str) -> bool:
        if pos >= len(data):
            raise _Cut
        b = data[pos]
        if b > 1:
            raise err("type", f"{what} byte {b}, expected 0 or 1")
        return b == 1

    dec: Decoder
    if t == "float":
        def dec(data: bytes, pos: int) -> tuple[Any, int]:
            if pos + 8 > len(data):
                raise _Cut
            x = _F8.unpack_from(data, pos)[0]
            if not math.isfinite(x):
                raise err("nonfinite", f"{x!r} is not a finite number")
            check_number(x)
            return x, pos + 8
    elif t == "int":
        def dec(data: bytes, pos: int) -> tuple[Any, int]:
            if pos + 8 > len(data):
                raise _Cut
            x = _I8.unpack_from(data, pos)[0]
            check_number(x)
            return x, pos + 8
    elif t == "bool":
        def dec(data: bytes, pos: int) -> tuple[Any, int]:
            return flag(data, pos, "a bool"), pos + 1
    elif t == "str":
        def dec(data: bytes, pos: int) -> tuple[Any, int]:
            s, end = text(data, pos)
            if not f.min_length <= len(s) <= f.max_length:
                raise err("length", f"string length {len(s)} outside {f.min_length}..{f.max_length}")
            if f.choices is not None and s not in f.choices:
                raise err("choice", f"{s!r} is not one of {list(f.choices)}")
            return s, end
    else:
        elem = t[:-2]
        if elem in ("float", "int"):
            dtype, width = ("<f8", 8) if elem == "float" else ("<i8", 8)
            floats = elem == "float"

            def dec(data: bytes, pos: int) -> tuple[Any, int]:
                n = _u16(data, pos)
                check_count(n)
                start = pos + 2
                end = start + width * n
                if end > len(data):
                    raise _Cut
                arr = np.frombuffer(data, dtype=dtype, count=n, offset=start)
                if floats:
                    if not np.isfinite(arr).all():
                        k = int(np.flatnonzero(~np.isfinite(arr))[0])
                        raise err("nonfinite", f"{arr[k]!r} is not a finite number", f"{name}[{k}]")
                    if (lo is not None or hi is not None) and n:
                        bad = np.flatnonzero((arr < lo if lo is not None else False) | (arr > hi if hi is not None
                                                                                         else False))
                        if bad.size:
                            check_number(float(arr[bad[0]]), f"{name}[{int(bad[0])}]")
                    return arr, end
                values = arr.tolist()
                for k, x in enumerate(values):
                    check_number(x, f"{name}[{k}]")
                return values, end
        elif elem == "bool":
            def dec(data: bytes, pos: int) -> tuple[Any, int]:
                n = _u16(data, pos)
                check_count(n)
                start = pos + 2
                end = start + n
                if end > len(data):
                    raise _Cut
                raw = data[start:end]
                if raw.strip(b"\x00\x01"):
                    k = next(k for k, b in enumerate(raw) if b > 1)
                    raise err("type", f"bool byte {raw[k]}, expected 0 or 1", f"{name}[{k}]")
                return [b == 1 for b in raw], end
        elif elem == "str":
            choices = f.choices

            def dec(data: bytes, pos: int) -> tuple[Any, int]:
                n = _u16(data, pos)
                check_count(n)
                pos += 2
                out = []
                for k in range(n):
                    s, pos = text(data, pos, f"{name}[{k}]")
                    if choices is not None and s not in choices:
                        raise err("choice", f"{s!r} is not one of {list(choices)}", f"{name}[{k}]")
                    out.append(s)
                return out, pos
        else:
            raise ValueError(f"{kind}: field {name!r} of type {t!r}: no binary form")
    if not f.nullable:
        return dec
    inner = dec

    def dec_or_null(data: bytes, pos: int) -> tuple[Any, int]:
        if not flag(data, pos, "a null flag"):
            return None, pos + 1
        return inner(data, pos + 1)
    return dec_or_null


__all__ = ["BINARY_KINDS", "MAGIC", "BinaryCodec"]
