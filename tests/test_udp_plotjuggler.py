"""The UDP status datagrams as PlotJuggler's UDP server (protocol JSON) reads them, and as `naza monitor` counts them.

PlotJuggler's JSON parser (plotjuggler_plugins/ParserJSON, NlohmannParser::parseMessageImpl) takes
the root field ``timestamp`` (a number) as the sample time when "use field [timestamp]" is on, and
turns every number or boolean leaf into a series named by its path: ``/key`` for an object member,
``[i]`` for an array element; strings make no numeric series. :func:`pj_series` applies those rules
to what arrives on a plain UDP socket.
"""

from __future__ import annotations

import json
import socket

import numpy as np

from comms.udp import UdpMonitor, UdpStatusSender, plot_fields


def pj_series(obj: object, prefix: str = "") -> dict[str, float]:
    """The numeric series PlotJuggler's JSON parser makes of one datagram (path -> value)."""
    out: dict[str, float] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(pj_series(v, f"{prefix}/{k}"))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(pj_series(v, f"{prefix}[{i}]"))
    elif isinstance(obj, (bool, int, float)):
        out[prefix] = float(obj)
    return out


def messages(t_s: float) -> tuple[dict, dict, list[dict]]:
    body = {"t_s": t_s, "pose": [0.1 * t_s, 0.0, 1.42, 0.001, -0.002, 0.03], "twist": [0.05, 0, 0, 0, 0, 0.01],
            "mode": "walking"}
    gait = {"t_s": t_s, "gait": "tripod", "phase": (t_s / 3.0) % 1.0, "in_swing": [True, False] * 3}
    legs = [{"t_s": t_s, "leg": i, "lengths_m": [0.9 + 0.01 * i] * 6, "rates_mps": [0.0] * 6,
             "thrust_n": [100.0 * i + j for j in range(6)], "tracking_error_m": 1e-5 * i if i else None,
             "solve_us": 120.0, "mpc_status": "solved", "deadline_misses": i, "qp_failures": 0} for i in range(6)]
    return body, gait, legs


def test_plotjuggler_reads_a_timestamp_and_one_named_series_per_quantity() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as pj:
        pj.bind(("127.0.0.1", 0))
        pj.settimeout(5.0)
        times = [0.01 * k for k in range(5)]
        with UdpStatusSender(port=pj.getsockname()[1], rate_hz=1e6) as tx:
            for t in times:
                body, gait, legs = messages(t)
                assert tx.publish(t, body=body, gait=gait, legs=legs)
        got = [json.loads(pj.recv(65536)) for _ in range(len(times) * 8)]
    seen: dict[str, list[float]] = {}
    for dg in got:
        assert isinstance(dg["timestamp"], float) and dg["timestamp"] == dg["msg"]["t_s"]   # simulated time
        for path, v in pj_series({k: dg[k] for k in ("plot",)}).items():
            seen.setdefault(path, []).append(v)
    # every quantity of every source is one series, one sample per datagram of its source (no two legs mix)
    assert {len(v) for v in seen.values()} == {len(times)}
    assert {"/plot/body/x_m", "/plot/body/yaw_rad", "/plot/body/vx_mps", "/plot/gait/phase", "/plot/gait/swing_0",
            "/plot/leg0/thrust_0_n", "/plot/leg5/thrust_5_n", "/plot/leg3/length_2_m", "/plot/leg2/solve_us",
            "/plot/leg4/deadline_misses", "/plot/leg1/tracking_error_m"} <= set(seen)
    assert "/plot/leg0/tracking_error_m" not in seen          # null: no sample rather than a made-up number
    np.testing.assert_allclose(seen["/plot/body/x_m"], [0.1 * t for t in times])
    assert seen["/plot/leg5/thrust_5_n"] == [505.0] * len(times)
    assert seen["/plot/gait/swing_0"] == [1.0] * len(times) and seen["/plot/gait/swing_1"] == [0.0] * len(times)
    # the rest of what PlotJuggler shows at the root: the sequence number and the two clocks, all numbers
    root = pj_series({k: v for k, v in got[0].items() if k not in ("plot", "msg")})
    assert set(root) == {"/seq", "/timestamp", "/wall_time_s", "/v"}


def test_plot_fields_name_every_number_and_only_numbers() -> None:
    body, gait, legs = messages(1.5)
    f = plot_fields("body_state", body)
    assert f == {"body/x_m": 0.1 * 1.5, "body/y_m": 0.0, "body/z_m": 1.42, "body/roll_rad": 0.001,
                 "body/pitch_rad": -0.002, "body/yaw_rad": 0.03, "body/vx_mps": 0.05, "body/vy_mps": 0.0,
                 "body/vz_mps": 0.0, "body/wx_radps": 0.0, "body/wy_radps": 0.0, "body/wz_radps": 0.01}
    assert plot_fields("node_health", {"t_s": 1.0, "node": "leg0", "state": "ok", "detail": ""}) == {}
    assert len(plot_fields("leg_status", legs[2])) == 6 * 3 + 4      # lengths, rates, thrusts + 4 scalars


def test_the_monitor_still_counts_losses_by_sequence_number() -> None:
    with UdpMonitor(port=0) as mon, UdpStatusSender(port=mon.port, rate_hz=1e6) as tx:
        for k in range(10):
            body, _, _ = messages(0.01 * k)
            if k in (3, 4):
                tx.seq += 1                                    # two datagrams lost on the way
                continue
            tx.send("body_state", body)
        got = [mon.receive(2.0) for _ in range(8)]
        assert all(d is not None for d in got)
        (s,) = mon.senders.values()
        assert (s.received, s.lost, s.highest_seq) == (8, 2, 9)
        assert got[0].msg["mode"] == "walking"
