"""The plant/leg lockstep with every node on its own zenoh session (one process).

Shows: the distributed trajectory equals the in-process one exactly; a late command is
counted and the last thrust held; consecutive misses and a lost leg node stop the plant
safely; malformed payloads on the subscribed keys are counted and change nothing.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from comms.keys import Keys
from comms.leg_node import LegNode
from comms.lockstep import LockstepConfig, LockstepError, SafeStop, max_abs_difference, run_in_process
from comms.messages import reference_message
from comms.plant_node import PlantNode
from comms.presence import alive_nodes, package_version, query_info
from comms.schema import encode
from comms.status import StatusSubscriber
from legs.interfaces import LegReference, LegSensors
from tests.rigs import LocalNetwork, SlowController, local_network, sine_reference, standin_controllers, standin_robot

N_LEGS = 2
N_TICKS = 200  # 0.1 s of plant time at 2 kHz


@dataclass
class Rig:
    """A plant node on the hub session and one leg node per leg on its own session."""

    net: LocalNetwork
    keys: Keys
    plant: PlantNode
    legs: list[LegNode]
    stops: list[SafeStop]
    stopped: threading.Event


@contextlib.contextmanager
def rig(robot: str, controllers: Sequence[Any], reference_fn: Callable[[float, int], LegReference] | None,
        config: LockstepConfig | None = None, initial_reference: LegReference | None = None) -> Iterator[Rig]:
    config = config or LockstepConfig()
    with local_network(robot) as net:
        keys = Keys(robot)
        stops: list[SafeStop] = []
        stopped = threading.Event()

        def on_stop(s: SafeStop) -> None:
            stops.append(s)
            stopped.set()

        plant = PlantNode(net.hub, standin_robot(len(controllers)), keys, config, on_safe_stop=on_stop)
        legs = [LegNode(net.join(), i, c, keys, reference_fn=reference_fn, initial_reference=initial_reference)
                for i, c in enumerate(controllers)]
        try:
            plant.wait_for_legs(10.0)
            yield Rig(net, keys, plant, legs, stops, stopped)
        finally:
            plant.close()  # disarms the liveliness stop first
            for node in legs:
                node.close()


def test_distributed_equals_in_process() -> None:
    ref = sine_reference(amp=0.01, freq_hz=2.0, axis="z", phase_per_leg_rad=0.5)
    local = run_in_process(standin_robot(N_LEGS), standin_controllers(N_LEGS), ref, N_TICKS)
    with rig("lockstep-eq", standin_controllers(N_LEGS), ref) as r:
        mon = StatusSubscriber(r.net.join(), r.keys)
        dist = r.plant.run(N_TICKS)
        assert mon.wait_for_keys([r.keys.leg_status(i) for i in range(N_LEGS)], 5.0)
        assert query_info(r.net.hub, r.keys, "leg1")["parameters"]["leg"] == 1
        info = query_info(r.net.hub, r.keys, "plant")
        assert info["version"] == package_version() and info["parameters"]["n_legs"] == N_LEGS
        assert alive_nodes(r.net.hub, r.keys) == ["leg0", "leg1", "plant"]
        stats = [(s.misses, s.late, s.rejected) for s in r.plant.stats]
        resends = [s.resends for s in r.plant.stats]
        commands = [n.commands for n in r.legs]
        mon.close()
    diff = max_abs_difference(local, dist)
    lat_local, lat_dist = local.latency_summary_us(), dist.latency_summary_us()
    print(f"\nlockstep {N_LEGS} legs x {N_TICKS} ticks: max |distributed - in-process| = {diff!r}")
    print(f"tick latency in-process  median {lat_local['median_us']:.0f} us  p99 {lat_local['p99_us']:.0f} us")
    print(f"tick latency distributed median {lat_dist['median_us']:.0f} us  p99 {lat_dist['p99_us']:.0f} us "
          f"(sessions in one process)")
    assert dist.n_ticks == N_TICKS and diff == 0.0
    print(f"readings resent (slow ticks or a dropped first message): {resends}")
    assert not dist.missed.any() and stats == [(0, 0, 0)] * N_LEGS and commands == [N_TICKS] * N_LEGS
    assert np.ptp(dist.lengths_m[:, 0, 0]) > 1e-3  # the legs did move


class SlowAt:
    """Wraps a controller; sleeps ``delay_s`` inside the update of one tick (a late slave CPU)."""

    def __init__(self, inner: Any, tick: int, delay_s: float) -> None:
        self.inner, self.tick, self.delay_s, self.calls = inner, tick, delay_s, 0
        self.config = inner.config

    def reset(self, t_s: float, sensors: LegSensors) -> None:
        self.inner.reset(t_s, sensors)

    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> Any:
        if self.calls == self.tick:
            time.sleep(self.delay_s)  # the fault under test, not a wait of the test
        self.calls += 1
        return self.inner.update(t_s, reference, sensors)


def test_late_command_is_counted_and_last_thrust_held() -> None:
    ref = sine_reference()
    deadline = 0.1
    ctrls = standin_controllers(N_LEGS)
    ctrls[1] = SlowAt(ctrls[1], tick=5, delay_s=1.3 * deadline)
    cfg = LockstepConfig(timing="realtime", deadline_s=deadline, max_consecutive_misses=3)
    with rig("lockstep-late", ctrls, ref, cfg) as r:
        health: list[dict] = []
        got_degraded = threading.Event()

        def on_health(sample: Any) -> None:
            msg = json.loads(sample.payload.to_bytes())
            health.append(msg)
            if msg["state"] == "degraded":
                got_degraded.set()

        hsub = r.net.join().declare_subscriber(r.keys.node_health("plant"), on_health)
        trace = r.plant.run(20)
        assert got_degraded.wait(5.0)
        hsub.undeclare()
        st = r.plant.stats
    assert trace.n_ticks == 20 and not r.stops
    assert st[0].misses == 0 and 1 <= st[1].misses <= 2 and st[1].miss_ticks[0] == 5
    assert st[1].late >= 1  # the tick-5 command came during tick 6 and was discarded
    assert trace.missed[5, 1] and not trace.missed[5, 0]
    np.testing.assert_array_equal(trace.thrust_n[5, 1], trace.thrust_n[4, 1])  # last safe thrust held
    assert any("late commands from legs [1]" in h["detail"] for h in health)


def test_slow_commands_are_waited_for_in_deterministic_timing() -> None:
    """A leg 0.2 s slow on three ticks (twice the realtime default deadline): no miss, the in-process trace."""
    ref = sine_reference()
    local = run_in_process(standin_robot(N_LEGS), standin_controllers(N_LEGS), ref, 30)
    ctrls: list[Any] = standin_controllers(N_LEGS)
    ctrls[1] = SlowController(ctrls[1], (5, 6, 20), 0.2)
    with rig("lockstep-det", ctrls, ref, LockstepConfig()) as r:
        dist = r.plant.run(30)
        st = r.plant.stats
    assert [s.misses for s in st] == [0, 0] and [s.late for s in st] == [0, 0] and not r.stops
    assert not dist.missed.any() and all(dist.tick_latency_s[k] >= 0.2 for k in (5, 6, 20))
    assert max_abs_difference(local, dist) == 0.0


def test_hung_leg_is_caught_by_the_watchdog_in_deterministic_timing() -> None:
    """A leg that stops answering (controller raising) is waited for ``watchdog_s``, then missed: safe stop."""
    ctrls = standin_controllers(N_LEGS)
    ctrls[1] = FailsFrom(ctrls[1], tick=10)
    cfg = LockstepConfig(watchdog_s=0.05, max_consecutive_misses=2)
    with rig("lockstep-watchdog", ctrls, sine_reference(), cfg) as r:
        trace = r.plant.run(100)
        assert r.stopped.wait(1.0)
    (stop,) = r.stops
    assert trace.n_ticks == 11 and trace.missed[10, 1] and not trace.missed[:10].any()
    assert trace.tick_latency_s[10] >= 0.05
    assert stop.leg == 1 and "missed 2 commands in a row (watchdog 0.05 s, tick 11)" in stop.reason


def test_resent_readings_are_answered_without_recomputing() -> None:
    ref = sine_reference()
    local = run_in_process(standin_robot(N_LEGS), standin_controllers(N_LEGS), ref, 20)
    cfg = LockstepConfig(resend_s=0.01)
    ctrls = standin_controllers(N_LEGS)
    ctrls[1] = SlowAt(ctrls[1], tick=3, delay_s=0.035)  # slower than resend_s
    with rig("lockstep-resend", ctrls, ref, cfg) as r:
        dist = r.plant.run(20)
        st = r.plant.stats[1]
        repeats, calls = r.legs[1].repeats, ctrls[1].calls
    assert st.resends >= 1 and repeats >= 1 and st.misses == 0 and calls == 20
    assert max_abs_difference(local, dist) == 0.0


class FailsFrom:
    """Wraps a controller; raises from one tick on (the slave CPU's controller is broken)."""

    def __init__(self, inner: Any, tick: int) -> None:
        self.inner, self.tick, self.calls = inner, tick, 0

    def reset(self, t_s: float, sensors: LegSensors) -> None:
        self.inner.reset(t_s, sensors)

    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> Any:
        self.calls += 1
        if self.calls > self.tick:
            raise ValueError("simulated controller fault")
        return self.inner.update(t_s, reference, sensors)


def test_consecutive_misses_trigger_safe_stop() -> None:
    ctrls = standin_controllers(N_LEGS)
    ctrls[1] = FailsFrom(ctrls[1], tick=10)
    cfg = LockstepConfig(timing="realtime", deadline_s=0.02, max_consecutive_misses=3)
    with rig("lockstep-misses", ctrls, sine_reference(), cfg) as r:
        trace = r.plant.run(100)
        assert r.stopped.wait(1.0)
        with pytest.raises(LockstepError, match="stopped safely: leg 1 \\('leg1'\\) missed 3 commands in a row"):
            r.plant.step()
        errors = r.legs[1].errors
    assert trace.n_ticks == 12 and trace.missed[10:12, 1].all()  # ticks 10, 11 held; 12 tripped
    (stop,) = r.stops
    assert stop.leg == 1 and stop.tick == 12 and errors == 3


def test_lost_leg_node_stops_the_plant() -> None:
    with rig("lockstep-lost", standin_controllers(N_LEGS), sine_reference()) as r:
        closed_at: list[float] = []

        def on_tick(tick: int) -> None:
            if tick == 20:
                closed_at.append(time.perf_counter())
                r.net.sessions[1].close()  # leg 1's whole session goes away

        trace = r.plant.run(N_TICKS, on_tick)
        assert r.stopped.wait(2.0)
    (stop,) = r.stops
    latency_ms = (stop.detected_s - closed_at[0]) * 1e3
    print(f"\nleg node loss (session closed) noticed through liveliness after {latency_ms:.2f} ms")
    assert stop.leg == 1 and "leg node 'leg1' (leg 1) lost" in stop.reason
    assert trace.n_ticks <= 22 and latency_ms < 100.0


def test_malformed_payloads_are_rejected_and_change_nothing() -> None:
    ref = sine_reference()
    local = run_in_process(standin_robot(N_LEGS), standin_controllers(N_LEGS), ref, 40)
    with rig("lockstep-bad", standin_controllers(N_LEGS), ref) as r:
        rogue = r.net.join()
        k = r.keys
        bad = [
            (k.leg_cmd(0), b"{oops"),
            (k.leg_cmd(0), b"[" * 100_000),
            (k.leg_cmd(1), encode("leg_sensors", {"t_s": 0.0, "tick": 0, "lengths_m": [1.0] * 6,
                                                  "rates_mps": [0.0] * 6, "hold_thrust_n": [0.0] * 6})),
            # (above: a wrong schema on a cmd key)
            (k.leg_cmd(1), b'{"schema":"naza.leg_cmd","v":1,"t_s":0,"tick":3,"thrust_n":[0,0,0,0,0,NaN]}'),
            (k.leg_cmd(0), encode("leg_cmd", {"t_s": 0.0, "tick": 10**9, "thrust_n": [0.0] * 6, "solve_us": 1.0,
                                              "ok": True, "status": "solved"})),  # future tick
            (k.leg_sensors(0), b'{"schema":"naza.leg_sensors","v":2,"t_s":0,"tick":0}'),
            (k.leg_sensors(1), b'{"schema":"naza.leg_sensors","v":7,"t_s":0,"tick":0,"lengths_m":[],"rates_mps":[]}'),
        ]
        pubs = {key: rogue.declare_publisher(key) for key, _ in bad}
        counters = {k.leg_cmd(0): r.plant.rejects, k.leg_cmd(1): r.plant.rejects,
                    k.leg_sensors(0): r.legs[0].rejects, k.leg_sensors(1): r.legs[1].rejects}

        def inject(key: str, payload: bytes) -> None:
            counter = counters[key]
            before = counter.total
            for _ in range(100):  # a link that just opened may drop the first puts: put until counted
                pubs[key].put(payload)
                if counter.wait_for_total(before + 1, 0.05):
                    return
            raise AssertionError(f"payload on {key} never arrived")

        def on_tick(tick: int) -> None:
            if tick == 10:
                for key, payload in bad:
                    inject(key, payload)

        dist = r.plant.run(40, on_tick)
        plant_rejects = r.plant.rejects.counts()
        leg_rejects = [n.rejects.counts() for n in r.legs]
        for p in pubs.values():
            p.undeclare()
    assert set(plant_rejects) == {(k.leg_cmd(0), "json"), (k.leg_cmd(0), "size"), (k.leg_cmd(1), "schema"),
                                  (k.leg_cmd(1), "nonfinite"), (k.leg_cmd(0), "tick")}
    assert [set(c) for c in leg_rejects] == [{(k.leg_sensors(0), "missing")}, {(k.leg_sensors(1), "version")}]
    assert max_abs_difference(local, dist) == 0.0 and not dist.missed.any()


def test_a_new_plant_run_resets_the_leg_nodes() -> None:
    """A second plant run equals an in-process second run with the same (reset) controllers.

    (Not a fresh controller's run: ``LegController.reset`` leaves solver state behind, which
    changes the second run even in process.)
    """
    ref = sine_reference()
    reused = standin_controllers(N_LEGS)
    local = run_in_process(standin_robot(N_LEGS), reused, ref, 30)
    local_again = run_in_process(standin_robot(N_LEGS), reused, ref, 30)
    with rig("lockstep-restart", standin_controllers(N_LEGS), ref) as r:
        first = r.plant.run(30)
        r.plant.close()
        again = PlantNode(r.net.hub, standin_robot(N_LEGS), r.keys)  # a fresh robot, tick 0 again
        try:
            again.wait_for_legs(10.0)
            second = again.run(30)
        finally:
            again.close()
        restarts = [n.restarts for n in r.legs]
    assert restarts == [1] * N_LEGS
    assert max_abs_difference(local, first) == 0.0 and max_abs_difference(local_again, second) == 0.0


class Recorder:
    """A stand-in controller that records the references it is given and holds zero thrust."""

    def __init__(self) -> None:
        self.refs: list[LegReference] = []

    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> Any:
        self.refs.append(reference)
        return type("Cmd", (), {"thrust_n": np.zeros(sensors.lengths_m.size)})()


def test_reference_topic_is_sampled_and_held() -> None:
    initial = LegReference(np.array([0.0, 0.0, -0.976, 0.0, 0.0, 0.0]))
    rec = Recorder()
    with rig("lockstep-ref", [rec], None, initial_reference=initial) as r:
        r.plant.run(3)
        new = LegReference(np.array([0.01, 0.0, -0.97, 0.0, 0.0, 0.0]), np.zeros(6), np.full(6, 0.02))
        for _ in range(100):  # put until it arrives (a fresh link may drop the first puts)
            r.net.hub.put(r.keys.leg_ref(0), encode("leg_ref", reference_message(0.0015, new)))
            if r.legs[0].wait_for_references(1, 0.05):
                break
        assert r.legs[0].references >= 1
        r.plant.run(2)
    assert [x is initial for x in rec.refs] == [True] * 3 + [False] * 2
    np.testing.assert_array_equal(rec.refs[-1].pose, new.pose)
    np.testing.assert_array_equal(rec.refs[-1].leg_velocity_mps, new.leg_velocity_mps)


def test_start_and_argument_errors() -> None:
    with local_network("lockstep-none") as net:
        plant = PlantNode(net.hub, standin_robot(2), Keys(net.robot))
        try:
            with pytest.raises(LockstepError, match=r"leg nodes \['leg0', 'leg1'\] did not appear within 0.2 s"):
                plant.wait_for_legs(0.2)
        finally:
            plant.close()
        with pytest.raises(ValueError, match="leg 0: give a reference_fn or an initial_reference"):
            LegNode(net.hub, 0, Recorder(), Keys(net.robot))
    with pytest.raises(ValueError, match="deadline_s must be a finite number > 0, got 0"):
        LockstepConfig(deadline_s=0)
    with pytest.raises(ValueError, match="max_consecutive_misses must be an integer >= 1, got 0"):
        LockstepConfig(max_consecutive_misses=0)
    with pytest.raises(ValueError, match="timing must be 'deterministic' or 'realtime', got 'fast'"):
        LockstepConfig(timing="fast")
    with pytest.raises(ValueError, match="watchdog_s must be a finite number > 0, got inf"):
        LockstepConfig(watchdog_s=float("inf"))
    det, rt = LockstepConfig(), LockstepConfig(timing="realtime", deadline_s=0.25)
    assert det.timing == "deterministic" and det.tick_wait_s == det.watchdog_s == 30.0
    assert rt.realtime and rt.tick_wait_s == 0.25 and rt.describe_wait() == "deadline 0.25 s"
