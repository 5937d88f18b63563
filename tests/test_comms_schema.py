"""Message schemas: round trips, every kind of rejection, the reject counter, the docs page."""

from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest

from comms.docs import DOC_PATH, generated_markdown, render
from comms.schema import MAX_PAYLOAD_BYTES, MESSAGES, MessageError, RejectCounter, decode, encode, validate

EXAMPLES: dict[str, dict] = {
    "body_state": {"t_s": 1.5, "pose": np.array([0.1, 0.0, 1.2, 0.0, 0.01, -0.2]), "twist": [0.1, 0, 0, 0, 0, 0.05],
                   "mode": "walk"},
    "gait_phase": {"t_s": 1.5, "gait": "tripod", "phase": 0.25, "in_swing": [True, False, True, False, True, False]},
    "leg_status": {"t_s": 0.01, "leg": 2, "lengths_m": np.full(6, 1.0), "rates_mps": np.zeros(6),
                   "thrust_n": np.linspace(-60, 10, 6), "tracking_error_m": 1e-5, "solve_us": 250.0,
                   "mpc_status": "solved", "deadline_misses": 0, "qp_failures": 1},
    "leg_cmd": {"t_s": 0.0005, "tick": 1, "thrust_n": np.array([-40.0, -41, -39, -40, -40.5, -40]),
                "solve_us": 310.5, "ok": True, "status": "solved"},
    "leg_sensors": {"t_s": 0.0005, "tick": np.int64(1), "lengths_m": np.full(6, 1.03), "rates_mps": np.zeros(6),
                    "hold_thrust_n": np.full(6, -80.0)},
    "leg_target": {"t_s": 0.0005, "tick": 1, "pose": [0, 0, -0.976, 0, 0, 0], "pose_rate": np.zeros(6),
                   "leg_velocity_mps": None, "external_wrench_n": [0.0, 0.0, 450.0, 1.0, -2.0, 0.0]},
    "plant_state": {"t_s": 0.0005, "tick": 1, "contacts": [True] * 6, "body_pose": [0, 0, 0.9, 0, 0, 0],
                    "body_twist": np.zeros(6), "wheel_loads_n": [1300.0] * 6,
                    "legs_answering": [True] * 5 + [False], "fault": ""},
    "host_cmd": {"t_s": 0.0005, "tick": 1, "wheel_modes": ["locked"] * 5 + ["velocity"],
                 "wheel_speeds_radps": [0.0] * 5 + [1.5], "mode": "standing", "body_ref": [0, 0, 0.9, 0, 0, 0],
                 "foot_ref": np.tile([0, 0, -0.976, 0, 0, 0], 6), "stance_w": [1.0] * 6},
    "group_sensors": {"t_s": 0.0005, "tick": 1, "legs": [3, 4, 5], "lengths_m": np.full(18, 1.03),
                      "rates_mps": np.zeros(18), "hold_thrust_n": np.full(18, -80.0)},
    "group_cmd": {"t_s": 0.0005, "tick": 1, "legs": [3, 5], "thrust_n": np.linspace(-60, 10, 12),
                  "solve_us": [310.5, 290.0], "ok": [True, False], "status": ["solved", "fallback:qp"]},
    "legs_target": {"t_s": 0.0005, "tick": 1, "pose": np.tile([0, 0, -0.976, 0, 0, 0], 6), "pose_rate": np.zeros(36),
                    "velocity_given": [False] * 6, "leg_velocity_mps": np.zeros(36),
                    "wrench_given": [True, False] * 3, "external_wrench_n": np.tile([0, 0, 450.0, 1, -2, 0], 6)},
    "leg_ref": {"t_s": 0.0, "pose": [0, 0, -0.976, 0, 0, 0], "pose_rate": np.zeros(6), "leg_velocity_mps": None},
    "node_health": {"t_s": 3.0, "node": "leg0", "state": "degraded", "detail": "late command"},
    "node_info": {"node": "plant", "version": "0.1.0", "parameters": {"n_legs": 6, "deadline_s": 0.1,
                                                                        "names": ["a", "b"], "nested": {"x": None}}},
    "udp_envelope": {"seq": 7, "timestamp": 1.0, "wall_time_s": 1.7e9, "kind": "body_state",
                     "msg": {"t_s": 1.0, "pose": [0.0] * 6, "twist": [0.0] * 6, "mode": "stand"},
                     "plot": {"body/x_m": 0.0}},
}


