"""Faults of the distributed robot with real node processes on loopback (plant, host, leg processes).

Every test finds a free port, keeps scouting off (SessionConfig's default), uses tcp/127.0.0.1
endpoints only, and stops every process it started by its own handle in ``finally``
(:class:`comms.processes.NodeProcesses`). Waits are on events with deadlines.

The robot walks the default scenario (no payload, tripod walk from t = 0.05 s); the whole
robot runs at about 0.05x real time distributed, so the simulated spans below are short.
"""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from comms.distributed import RunSpec, default_spec, save_spec
from comms.keys import Keys
from comms.processes import NodeProcesses, node_argv
from comms.schema import decode
from comms.session import SessionConfig, free_tcp_endpoint, open_session
from comms.udp import UdpMonitor

WALK_AT_S = 0.05
"""When the default scenario starts walking (s of plant time)."""


class Watcher:
    """Records every body state, gait phase and host health message with its arrival time."""

    def __init__(self, session: Any, keys: Keys) -> None:
        self.cond = threading.Condition()
        self.body: list[tuple[float, dict]] = []
        self.gait: list[tuple[float, dict]] = []
        self.health: list[tuple[float, dict]] = []
        self._subs = [
            session.declare_subscriber(keys.body_state, self._cb("body_state", self.body)),
            session.declare_subscriber(keys.gait_phase, self._cb("gait_phase", self.gait)),
            session.declare_subscriber(keys.node_health("host"), self._cb("node_health", self.health)),
        ]

    def _cb(self, kind: str, into: list) -> Callable[[Any], None]:
        def on_sample(sample: Any) -> None:
            now = time.perf_counter()
            msg = decode(kind, sample.payload.to_bytes())
            with self.cond:
                into.append((now, msg))
                self.cond.notify_all()

        return on_sample

    def wait(self, what: Callable[[], bool], timeout_s: float, label: str) -> None:
        with self.cond:
            if not self.cond.wait_for(what, timeout_s):
                raise AssertionError(f"timed out after {timeout_s} s waiting for {label}")

    def last_body(self) -> dict:
        with self.cond:
            return self.body[-1][1]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def _start(procs: NodeProcesses, spec: RunSpec, tmp: Path, groups: list[list[int]],
           plant_extra: list[str], host_extra: tuple[str, ...] = ()) -> tuple[str, Path, dict[int, Any],
                                                                             dict[str, list[str]]]:
    endpoint = free_tcp_endpoint()
    robot = f"fault{os.getpid()}"
    spec_path = save_spec(spec, tmp / "spec.pkl")
    trace = tmp / "trace.npz"
    procs.start("plant", node_argv("plant", endpoint, robot, spec_path,
                                   ["--trace", str(trace), "--stats", str(tmp / "stats.json"), *plant_extra]))
    procs.start("host", node_argv("host", endpoint, robot, spec_path, ["--rejoin-settle", "0.02", *host_extra]))
    by_leg: dict[int, Any] = {}
    argvs: dict[str, list[str]] = {}
    for g in groups:
        name = "legs" + "-".join(map(str, g))
        argv = node_argv("leg", endpoint, robot, spec_path, [*map(str, g), "--reference", "target"])
        node = procs.start(name, argv)
        argvs[name] = argv
        for i in g:
            by_leg[i] = node
    return endpoint, trace, by_leg, argvs


