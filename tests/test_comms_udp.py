"""UDP status datagrams: sequence numbers, lost / out-of-order / duplicate counts, `naza monitor`."""

from __future__ import annotations

import argparse
import json
import socket
import threading

import numpy as np
import pytest

from comms.cli import add_monitor_parser
from comms.schema import encode
from comms.udp import DEFAULT_MONITOR_PORT, SenderStats, UdpMonitor, UdpStatusSender


def body(t_s: float) -> dict:
    return {"t_s": t_s, "pose": np.zeros(6), "twist": np.zeros(6), "mode": "walk"}


def datagram(seq: int) -> bytes:
    return encode("udp_envelope", {"seq": seq, "timestamp": 0.0, "wall_time_s": 1.0, "kind": "body_state",
                                   "msg": body(0.0), "plot": {}})


def test_default_port_is_documented() -> None:
    assert DEFAULT_MONITOR_PORT == 47447


def test_sequence_bookkeeping() -> None:
    s = SenderStats()
    orders = [s.accept(q) for q in (0, 1, 3, 2, 2, 5, 9, 8)]
    assert orders == ["new", "new", "new", "out_of_order", "duplicate", "new", "new", "out_of_order"]
    assert (s.lost, s.out_of_order, s.duplicates) == (1 + 2, 2, 1)  # 4 missing; 6, 7 missing
    s.accept(3 + 100_000)
    s.accept(0)  # far below: the sender restarted
    assert s.restarts == 1 and s.highest_seq == 0


def test_sender_to_monitor_counts() -> None:
    with UdpMonitor(port=0) as mon, UdpStatusSender(port=mon.port, rate_hz=100.0) as tx:
        sent = sum(tx.publish(k * 5e-4, body=body(k * 5e-4)) for k in range(400))  # 0.2 s at 2 kHz
        assert sent == 20 and tx.seq == 20
        got = []
        while len(got) < 20:
            dg = mon.receive(2.0)
            assert dg is not None, f"only {len(got)} datagrams"
            got.append(dg)
        assert [d.seq for d in got] == list(range(20)) and {d.kind for d in got} == {"body_state"}
        assert got[3].msg["mode"] == "walk"
        stats = mon.summary()["senders"]
        (only,) = stats.values()
        assert only["received"] == 20 and only["lost"] == 0 and only["duplicates"] == 0


def test_monitor_counts_loss_reordering_duplicates_and_rejects() -> None:
    with UdpMonitor(port=0) as mon, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        for seq in (0, 1, 3, 2, 2, 6):
            raw.sendto(datagram(seq), ("127.0.0.1", mon.port))
        raw.sendto(b"not json", ("127.0.0.1", mon.port))
        raw.sendto(json.dumps({"schema": "naza.udp_envelope", "v": 2, "seq": 7}).encode(), ("127.0.0.1", mon.port))
        valid = sum(mon.receive(2.0) is not None for _ in range(8))  # one datagram per call, loopback
        assert valid == 6 and mon.rejects.total == 2
        (s,) = mon.senders.values()
        assert (s.received, s.lost, s.out_of_order, s.duplicates) == (6, 2, 1, 1)  # 4 and 5 lost
        assert mon.rejects.by_problem() == {"json": 1, "missing": 1}


def test_sender_validates() -> None:
    with UdpStatusSender(port=DEFAULT_MONITOR_PORT) as tx:
        with pytest.raises(ValueError, match="field 'msg.mode': missing"):
            tx.send("body_state", {"t_s": 0.0, "pose": [0.0] * 6, "twist": [0.0] * 6})
        assert tx.seq == 0
    with pytest.raises(ValueError, match="port must be an integer in 1..65535, got 0"):
        UdpStatusSender(port=0)


def _monitor_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    add_monitor_parser(sub)
    return parser.parse_args(["monitor", *argv])


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_naza_monitor_command(capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_udp_port()
    stop = threading.Event()

    def send() -> None:
        with UdpStatusSender(port=port, rate_hz=1e6) as tx:
            k = 0
            while not stop.wait(0.005):  # the data source paces itself at about 200 Hz
                tx.send("body_state", body(k * 0.005))
                k += 1

    th = threading.Thread(target=send, daemon=True)
    th.start()
    try:
        args = _monitor_args(["--port", str(port), "--wall-timeout", "0.8", "--json"])
        assert args.func(args) == 0
    finally:
        stop.set()
        th.join(5.0)
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    summary = lines[-1]["summary"]
    rows = lines[:-1]
    assert rows and all(r["kind"] == "body_state" for r in rows)
    (sender,) = summary["senders"].values()
    assert sender["received"] == len(rows) and sender["lost"] == 0 and sender["rate_hz"] > 50


def test_naza_monitor_nothing_received(capsys: pytest.CaptureFixture[str]) -> None:
    args = _monitor_args(["--port", str(_free_udp_port()), "--wall-timeout", "0.2"])
    assert args.func(args) == 1
    captured = capsys.readouterr()
    assert "no datagrams yet" in captured.out and "no datagram on udp port" in captured.err


def test_naza_monitor_port_in_use(capsys: pytest.CaptureFixture[str]) -> None:
    with UdpMonitor(port=0) as busy:
        args = _monitor_args(["--port", str(busy.port), "--wall-timeout", "0.2"])
        assert args.func(args) == 2
    assert "naza monitor: error:" in capsys.readouterr().err
