"""The distributed PyBullet robot steps through exactly the in-process trajectory.

Reference: ``RobotRun.step`` in one process (``naza.wiring.run_reference``). Distributed:
the plant, host and leg nodes with their own sessions, in this process (``robot_rig``) or as
separate processes (``run_distributed``). JSON round-trips floats exactly and every node runs
the in-process arithmetic on the same numbers, so the tolerance is 0.0: any difference is a bug.

Sessions: free loopback ports, scouting off; every node and process is closed or stopped in
``finally`` (the rig's and the runner's context managers).
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest

from comms.binary import BINARY_KINDS
from comms.distributed import default_spec, run_distributed
from comms.lockstep import LockstepConfig
from comms.processes import leg_groups
from comms.schema import MAX_PAYLOAD_BYTES, encode
from comms.wire import codec
from naza.wiring import run_reference
from robot.trace import trace_difference
from tests.rigs import SlowController, robot_rig


@pytest.mark.slow
def test_distributed_processes_walk_the_in_process_trajectory() -> None:
    spec = default_spec(duration_s=0.3, walk_at_s=0.1)   # 0.1 s standing, then the first 0.2 s of a tripod walk
    ref, ref_wall = run_reference(spec)
    res = run_distributed(spec, legs_per_process=1, robot=f"same{os.getpid()}")
    diff = trace_difference(ref, res.trace)
    st = res.stats
    print(f"\n{len(ref['t_s'])} ticks: in-process {ref_wall:.1f} s, distributed {st['wall_s']:.1f} s stepping "
          f"(RTF {st['rtf']:.3f}), barrier median {st['barrier_median_us']:.0f} us p99 {st['barrier_p99_us']:.0f} us, "
          f"max difference {max(diff.values())}")
    assert len(res.trace["t_s"]) == len(ref["t_s"]) == 600
    assert diff == dict.fromkeys(diff, 0.0)
    assert st["misses"] == [0] * 6 and st["safe_stop"] is None
    assert np.max(ref["body_pose"][:, 0]) > ref["body_pose"][0, 0]  # it did start walking forward


def test_leg_groups() -> None:
    assert leg_groups(6, 1) == [[0], [1], [2], [3], [4], [5]]
    assert leg_groups(6, 4) == [[0, 1, 2, 3], [4, 5]]
    with pytest.raises(ValueError, match="legs_per_process must be an integer in 1..6, got 7"):
        leg_groups(6, 7)


def test_bad_payloads_on_every_robot_key_are_rejected_counted_and_change_nothing() -> None:
    """Malformed, oversized and wrong-schema payloads on plant/state, host/cmd and leg/<i>/target.

    Sessions in one process (the same nodes as the processes); the run must still equal the
    in-process reference bit for bit.
    """
    spec = default_spec(duration_s=0.03, walk_at_s=0.01)
    ref, _ = run_reference(spec)
    n = len(ref["t_s"])
    robot = f"bad{os.getpid()}"
    with robot_rig(spec, robot) as rig:
        k = rig.plant.keys
        rogue = rig.network.join()
        good_state = json.loads(encode("plant_state", {
            "t_s": 0.0, "tick": 0, "contacts": [True] * 6, "body_pose": [0.0] * 6, "body_twist": [0.0] * 6,
            "wheel_loads_n": [1300.0] * 6, "legs_answering": [True] * 6, "fault": ""}))
        bad = [
            (k.plant_state, b"{not json", "json"),
            (k.plant_state, b" " * (MAX_PAYLOAD_BYTES + 1), "size"),
            (k.plant_state, json.dumps({**good_state, "v": 9}).encode(), "version"),
            (k.plant_state, json.dumps({**good_state, "contacts": [1] * 6}).encode(), "type"),
            (k.host_cmd, encode("leg_cmd", {"t_s": 0.0, "tick": 0, "thrust_n": [0.0] * 6, "solve_us": 1.0,
                                            "ok": True, "status": "solved"}), "schema"),
            (k.host_cmd, json.dumps({"schema": "naza.host_cmd", "v": 2, "t_s": 0.0, "tick": 0,
                                     "wheel_modes": ["fly"] * 6, "wheel_speeds_radps": [0.0] * 6,
                                     "mode": "walking", "body_ref": [0.0] * 6, "foot_ref": [0.0] * 36,
                                     "stance_w": [1.0] * 6}).encode(), "choice"),
            (k.leg_target(2), b'{"schema":"naza.leg_target","v":1,"t_s":0,"tick":0}', "missing"),
            (k.leg_target(2), b'{"schema":"naza.leg_target","v":1,"t_s":NaN,"tick":0,"pose":[0,0,0,0,0,0],'
                              b'"pose_rate":[0,0,0,0,0,0],"leg_velocity_mps":null,"external_wrench_n":null}',
             "nonfinite"),
        ]
        pubs = {key: rogue.declare_publisher(key) for key, _, _ in bad}
        counters = {k.plant_state: rig.host.rejects, k.host_cmd: rig.plant.rejects,
                    k.leg_target(2): rig.legs[2].rejects}
        normalised = {kind: codec(kind).normalised for kind in BINARY_KINDS}
        for tick in range(n):
            if tick % 10 == 5:   # between ticks, on the live keys
                for key, payload, _ in bad:
                    pubs[key].put(payload)
            assert rig.plant.step(), f"tick {tick}: the plant stopped: {rig.plant.safe_stop}"
        for key, _, _ in bad:   # every bad payload was put 3 times; each one counted (delivery: at least one)
            assert counters[key].wait_for_total(1, 5.0)
        got = {(key, problem) for c in counters.values() for (key, problem) in c.counts()}
        assert {(key, problem) for key, _, problem in bad} <= got
        trace = rig.trace.arrays()
    # every message the nodes built took the binary codec's own checks (none handed to the schema)
    assert {kind: codec(kind).normalised for kind in BINARY_KINDS} == normalised
    assert trace_difference(ref, trace) == dict.fromkeys(trace_difference(ref, trace), 0.0)


SLOW_LEG = 2
SLOW_TICKS = (25, 35, 45)   # while walking (from tick 20)
SLOW_S = 0.2                # twice the old default deadline (0.1 s) of the robot rig


def _run_with_a_slow_leg(lockstep: LockstepConfig, robot: str) -> tuple[dict, dict, list, object, list[float]]:
    """60 ticks of the robot with leg 2's controller sleeping SLOW_S on SLOW_TICKS; the reference too."""
    spec = default_spec(duration_s=0.03, walk_at_s=0.01)
    ref, _ = run_reference(spec)

    def wrap(i: int, ctrl: object) -> object:
        return SlowController(ctrl, SLOW_TICKS, SLOW_S) if i == SLOW_LEG else ctrl

    with robot_rig(spec, robot, lockstep, wrap_leg=wrap) as rig:
        walls = []
        for tick in range(len(ref["t_s"])):
            t0 = time.perf_counter()
            assert rig.plant.step(), f"tick {tick}: the plant stopped: {rig.plant.safe_stop}"
            walls.append(time.perf_counter() - t0)
        trace = rig.trace.arrays()
        stats = list(rig.plant.stats)
        host_stats = rig.plant.host_stats
    return ref, trace, stats, host_stats, walls