@pytest.mark.slow
@pytest.mark.parametrize("grouped", [False, True], ids=["per-leg", "grouped"])
def test_killed_leg_process_safe_stop_then_rejoin_and_walk_again(tmp_path: Path, grouped: bool) -> None:
    """The default deterministic timing: the dead leg is noticed through liveliness, not a deadline.

    ``grouped``: one message per leg process each way (``--leg-groups``, as ``naza walk --distributed`` runs).
    """
    spec = default_spec(duration_s=60.0, walk_at_s=WALK_AT_S)
    monitor = UdpMonitor(port=0)              # the host's UDP status datagrams, on loopback
    datagrams: list[Any] = []
    stop_monitor = threading.Event()
    receiver = threading.Thread(target=monitor.run, args=(600.0, datagrams.append, stop_monitor), daemon=True)
    receiver.start()
    with NodeProcesses(tmp_path) as procs:
        endpoint, trace_path, by_leg, argvs = _start(procs, spec, tmp_path, [[0, 1], [2], [3, 4, 5]],
                                                     ["--watchdog", "0.5",   # the default timing
                                                      *(["--leg-groups", "0-1,2,3-5"] if grouped else [])],
                                                     ("--udp", f"127.0.0.1:{monitor.port}"))
        keys = Keys(f"fault{os.getpid()}")
        with open_session(SessionConfig.connecting_to(endpoint, robot=keys.robot)) as session:
            w = Watcher(session, keys)
            try:
                # walking for a little while
                # (body state and gait phase arrive through two subscribers: wait for both)
                w.wait(lambda: bool(w.gait) and any(w.gait[-1][1]["in_swing"]) and bool(w.body)
                       and w.body[-1][1]["mode"] == "walking" and w.gait[-1][1]["t_s"] >= WALK_AT_S + 0.06,
                       120.0, "walking with a leg in swing")
                print(f"\nkill at t = {w.gait[-1][1]['t_s']:.4f} s, swing legs {w.gait[-1][1]['in_swing']}")
                z_before = w.last_body()["pose"][2]
                n_health = len(w.health)
                victim = by_leg[2]                               # in swing: the first tripod is 0, 2, 4
                t_kill = time.perf_counter()
                victim.proc.send_signal(signal.SIGKILL)          # the leg process dies mid-walk
                w.wait(lambda: any(h["state"] == "error" and "leg2" in h["detail"] for _, h in w.health[n_health:]),
                       5.0, "the host's fault report")
                t_seen = next(t for t, h in w.health[n_health:] if h["state"] == "error")
                latency_ms = (t_seen - t_kill) * 1e3
                print(f"leg process SIGKILLed -> host fault on node/host/health after {latency_ms:.1f} ms")
                assert latency_ms < 100.0   # the target: noticed through liveliness within 100 ms
                w.wait(lambda: w.body[-1][1]["mode"] == "safe_stop", 10.0, "mode safe_stop on body/state")
                t_stop = w.last_body()["t_s"]
                # the other legs hold the body for 0.2 s of plant time with leg 2 held at its last thrust
                w.wait(lambda: w.body[-1][1]["t_s"] >= t_stop + 0.2, 60.0, "plant time going on while stopped")
                with w.cond:
                    stopped = [m for _, m in w.body if m["mode"] == "safe_stop"]
                    frozen = [m for _, m in w.gait if m["t_s"] >= t_stop]
                z = np.array([m["pose"][2] for m in stopped])
                sag_mm = float(np.max(np.abs(z - z_before)) * 1e3)
                print(f"body height change while stopped: {sag_mm:.3f} mm over {stopped[-1]['t_s'] - t_stop:.3f} s")
                # 2 mm: five legs under position control hold the body (standing tracking is tens of
                # micrometres); a collapsing body would lose centimetres (free fall: 196 mm in 0.2 s)
                assert sag_mm < 2.0
                assert len({m["phase"] for m in frozen}) == 1            # the gait is frozen
                # restart the leg: it rejoins, the host resumes, the gait goes on
                procs.start("legs2-again", argvs["legs2"])
                w.wait(lambda: any(h["state"] == "ok" and "resumed" in h["detail"] for _, h in w.health),
                       60.0, "the host's resume")
                w.wait(lambda: w.body[-1][1]["mode"] == "walking", 10.0, "walking again")
                phase_frozen = frozen[-1]["phase"]
                t_resume = w.last_body()["t_s"]
                w.wait(lambda: w.gait[-1][1]["t_s"] >= t_resume + 0.03, 60.0, "walking after the resume")
                with w.cond:
                    after = [m["phase"] for _, m in w.gait if m["t_s"] > t_resume]
                assert after[-1] > phase_frozen                           # the gait goes on
                assert w.last_body()["mode"] == "walking"
            finally:
                w.close()
        plant = procs.nodes[0]
        procs.stop(plant)  # SIGTERM: the plant saves its trace and stats
    stop_monitor.set()
    receiver.join(5.0)
    monitor.close()
    modes = [d.msg["mode"] for d in datagrams if d.kind == "body_state"]
    (sender,) = monitor.summary()["senders"].values()
    print(f"UDP monitor: {sender['received']} datagrams, lost {sender['lost']}")
    assert "safe_stop" in modes and modes[-1] == "walking"   # the fault went to the monitor too
    stats = json.loads((tmp_path / "stats.json").read_text())
    events = [e[2] for e in stats["leg_events"] if e[1] == 2]
    assert events[0].startswith("lost") and events[-1] == "rejoined"
    assert stats["safe_stop"] is None and stats["absent_at_end"] == []
    assert trace_path.exists()


def late_legs(detail: str) -> list[int]:
    """The legs a plant health report names as late (``tick k: late commands from legs [3, 4]; ...``)."""
    m = re.search(r"late commands from legs \[([0-9, ]*)\]", detail)
    return [int(x) for x in m.group(1).split(",") if x.strip()] if m else []


