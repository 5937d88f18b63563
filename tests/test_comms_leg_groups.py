"""Legs grouped per leg process: one readings and one commands message per group and tick, one target message.

The nodes are the ones ``naza walk --distributed`` runs as processes (a plant with
``leg_groups``, a host with ``one_target_message``, one :class:`comms.leg_group.LegGroupNode` per
group), here each with its own session in this process. JSON round-trips floats exactly and every
node runs the in-process arithmetic on the same numbers, so the tolerance against the in-process
reference is 0.0. Sessions: a free loopback port, scouting off; every node is closed before its
session, every session on exit (``tests.rigs.local_network``).
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from comms.distributed import (
    HOST_NODE,
    PLANT_NODE,
    default_spec,
    initial_readings,
    initial_state_from_plant,
    plant_parameters,
    robot_leg_controller,
)
from comms.keys import Keys, check_leg_groups
from comms.leg_group import LegGroupNode
from comms.lockstep import LockstepConfig
from comms.plant_node import PlantNode
from comms.schema import encode
from naza.wiring import bullet_plant, run_reference
from robot.trace import RobotTrace, trace_difference
from tests.rigs import local_network

GROUPS = [[0, 1, 2], [3, 4, 5]]


@contextlib.contextmanager
def grouped_rig(spec: Any, robot: str, on_leg_lost: Any = None
                ) -> Iterator[tuple[PlantNode, Any, list[LegGroupNode], RobotTrace, Any]]:
    """Plant, host and two three-leg groups of ``spec``, each its own session; closed on exit."""
    from comms.host_node import HostNode

    bullet = bullet_plant(spec)
    trace = RobotTrace()
    nodes: list[Any] = []
    try:
        start = bullet.start
        readings = bullet.read()
        with local_network(robot) as net:
            try:
                keys = Keys(robot)
                plant = PlantNode(net.hub, bullet, keys, LockstepConfig(leg_loss="hold"),
                                  hold_thrusts=list(start.stance_thrust_n), name=PLANT_NODE, host_node=HOST_NODE,
                                  parameters={"initial_body_pose": start.body_pose.tolist(),
                                              "initial_foot_world": start.foot_world.tolist(),
                                              "initial_lengths_m": [r.lengths_m.tolist() for r in readings],
                                              "initial_rates_mps": [r.rates_mps.tolist() for r in readings]},
                                  on_record=trace.append, leg_groups=GROUPS, on_leg_lost=on_leg_lost)
                nodes.append(plant)
                groups = []
                for g in GROUPS:
                    session = net.join()
                    params = plant_parameters(session, keys, 10.0)
                    assert params["leg_groups"] == GROUPS
                    starts = initial_readings(params)
                    groups.append(LegGroupNode(session, g, [robot_leg_controller(spec.robot, i) for i in g], keys,
                                               start_readings=[starts[i] for i in g]))
                nodes.extend(groups)
                host_session = net.join()
                host = spec.make_host()
                pose, feet = initial_state_from_plant(host_session, keys, 10.0)
                host.reset(0.0, pose, feet)
                host_node = HostNode(host_session, host, keys, one_target_message=True)
                nodes.append(host_node)
                host_node.wait_for_links(10.0)
                plant.wait_for_legs(10.0)
                yield plant, host_node, groups, trace, net
            finally:
                for node in reversed(nodes):
                    node.close()
    finally:
        bullet.world.close()


def test_grouped_nodes_walk_the_in_process_trajectory_and_refuse_bad_group_payloads() -> None:
    spec = default_spec(duration_s=0.03, walk_at_s=0.01)
    ref, _ = run_reference(spec)
    n = len(ref["t_s"])
    robot = f"grp{os.getpid()}"
    with grouped_rig(spec, robot) as (plant, host, groups, trace, net):
        k = plant.keys
        rogue = net.join()
        good_cmd = json.loads(encode("group_cmd", {"t_s": 0.0, "tick": 0, "legs": [3], "thrust_n": [0.0] * 6,
                                                   "solve_us": [1.0], "ok": [True], "status": ["solved"]}))
        good_sens = json.loads(encode("group_sensors", {"t_s": 0.0, "tick": 0, "legs": [0, 1, 2],
                                                        "lengths_m": [1.0] * 18, "rates_mps": [0.0] * 18,
                                                        "hold_thrust_n": [0.0] * 18}))
        bad = [
            (k.group_cmd([3, 4, 5]), b"{not json", "json"),
            (k.group_cmd([3, 4, 5]), json.dumps({**good_cmd, "legs": [0]}).encode(), "legs"),       # not its legs
            (k.group_cmd([3, 4, 5]), json.dumps({**good_cmd, "solve_us": [1.0, 2.0]}).encode(), "length"),
            (k.group_cmd([3, 4, 5]), json.dumps({**good_cmd, "ok": [1]}).encode(), "type"),
            (k.group_sensors([0, 1, 2]), json.dumps({**good_sens, "legs": [3, 4, 5]}).encode(), "legs"),
            (k.group_sensors([0, 1, 2]), json.dumps({**good_sens, "rates_mps": [0.0] * 12}).encode(), "length"),
            (k.group_sensors([0, 1, 2]), json.dumps({**good_sens, "v": 3}).encode(), "version"),
            (k.legs_target, b'{"schema":"naza.legs_target","v":1,"t_s":0,"tick":0}', "missing"),
        ]
        pubs = {key: rogue.declare_publisher(key) for key, _, _ in bad}
        counters = {k.group_cmd([3, 4, 5]): plant.rejects, k.group_sensors([0, 1, 2]): groups[0].rejects,
                    k.legs_target: groups[1].rejects}
        for tick in range(n):
            if tick % 10 == 5:   # between ticks, on the live keys
                for key, payload, _ in bad:
                    pubs[key].put(payload)
            assert plant.step(), f"tick {tick}: the plant stopped: {plant.safe_stop}"
        for c in counters.values():
            assert c.wait_for_total(1, 5.0)
        got = {(key, problem) for c in counters.values() for (key, problem) in c.counts()}
        assert {(key, problem) for key, _, problem in bad} <= got
        arrays = trace.arrays()
        assert [s.misses for s in plant.stats] == [0] * 6
        # (a node counts a tick once its answer is out, which may be just after the plant has it)
        assert all(leg.wait_for_tick(n - 1, 5.0) for g in groups for leg in g.nodes)
        assert host.wait_for_tick(n - 1, 5.0) and host.ticks == n
    diff = trace_difference(ref, arrays)
    assert len(arrays["t_s"]) == n and diff == dict.fromkeys(diff, 0.0)


def test_a_group_that_leaves_takes_its_legs_out_by_liveliness() -> None:
    """Closing a three-leg group withdraws its legs' tokens: the plant drops those legs at once and holds them."""
    spec = default_spec(duration_s=0.02, walk_at_s=0.01)
    lost = threading.Event()
    dropped: list[int] = []

    def on_lost(leg: int, reason: str) -> None:
        dropped.append(leg)
        if len(dropped) == 3:
            lost.set()

    with grouped_rig(spec, f"grplost{os.getpid()}", on_lost) as (plant, host, groups, trace, net):
        for _ in range(5):
            assert plant.step()
        groups[1].close()
        assert lost.wait(5.0), f"legs dropped: {dropped}"
        assert sorted(dropped) == [3, 4, 5] and sorted(plant.absent) == [3, 4, 5]
        for _ in range(3):   # the plant steps on, the other group answering, the lost legs held
            assert plant.step()
        held = trace.arrays()["thrust_n"]
        np.testing.assert_array_equal(held[-1, 3:], held[-2, 3:])
        assert [s.misses for s in plant.stats][:3] == [0, 0, 0]


def test_leg_groups_must_cover_the_legs_in_order() -> None:
    assert check_leg_groups([[0, 1, 2], (3, 4, 5)], 6) == GROUPS
    with pytest.raises(ValueError, match="must cover legs 0..5 once each"):
        check_leg_groups([[0, 1, 2], [3, 4]], 6)
    with pytest.raises(ValueError, match="one run of consecutive legs"):
        check_leg_groups([[0, 2, 1], [3, 4, 5]], 6)
