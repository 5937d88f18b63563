"""The lockstep's binary form: the schema's fields bit for bit, the schema's refusals, malformed bytes counted."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from comms.binary import BINARY_KINDS, MAGIC, BinaryCodec
from comms.schema import MAX_PAYLOAD_BYTES, MESSAGES, MessageError, decode, encode
from comms.wire import FastCodec, codec
from tests.test_comms_schema import EXAMPLES
from tests.test_comms_wire import N_FUZZ, _fuzzed_message, _mutated, _verdict


def _same(fields: dict, ref: dict) -> None:
    """``fields`` (binary decode) hold the schema's decoded ``ref`` exactly: same names, order, values and bits."""
    assert list(fields) == list(ref)
    for name, want in ref.items():
        got = fields[name]
        if isinstance(got, np.ndarray):
            assert got.dtype == np.float64 and not got.flags.writeable
            # bit for bit (-0.0 and 0.0 differ here, as they do in JSON)
            assert got.view(np.int64).tolist() == np.array(want, dtype=float).view(np.int64).tolist(), name
        else:
            assert got == want and type(got) is type(want), name


@pytest.mark.parametrize("kind", BINARY_KINDS)
def test_every_lockstep_kind_round_trips_to_the_schema_fields(kind: str) -> None:
    c = codec(kind)
    assert isinstance(c, BinaryCodec)
    payload = c.encode(EXAMPLES[kind])
    assert payload[:3] == MAGIC
    ref = decode(kind, encode(kind, EXAMPLES[kind]))
    fields = c.decode(payload)
    _same(fields, ref)
    assert c.encode(fields) == payload  # decoded fields encode to the same bytes
    assert c.encode(ref) == payload     # and so do the schema's (lists instead of arrays)


@pytest.mark.parametrize("kind", BINARY_KINDS)
def test_json_payloads_on_a_lockstep_key_get_the_schema_verdict(kind: str) -> None:
    rng = np.random.default_rng(11 + sum(map(ord, kind)))
    c = codec(kind)
    for _ in range(N_FUZZ // 3):
        payload = _mutated(rng, kind)
        assert _verdict(c.decode, payload) == _verdict(decode, kind, payload), payload


def test_floats_travel_as_their_bits() -> None:
    rng = np.random.default_rng(3)
    special = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -1.7976931348623157e308,
               0.1, 1 / 3, math.pi]
    c = codec("group_sensors")
    for _ in range(50):
        v = np.concatenate([rng.normal(size=26) * 10.0 ** rng.integers(-300, 300, size=26), special])
        msg = {"t_s": float(rng.random()), "tick": int(rng.integers(2**62)), "legs": [0, 1, 2, 3, 4, 5],
               "lengths_m": v, "rates_mps": v[::-1].copy(), "hold_thrust_n": -v}
        back = c.decode(c.encode(msg))
        for name in ("lengths_m", "rates_mps", "hold_thrust_n"):
            assert back[name].view(np.int64).tolist() == np.asarray(msg[name]).view(np.int64).tolist()
        assert back["t_s"] == msg["t_s"] and back["tick"] == msg["tick"]
        # the JSON form carries the same values (its shortest repr reads back exactly)
        _same(back, decode("group_sensors", encode("group_sensors", msg)))


