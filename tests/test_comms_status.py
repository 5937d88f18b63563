"""Status publishing at a limited rate on the simulated clock; the subscriber, rates and `naza status`."""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from comms.cli import add_status_parser, format_status
from comms.keys import Keys
from comms.presence import NodePresence
from comms.rate import RateLimiter, RateMeter
from comms.schema import MessageError
from comms.status import StatusPublisher, StatusSubscriber
from tests.rigs import LocalNetwork, local_network

N_LEGS = 6


def body(t_s: float) -> dict:
    return {"t_s": t_s, "pose": np.array([0.0, 0.0, 1.1, 0.0, 0.0, 0.0]), "twist": np.zeros(6), "mode": "stand"}


def gait(t_s: float) -> dict:
    return {"t_s": t_s, "gait": "tripod", "phase": (t_s % 1.0), "in_swing": [i % 2 == 0 for i in range(N_LEGS)]}


def leg(t_s: float, i: int) -> dict:
    return {"t_s": t_s, "leg": i, "lengths_m": np.full(6, 1.03), "rates_mps": np.zeros(6),
            "thrust_n": np.full(6, -40.0), "tracking_error_m": 2e-5, "solve_us": 210.0, "mpc_status": "solved",
            "deadline_misses": 0, "qp_failures": 0}


@pytest.fixture
def net() -> Iterator[LocalNetwork]:
    with local_network("status-test") as n:
        yield n


def test_rate_limiter_on_simulated_clock() -> None:
    lim = RateLimiter(100.0)
    ts = 5e-4
    passed = [k for k in range(2000) if lim.take(k * ts)]  # 1 s of 2 kHz ticks, t accumulated exactly
    assert len(passed) == 100 and passed[:3] == [0, 20, 40]
    t, n = 0.0, 0
    lim.reset()
    for _ in range(20000):  # 10 s with t accumulated by repeated addition (float drift)
        n += lim.take(t)
        t += ts
    assert n == 1000
    lim2 = RateLimiter(100.0)
    assert lim2.take(10.0) and not lim2.take(10.005) and lim2.take(10.03)  # a jump skips missed slots
    assert not lim2.take(10.035) and lim2.take(10.04)
    assert lim2.take(1.0)  # the clock went back: restart
    with pytest.raises(ValueError, match="rate_hz must be a finite number > 0, got 0"):
        RateLimiter(0)


def test_rate_meter_with_injected_clock() -> None:
    now = [0.0]
    meter = RateMeter(window=50, clock=lambda: now[0])
    for _ in range(200):
        meter.tick("a")
        now[0] += 0.01
    meter.tick("b")
    stats = meter.stats()
    assert stats["a"].count == 200 and stats["a"].window == 50
    assert stats["a"].rate_hz == pytest.approx(100.0) and stats["a"].std_period_s == pytest.approx(0.0, abs=1e-12)
    assert stats["b"].count == 1 and stats["b"].as_dict()["rate_hz"] is None
    assert "a: average rate 100.00 Hz" in meter.format()


def test_publisher_rate_and_subscriber(net: LocalNetwork) -> None:
    keys = Keys(net.robot)
    pub = StatusPublisher(net.hub, keys, N_LEGS, rate_hz=100.0)
    sub = StatusSubscriber(net.join(), keys)
    presence = NodePresence(net.hub, keys, "host", {"role": "host"})
    try:
        assert sub.liveliness.wait_for({"host"}, 5.0) == set()
        for _ in range(100):  # warm the new link up (zenoh may drop the very first puts on it)
            pub.publish(-1.0, body=body(-1.0), force=True)
            if sub.wait_for(1, 0.05):
                break
        base = sub.received
        pub.limiter.reset()
        pub.published = 0
        sent = 0
        ts = 5e-4
        for k in range(2000):  # one simulated second at 2 kHz
            t = k * ts
            if pub.due(t):
                sent += pub.publish(t, body=body(t), gait=gait(t), legs=[leg(t, i) for i in range(N_LEGS)])
        assert sent == 100 and pub.published == 100 * (2 + N_LEGS)
        assert sub.wait_for(base + 100 * (2 + N_LEGS), 10.0), sub.received
        latest = sub.latest()
        assert latest[keys.body_state][0] == "body_state"
        assert latest[keys.leg_status(5)][1]["leg"] == 5
        assert latest[keys.gait_phase][1]["in_swing"] == [True, False] * 3
        assert sub.meter.stats()[keys.leg_status(0)].count == 100
        text = format_status(keys, latest, sub.liveliness.alive, sub.rejects.total)
        assert "tripod" in text and "alive: host" in text and "solved" in text
        with pytest.raises(MessageError, match="field 'pose': expected 6 elements, got 2"):
            pub.publish(99.0, body={**body(99.0), "pose": [0.0, 1.0]})
        with pytest.raises(MessageError, match="leg 6 >= n_legs 6"):
            pub.publish(100.0, legs=[leg(100.0, 6)])
    finally:
        presence.close()
        sub.close()
        pub.close()