@pytest.mark.slow
def test_late_leg_commands_hold_the_last_thrust_and_repeated_misses_stop_safely(tmp_path: Path) -> None:
    """A leg process frozen with SIGSTOP: its commands come late (really), then not at all.

    Realtime timing (a wall-clock deadline): the deterministic default would wait for the late
    commands instead of holding the last thrust.
    """
    spec = default_spec(duration_s=60.0, walk_at_s=WALK_AT_S)
    # wall clock: above a loaded machine's slowest ticks (tick p99 0.2 s with two busy processes beside
    # the run: at a 0.2 s deadline every leg missed commands before the freeze and leg 3 was dropped by it)
    deadline_s = 0.6
    with NodeProcesses(tmp_path) as procs:
        endpoint, trace_path, by_leg, _ = _start(procs, spec, tmp_path, [[0, 1, 2], [3], [4, 5]],
                                                 ["--timing", "realtime", "--deadline", str(deadline_s),
                                                  "--max-misses", "4"])
        keys = Keys(f"fault{os.getpid()}")
        victim = by_leg[3]
        with open_session(SessionConfig.connecting_to(endpoint, robot=keys.robot)) as session:
            w = Watcher(session, keys)
            plant_health: list[dict] = []
            sub = session.declare_subscriber(keys.node_health("plant"),
                                             lambda s: plant_health.append(decode("node_health", s.payload.to_bytes())))
            pace = threading.Event()
            try:
                w.wait(lambda: bool(w.body) and w.body[-1][1]["t_s"] >= 0.02, 120.0, "the run under way")
                # 1. frozen for 1.5 deadlines: one or two ticks miss, the last thrust is held, no stop
                victim.proc.send_signal(signal.SIGSTOP)
                pace.wait(1.5 * deadline_s)
                victim.proc.send_signal(signal.SIGCONT)
                t_mark = w.last_body()["t_s"]
                w.wait(lambda: w.body[-1][1]["t_s"] >= t_mark + 0.01, 30.0, "ticks after the short freeze")
                assert w.last_body()["mode"] != "safe_stop"
                # the health report travels on its own key and subscriber thread: it may land after
                # the body states that followed it, so it is waited for (generously), not raced
                def reports_leg_3_late() -> bool:
                    return any(3 in late_legs(h["detail"]) for h in list(plant_health))

                until = time.monotonic() + 10.0
                while not reports_leg_3_late() and time.monotonic() < until:
                    pace.wait(0.02)
                assert reports_leg_3_late(), plant_health
                # 2. frozen for 8 deadlines: four misses in a row drop the leg, the host stops safely
                n_health = len(w.health)
                victim.proc.send_signal(signal.SIGSTOP)
                w.wait(lambda: any(h["state"] == "error" and "missed 4 commands in a row" in h["detail"]
                                   for _, h in w.health[n_health:]), 8 * deadline_s + 5.0, "the host's safe stop")
                w.wait(lambda: w.body[-1][1]["mode"] == "safe_stop", 10.0, "mode safe_stop")
                victim.proc.send_signal(signal.SIGCONT)
                # 3. answering in time again, the leg rejoins and the host resumes
                w.wait(lambda: any("resumed" in h["detail"] for _, h in w.health[n_health:]), 60.0, "the resume")
            finally:
                if victim.proc.poll() is None:
                    victim.proc.send_signal(signal.SIGCONT)
                sub.undeclare()
                w.close()
        procs.stop(procs.nodes[0])  # SIGTERM: the plant saves its trace and stats
    stats = json.loads((tmp_path / "stats.json").read_text())
    print(f"\nleg 3 misses {stats['misses'][3]}, late {stats['late'][3]}, events "
          f"{[e[2][:40] for e in stats['leg_events']]}")
    # every tick the frozen leg did not answer in time is a miss; whether its stale answer then
    # also arrives (and counts as late) depends on where SIGSTOP caught it: not asserted
    assert stats["misses"][3] >= 1 + 4
    with np.load(trace_path) as tr:
        missed, thrust = tr["missed"], tr["thrust_n"]
    ticks = np.flatnonzero(missed[:, 3])
    assert ticks.size == stats["misses"][3] and ticks[0] > 0
    for k in ticks:        # every missed tick applied exactly the thrust of the tick before
        np.testing.assert_array_equal(thrust[k, 3], thrust[k - 1, 3])
    events = [e[2] for e in stats["leg_events"] if e[1] == 3]
    assert events[0].startswith("misses: leg 3") and events[-1] == "rejoined"