@pytest.mark.parametrize("kind", BINARY_KINDS)
def test_bad_messages_are_refused_on_encode_as_the_schema_does(kind: str) -> None:
    rng = np.random.default_rng(5 + sum(map(ord, kind)))
    c = codec(kind)
    names = [f.name for f in MESSAGES[kind].fields]
    accepted = 0
    for _ in range(N_FUZZ // 3):
        name, msg = _fuzzed_message(rng, kind, names)
        mine, ref = _verdict(c.encode, msg), _verdict(encode, kind, msg)
        assert mine[0] == ref[0], (name, msg[name], mine, ref)
        if mine[0] == "error":
            assert mine == ref
        else:  # accepted (normalised): the binary form carries what the schema's JSON carries
            accepted += 1
            _same(c.decode(mine[1]), decode(kind, ref[1]))
    extra = {**EXAMPLES[kind], "extra": 1}
    assert _verdict(c.encode, extra) == _verdict(encode, kind, extra)
    missing = {k: v for k, v in EXAMPLES[kind].items() if k != names[-1]}
    assert _verdict(c.encode, missing) == _verdict(encode, kind, missing)


def _problem(c: BinaryCodec, payload: bytes) -> tuple[str, str]:
    with pytest.raises(MessageError) as exc:
        c.decode(payload)
    assert exc.value.kind == c.kind
    return exc.value.problem, exc.value.field


def _f8(x: float) -> bytes:
    return struct.pack("<d", x)


def test_malformed_binary_payloads_name_their_problem() -> None:
    c = codec("plant_state")
    good = c.encode(EXAMPLES["plant_state"])
    # cut anywhere: the field it cuts ("length"); the header alone too short
    for n in range(3, len(good)):
        problem, _ = _problem(c, good[:n])
        assert problem == "length", n
    assert _problem(c, good + b"\x00") == ("extra", "")
    assert _problem(c, MAGIC + bytes([BINARY_KINDS.index("host_cmd"), 2]) + good[5:]) == ("schema", "schema")
    assert _problem(c, MAGIC + bytes([200, 2]) + good[5:]) == ("schema", "schema")
    assert _problem(c, good[:4] + bytes([9]) + good[5:]) == ("version", "v")
    assert _problem(c, b" " * (MAX_PAYLOAD_BYTES + 1)) == ("size", "")
    # a payload of exactly the limit is read (and refused here for its version)
    assert _problem(c, MAGIC + b"\x03" + b"\x00" * (MAX_PAYLOAD_BYTES - 4)) == ("version", "v")
    # field by field, from the layout: the fixed part (header 5 bytes; the counts of contacts, body_pose,
    # body_twist, wheel_loads_n and legs_answering, u16 each; t_s f8; tick i8), then the floats (body_pose,
    # body_twist, wheel_loads_n), the bools (contacts, legs_answering), the fault text
    counts, t_s, tick, pose, contacts = 5, 15, 23, 31, 175
    assert _problem(c, good[:t_s] + _f8(math.nan) + good[t_s + 8:]) == ("nonfinite", "t_s")
    assert _problem(c, good[:tick] + struct.pack("<q", -1) + good[tick + 8:]) == ("range", "tick")
    assert _problem(c, good[:contacts + 3] + b"\x02" + good[contacts + 4:]) == ("type", "contacts[3]")
    assert _problem(c, good[:counts] + struct.pack("<H", 0) + good[counts + 2:]) == ("length", "contacts")
    assert _problem(c, good[:counts + 2] + struct.pack("<H", 5) + good[counts + 4:]) == ("length", "body_pose")
    assert _problem(c, good[:pose + 8] + _f8(-math.inf) + good[pose + 16:]) == ("nonfinite", "body_pose[1]")
    # the last field, the fault text: not UTF-8
    n = len(EXAMPLES["plant_state"]["fault"].encode())
    assert _problem(c, good[:len(good) - n - 2] + struct.pack("<H", 2) + b"\xff\xfe") == ("type", "fault")
    # choices and bounds of host_cmd: a wheel mode that is not one, a stance weight over 1
    h = codec("host_cmd")
    msg = dict(EXAMPLES["host_cmd"])
    payload = h.encode(msg)
    locked = struct.pack("<H", 6) + b"locked"
    assert _problem(h, payload.replace(locked, struct.pack("<H", 6) + b"lockex", 1)) == ("choice", "wheel_modes[0]")
    stance = np.asarray(msg["stance_w"], dtype=float)
    over = stance.copy()
    over[2] = 1.5
    assert _problem(h, payload.replace(stance.tobytes(), over.tobytes())) == ("range", "stance_w[2]")
    # a null flag that is neither 0 nor 1 (leg_target's nullable arrays)
    t = codec("leg_target")
    tp = t.encode({**EXAMPLES["leg_target"], "leg_velocity_mps": None, "external_wrench_n": None})
    flag = 5 + 4 * 2 + 1  # after the header and four counts: leg_velocity_mps's flag, then external_wrench_n's
    assert _problem(t, tp[:flag] + b"\x07" + tp[flag + 1:]) == ("type", "external_wrench_n")
    assert _problem(t, tp[:5] + struct.pack("<H", 7) + tp[7:]) == ("length", "pose")
    assert t.decode(tp)["external_wrench_n"] is None


@pytest.mark.parametrize("kind", BINARY_KINDS)
def test_random_byte_damage_is_refused_or_consistent(kind: str) -> None:
    """Flipped or replaced bytes: a MessageError, or fields that the schema accepts and that encode back the same."""
    rng = np.random.default_rng(17 + sum(map(ord, kind)))
    c = codec(kind)
    good = bytearray(c.encode(EXAMPLES[kind]))
    refused = 0
    for _ in range(N_FUZZ):
        bad = bytearray(good)
        for _ in range(int(rng.integers(1, 4))):
            k = int(rng.integers(len(bad)))
            bad[k] = int(rng.integers(256)) if rng.random() < 0.5 else bad[k] ^ (1 << int(rng.integers(8)))
        try:
            fields = c.decode(bytes(bad))
        except MessageError:
            refused += 1
            continue
        assert c.encode(fields) == bytes(bad)
        encode(kind, fields)  # the schema takes what the binary form let through
    assert refused > 0


def test_kinds_without_a_binary_form_are_refused() -> None:
    with pytest.raises(ValueError, match="'leg_status' has no binary form"):
        BinaryCodec("leg_status")
    assert isinstance(codec("leg_status"), FastCodec)


def test_a_nullable_field_other_than_a_float_array_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """The layout flags null only where decode reads the flag (float arrays): any other nullable type is refused."""
    from dataclasses import replace

    import comms.binary as binary

    kind = BINARY_KINDS[0]
    spec = MESSAGES[kind]
    non_float = next(f for f in spec.fields if f.type != "float[]")
    patched = replace(spec, fields=tuple(replace(f, nullable=True) if f is non_float else f for f in spec.fields))
    monkeypatch.setitem(binary.MESSAGES, kind, patched)
    with pytest.raises(ValueError, match=rf"nullable field '{non_float.name}' of type '{non_float.type}'"):
        BinaryCodec(kind)