def _wire(kind: str, **changes: object) -> bytes:
    obj = json.loads(encode(kind, EXAMPLES[kind]))
    for k, v in changes.items():
        if v is _DROP:
            del obj[k]
        else:
            obj[k] = v
    return json.dumps(obj).encode()


_DROP = object()


def test_examples_cover_every_kind() -> None:
    assert set(EXAMPLES) == set(MESSAGES)


@pytest.mark.parametrize("kind", sorted(MESSAGES))
def test_round_trip(kind: str) -> None:
    payload = encode(kind, EXAMPLES[kind])
    obj = json.loads(payload)
    assert obj["schema"] == f"naza.{kind}" and obj["v"] == MESSAGES[kind].version
    assert list(obj)[2:] == [f.name for f in MESSAGES[kind].fields]
    back = decode(kind, payload)
    assert back == validate(kind, EXAMPLES[kind])
    assert encode(kind, back) == payload


def test_floats_round_trip_exactly() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        thrust = rng.normal(0.0, 300.0, 6) * 10.0 ** rng.integers(-12, 6)
        msg = decode("leg_cmd", encode("leg_cmd", {"t_s": float(rng.random()), "tick": 5, "thrust_n": thrust,
                                                   "solve_us": 1.0, "ok": True, "status": "solved"}))
        assert np.array_equal(np.array(msg["thrust_n"]), thrust)


@pytest.mark.parametrize(
    ("payload", "problem", "match"),
    [
        (b"{not json", "json", "payload: malformed JSON"),
        (b"\xff\xfe", "json", "malformed JSON"),
        (b"[1, 2]", "json", "expected a JSON object, got list"),
        (b" " * (MAX_PAYLOAD_BYTES + 1), "size", f"{MAX_PAYLOAD_BYTES + 1} bytes exceed the limit of"),
        (_wire("leg_cmd", schema="naza.leg_sensors"), "schema", "field 'schema': expected 'naza.leg_cmd'"),
        (_wire("leg_cmd", schema=_DROP), "schema", "field 'schema': missing"),
        (_wire("leg_cmd", v=3), "version", "field 'v': expected version 2, got 3"),
        (_wire("leg_cmd", v="1"), "version", "expected version 2, got '1'"),
        (_wire("leg_cmd", tick=_DROP), "missing", "field 'tick': missing"),
        (_wire("leg_cmd", extra=1), "extra", r"field 'extra': unexpected field\(s\) \['extra'\]"),
        (_wire("leg_cmd", tick=1.0), "type", "field 'tick': expected an integer, got float 1.0"),
        (_wire("leg_cmd", tick=True), "type", "field 'tick': expected an integer, got bool"),
        (_wire("leg_cmd", tick=-1), "range", "field 'tick': -1 is below the minimum 0"),
        (_wire("leg_cmd", thrust_n=[1.0] * 5), "length", "field 'thrust_n': expected 6 elements, got 5"),
        (_wire("leg_cmd", thrust_n=[1.0] * 5 + ["x"]), "type", r"field 'thrust_n\[5\]': expected a number"),
        (_wire("leg_cmd", thrust_n=7.0), "type", "field 'thrust_n': expected an array, got float"),
        (_wire("leg_cmd", t_s=None), "type", "field 't_s': must not be null"),
        (b'{"schema":"naza.leg_cmd","v":1,"t_s":NaN,"tick":0,"thrust_n":[0,0,0,0,0,0]}', "nonfinite",
         "non-standard JSON constant NaN"),
        (b'{"schema":"naza.leg_cmd","v":1,"t_s":0,"tick":0,"thrust_n":[0,0,0,0,0,-Infinity]}', "nonfinite",
         "-Infinity"),
        (b'{"schema":"naza.leg_cmd","v":2,"t_s":1e999,"tick":0,"thrust_n":[0,0,0,0,0,0],"solve_us":1,"ok":true,'
         b'"status":""}', "nonfinite",
         "field 't_s': expected a finite number, got inf"),
    ],
)
def test_decode_rejects(payload: bytes, problem: str, match: str) -> None:
    with pytest.raises(MessageError, match=match) as info:
        decode("leg_cmd", payload)
    assert info.value.problem == problem and isinstance(info.value, ValueError)