def test_a_slow_leg_changes_nothing_in_deterministic_timing() -> None:
    """The default timing waits for a command however late: no miss, the in-process trajectory exactly."""
    ref, trace, stats, host_stats, walls = _run_with_a_slow_leg(LockstepConfig(leg_loss="hold"),
                                                                f"slowdet{os.getpid()}")
    diff = trace_difference(ref, trace)
    print(f"\ntick 0 took {walls[0]:.3f} s, the slow ticks {[round(walls[k], 3) for k in SLOW_TICKS]} s; "
          f"max difference {max(diff.values())}")
    assert all(walls[k] >= SLOW_S for k in SLOW_TICKS)   # the barrier did wait for the slow leg
    assert [s.misses for s in stats] == [0] * 6 and host_stats.misses == 0
    assert not trace["missed"].any()
    assert diff == dict.fromkeys(diff, 0.0)


def test_a_slow_leg_is_held_and_counted_in_realtime_timing() -> None:
    """The same slow leg with a 0.1 s wall-clock deadline: the late ticks hold its last thrust, counted."""
    cfg = LockstepConfig(timing="realtime", deadline_s=0.1, leg_loss="hold")
    ref, trace, stats, _, _ = _run_with_a_slow_leg(cfg, f"slowrt{os.getpid()}")
    missed, thrust = trace["missed"], trace["thrust_n"]
    st = stats[SLOW_LEG]
    print(f"\nrealtime: leg {SLOW_LEG} missed ticks {st.miss_ticks}, late {st.late}")
    # (after a late answer the leg node may skip a tick, so its later slow calls can fall a tick later)
    assert missed[SLOW_TICKS[0], SLOW_LEG] and st.misses >= len(SLOW_TICKS) and st.late >= 1
    assert st.misses == int(missed[:, SLOW_LEG].sum()) == len(st.miss_ticks)
    for k in np.flatnonzero(missed[1:, SLOW_LEG]) + 1:
        np.testing.assert_array_equal(thrust[k, SLOW_LEG], thrust[k - 1, SLOW_LEG])   # last thrust held
    assert trace_difference(ref, trace)["thrust_n"] > 0.0   # the held thrust departs from the reference


def test_spec_from_a_named_scenario_carries_its_parts() -> None:
    from naza.wiring import spec_from_scenario
    from sim.scenario import load_scenario

    sc = load_scenario("tripod")
    spec = spec_from_scenario("tripod", duration_s=0.5)
    assert spec.robot == sc.robot and spec.gait == sc.gait and spec.world == sc.world
    assert spec.mission.steps == sc.mission().steps and spec.duration_s == 0.5
