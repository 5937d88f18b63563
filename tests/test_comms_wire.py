"""The lockstep's fast codec: the schema's verdict and fields on every kind and on a fuzz of bad payloads."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

import comms.wire as wire
from comms.schema import MAX_PAYLOAD_BYTES, MESSAGES, MessageError, decode, encode
from comms.wire import FastCodec, codec
from tests.test_comms_schema import EXAMPLES

HOT_KINDS = ("leg_sensors", "leg_target", "leg_cmd", "plant_state", "host_cmd")
"""The kinds a lockstep tick sends (each must take the fast lane when valid)."""

N_FUZZ = 300
"""Mutated payloads per kind (seeded)."""


def _verdict(fn, *args):  # noqa: ANN001, ANN202 - a test helper over two codecs
    """``("ok", fields, their order)`` or ``("error", message)`` of one decode/encode."""
    try:
        out = fn(*args)
    except MessageError as exc:
        return ("error", str(exc))
    if isinstance(out, dict):
        return ("ok", out, list(out))
    return ("ok", out)


@pytest.mark.parametrize("kind", sorted(MESSAGES))
def test_same_bytes_and_fields_as_the_schema(kind: str) -> None:
    c = FastCodec(kind)
    payload = encode(kind, EXAMPLES[kind])
    assert c.encode(EXAMPLES[kind]) == payload
    assert _verdict(c.decode, payload) == _verdict(decode, kind, payload)


@pytest.mark.parametrize("kind", HOT_KINDS)
def test_valid_lockstep_messages_take_the_fast_lane(kind: str, monkeypatch: pytest.MonkeyPatch) -> None:
    payload = encode(kind, EXAMPLES[kind])
    fields = decode(kind, payload)

    def refuse(*args: object, **kw: object) -> None:
        raise AssertionError("the schema's codec was asked")

    monkeypatch.setattr(wire, "decode", refuse)
    monkeypatch.setattr(wire, "encode", refuse)
    c = FastCodec(kind)
    assert c.decode(payload) == fields
    assert c.encode(fields) == payload


def _bad_values(rng: np.random.Generator, value: object) -> object:
    """A replacement for one field's value: wrong type, length, non-finite, out of range..."""
    choices: list[object] = [None, True, 0, 1, -1, 2**40, 0.5, -1e300, 1e300, "x", "", "locked", [], {}, [1.0],
                             [True], ["a"], [[1.0]], "NaN", "1e999"]
    if isinstance(value, list) and value:
        k = int(rng.integers(len(value)))
        for bad in (None, True, 1, "x", [1.0], -1e300, 1e300, "NaN", "1e999", -0.0, 2.0):
            v = list(value)
            v[k] = bad
            choices.append(v)
        choices += [value[:-1], [*value, value[0]], [float(x) if isinstance(x, (int, float)) and not
                                                     isinstance(x, bool) else x for x in value]]
        if all(isinstance(x, float) for x in value):
            choices.append([int(x) if x.is_integer() else x for x in value])
    if isinstance(value, float) and value.is_integer():
        choices.append(int(value))
    return choices[int(rng.integers(len(choices)))]


def _mutated(rng: np.random.Generator, kind: str) -> bytes:
    obj = json.loads(encode(kind, EXAMPLES[kind]))
    names = list(obj)
    how = int(rng.integers(8))
    if how == 0:
        del obj[names[int(rng.integers(len(names)))]]
    elif how == 1:
        obj["extra"] = 1.0
    elif how == 2:
        obj["v"] = [obj["v"] + 1, float(obj["v"]), True, str(obj["v"])][int(rng.integers(4))]
    elif how == 3:
        obj["schema"] = ["naza.other", None, 1][int(rng.integers(3))]
    else:
        name = names[2 + int(rng.integers(len(names) - 2))]
        obj[name] = _bad_values(rng, obj[name])
    text = json.dumps(obj)
    # JSON numbers json.dumps would not write: non-finite constants and overflowing literals
    return text.replace('"NaN"', "NaN").replace('"1e999"', "1e999").encode()


@pytest.mark.parametrize("kind", sorted(MESSAGES))
def test_fuzzed_payloads_get_the_schema_verdict(kind: str) -> None:
    rng = np.random.default_rng(sum(map(ord, kind)))
    c = FastCodec(kind)
    accepted = refused = 0
    for _ in range(N_FUZZ):
        payload = _mutated(rng, kind)
        mine, ref = _verdict(c.decode, payload), _verdict(decode, kind, payload)
        assert mine == ref, payload
        accepted += mine[0] == "ok"
        refused += mine[0] == "error"
    assert refused > N_FUZZ // 2  # the fuzz mostly breaks messages (it would prove little otherwise)


@pytest.mark.parametrize("payload", [b"", b"{", b"[]", b"null", b"\xff\xfe", "{}".encode("utf-16"),
                                     b'{"schema": "naza.leg_cmd", "v": 2}', b" " * (MAX_PAYLOAD_BYTES + 1)])
def test_malformed_payloads_get_the_schema_verdict(payload: bytes) -> None:
    assert _verdict(codec("leg_cmd").decode, payload) == _verdict(decode, "leg_cmd", payload)


def _fuzzed_message(rng: np.random.Generator, kind: str, names: list[str]) -> tuple[str, dict[str, Any]]:
    """``kind``'s example with one random field given a bad value (as JSON would carry it, or as numpy)."""
    msg = dict(EXAMPLES[kind])
    name = names[int(rng.integers(len(names)))]
    plain = json.loads(encode(kind, EXAMPLES[kind]))[name]
    bad = _bad_values(rng, plain)
    numeric = isinstance(bad, list) and bad and all(type(x) in (int, float) for x in bad)
    msg[name] = (math.nan if bad == "NaN" else math.inf if bad == "1e999" else
                 np.asarray(bad) if numeric and rng.random() < 0.5 else bad)
    return name, msg


@pytest.mark.parametrize("kind", sorted(MESSAGES))
def test_bad_messages_are_refused_on_encode_as_the_schema_does(kind: str) -> None:
    rng = np.random.default_rng(7 + sum(map(ord, kind)))
    c = FastCodec(kind)
    names = [f.name for f in MESSAGES[kind].fields]
    for _ in range(N_FUZZ // 3):
        name, msg = _fuzzed_message(rng, kind, names)
        assert _verdict(c.encode, msg) == _verdict(encode, kind, msg), (name, msg[name])
    extra = {**EXAMPLES[kind], "extra": 1}
    assert _verdict(c.encode, extra) == _verdict(encode, kind, extra)


def test_integers_in_float_fields_are_normalised_as_the_schema_does() -> None:
    msg = {"t_s": 1, "tick": 3, "thrust_n": [1, 2, 3, 4, 5, 6], "solve_us": 0, "ok": True, "status": ""}
    c = FastCodec("leg_cmd")
    assert c.encode(msg) == encode("leg_cmd", msg)
    back = c.decode(c.encode(msg))
    assert back["thrust_n"] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] and type(back["t_s"]) is float
    b = codec("leg_cmd")  # the binary form normalises them the same way
    back = b.decode(b.encode(msg))
    assert back["thrust_n"].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] and type(back["t_s"]) is float