def test_subscriber_counts_bad_payloads_and_keeps_going(net: LocalNetwork) -> None:
    keys = Keys(net.robot)
    sub = StatusSubscriber(net.join(), keys)
    pub = StatusPublisher(net.hub, keys, N_LEGS)
    try:
        # blocking congestion control: the 70 kB payload must not make the link drop the puts after it
        # (what is under test is the subscriber's counting, not the sender's queue)
        block = zenoh.CongestionControl.BLOCK
        raw = net.hub.declare_publisher(keys.body_state, congestion_control=block)
        bad_leg = net.hub.declare_publisher(keys.leg_status(1), congestion_control=block)
        # the subscriber may not be known to the hub yet: send until the first good message arrives
        deadline_hits = 0
        while not sub.wait_for(1, 0.05):
            pub.publish(0.0, body=body(0.0), force=True)
            deadline_hits += 1
            assert deadline_hits < 100
        # a freshly declared publisher can lose its first puts until its route to the subscriber is
        # matched: wait for the match on both raw publishers first
        end = time.monotonic() + 5.0
        while not (raw.matching_status.matching and bad_leg.matching_status.matching) and time.monotonic() < end:
            sub.wait_for(sub.received + 1, 0.01)
        assert raw.matching_status.matching and bad_leg.matching_status.matching
        good_before = sub.received
        raw.put(b"\x00garbage")
        raw.put(b"x" * (70 * 1024))
        raw.put(json.dumps({"schema": "naza.body_state", "v": 2}).encode())
        bad_leg.put(json.dumps({**json.loads(pub_payload(leg(0.0, 1))), "thrust_n": [1.0] * 7}).encode())
        pub.publish(1.0, body=body(1.0), force=True)
        assert sub.rejects.wait_for_total(4, 5.0), sub.rejects.counts()
        assert sub.wait_for(good_before + 1, 5.0)
        assert sub.rejects.counts() == {(keys.body_state, "json"): 1, (keys.body_state, "size"): 1,
                                        (keys.body_state, "version"): 1, (keys.leg_status(1), "length"): 1}
        raw.undeclare()
        bad_leg.undeclare()
    finally:
        sub.close()
        pub.close()


def pub_payload(msg: dict) -> bytes:
    from comms.schema import encode

    return encode("leg_status", msg)


def _status_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    add_status_parser(sub)
    return parser.parse_args(["status", *argv])


def _publish_until(stop: threading.Event, net: LocalNetwork) -> threading.Thread:
    keys = Keys(net.robot)
    pub = StatusPublisher(net.hub, keys, N_LEGS, rate_hz=200.0)

    def loop() -> None:
        t = 0.0
        try:
            while not stop.wait(0.005):  # the data source paces itself at about 200 Hz
                pub.publish(t, body=body(t), gait=gait(t), legs=[leg(t, 0)])
                t += 0.005
        finally:
            pub.close()

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    return th


@pytest.mark.parametrize("mode", ["json", "hz", "table"])
def test_naza_status_command(net: LocalNetwork, mode: str, capsys: pytest.CaptureFixture[str]) -> None:
    stop = threading.Event()
    th = _publish_until(stop, net)
    extra = {"json": ["--json"], "hz": ["--hz", "--json", "--interval", "0.5"], "table": ["--interval", "0.5"]}[mode]
    args = _status_args(["--robot", net.robot, "--connect", net.endpoint, "--wall-timeout", "1.2", *extra])
    try:
        assert args.func(args) == 0
    finally:
        stop.set()
        th.join(5.0)
    out = capsys.readouterr().out
    if mode == "json":
        rows = [json.loads(line) for line in out.splitlines()]
        kinds = {r["kind"] for r in rows}
        assert kinds == {"body_state", "gait_phase", "leg_status"}, kinds
        assert all(r["key"].startswith(f"naza/{net.robot}/") for r in rows)
    elif mode == "hz":
        reports = [json.loads(line)["rates"] for line in out.splitlines()]
        last = reports[-1][Keys(net.robot).body_state]
        assert last["count"] > 20 and 50.0 < last["rate_hz"] < 400.0, last
    else:
        assert "tripod" in out and "mode=stand" in out


def test_naza_status_nothing_received(capsys: pytest.CaptureFixture[str]) -> None:
    with local_network("status-empty") as n:
        args = _status_args(["--robot", n.robot, "--connect", n.endpoint, "--wall-timeout", "0.3", "--json"])
        assert args.func(args) == 1
    assert "no status received on naza/status-empty/" in capsys.readouterr().err