def test_other_rejections() -> None:
    with pytest.raises(MessageError, match=r"field 'state': 'sleepy' is not one of \['starting'"):
        decode("node_health", _wire("node_health", state="sleepy"))
    with pytest.raises(MessageError, match=r"field 'phase': 1.5 is above the maximum 1"):
        decode("gait_phase", _wire("gait_phase", phase=1.5))
    with pytest.raises(MessageError, match=r"field 'in_swing\[1\]': expected true or false, got int 1"):
        decode("gait_phase", _wire("gait_phase", in_swing=[True, 1]))
    with pytest.raises(MessageError, match=r"field 'in_swing': expected 1..64 elements, got 0"):
        decode("gait_phase", _wire("gait_phase", in_swing=[]))
    with pytest.raises(MessageError, match=r"field 'msg.pose': expected 6 elements, got 2"):
        decode("udp_envelope", _wire("udp_envelope", msg={"t_s": 0, "pose": [0, 0], "twist": [0] * 6, "mode": "x"}))
    with pytest.raises(MessageError, match="field 'parameters.bad': holds a non-finite number nan"):
        encode("node_info", {"node": "n", "version": "1", "parameters": {"bad": math.nan}})
    with pytest.raises(MessageError, match=r"field 'thrust_n\[5\]': expected a finite number, got nan"):
        encode("leg_cmd", {"t_s": 0.0, "tick": 0, "thrust_n": np.array([0, 0, 0, 0, 0, np.nan]), "solve_us": 1.0,
                           "ok": True, "status": "solved"})
    with pytest.raises(MessageError, match="unknown message kind 'nope'"):
        encode("nope", {})
    with pytest.raises(MessageError, match="field 'mode': string length 0 outside 1..64"):
        encode("body_state", {**EXAMPLES["body_state"], "mode": ""})
    # null only where allowed
    ok = decode("leg_status", _wire("leg_status", tracking_error_m=None))
    assert ok["tracking_error_m"] is None
    ref = decode("leg_ref", _wire("leg_ref", leg_velocity_mps=[0.1] * 6))
    assert ref["leg_velocity_mps"] == [0.1] * 6


def test_reject_counter_counts_and_logs_once(caplog: pytest.LogCaptureFixture) -> None:
    counter = RejectCounter()
    caplog.set_level(logging.WARNING, logger="comms.schema")
    for payload in (b"{", b"{", b"[]", _wire("leg_cmd", v=9)):
        try:
            decode("leg_cmd", payload)
        except MessageError as exc:
            counter.reject("naza/x/leg/0/cmd", exc)
    counter.reject("naza/x/leg/1/cmd", MessageError("leg_cmd", "", "json", "bad"))
    assert counter.counts() == {("naza/x/leg/0/cmd", "json"): 3, ("naza/x/leg/0/cmd", "version"): 1,
                                ("naza/x/leg/1/cmd", "json"): 1}
    assert counter.by_problem() == {"json": 4, "version": 1} and counter.total == 5
    logged = [r for r in caplog.records if r.name == "comms.schema"]
    assert len(logged) == 3  # once per (key, problem)
    assert "naza/x/leg/0/cmd (json)" in logged[0].getMessage()
    assert counter.wait_for_total(5, 0.0) and not counter.wait_for_total(6, 0.01)


def test_docs_page_is_up_to_date() -> None:
    """docs/comms.md carries the tables generated from the schema (regenerate: python -m comms.docs)."""
    page = DOC_PATH.read_text()
    assert render(page) == page, "docs/comms.md is out of date: run python -m comms.docs"
    gen = generated_markdown()
    for spec in MESSAGES.values():
        assert f"### {spec.kind} (`naza.{spec.kind}`, v{spec.version})" in gen
        for f in spec.fields:
            assert f"| `{f.name}` |" in gen
    assert "| `thrust_n` | float[6] | N |" in gen


@pytest.mark.parametrize(
    ("modes", "problem", "match"),
    [
        (["locked"] * 5 + ["spin"], "choice", r"field 'wheel_modes\[5\]': 'spin' is not one of"),
        (["locked"] * 5 + [3], "type", r"field 'wheel_modes\[5\]': expected a string"),
        ("locked", "type", "field 'wheel_modes': expected an array"),
    ],
)
def test_string_arrays_are_checked_per_element(modes: object, problem: str, match: str) -> None:
    obj = json.loads(encode("host_cmd", EXAMPLES["host_cmd"]))
    obj["wheel_modes"] = modes
    with pytest.raises(MessageError, match=match) as info:
        decode("host_cmd", json.dumps(obj).encode())
    assert info.value.problem == problem
