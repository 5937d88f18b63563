"""A secured robot run: TLS with mutual authentication and the access rules change nothing in the
trajectory, and keep a monitor and a wrong leg node out of the lockstep.

Reference: ``RobotRun.step`` in one process (``naza.wiring.run_reference``), which the plain
distributed run equals bit for bit (tests/test_comms_robot_lockstep.py). Tolerance 0.0: TLS only
wraps the same JSON bytes, so any difference is a bug.

Sessions: free ``tls/127.0.0.1`` ports, scouting off; every node and session is closed in
``finally``, every process stopped by the runner's handles.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from comms import certs
from comms.distributed import default_spec, run_distributed
from comms.keys import Keys
from comms.schema import encode
from comms.security import SecurityConfig
from comms.session import SessionConfig, free_tcp_endpoint, open_session, with_protocol
from naza.wiring import run_reference
from robot.trace import trace_difference

WAIT_S = 10.0   # deadline of each wait for links and status (a loaded 2-core machine)


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A robot CA with the plant, the host, six legs, two three-leg processes and a monitor."""
    d = tmp_path_factory.mktemp("pki") / "robot"
    certs.init_ca(d)
    for name, role in [("plant", "plant"), ("host", "host"), *((f"leg{i}", "leg") for i in range(6)),
                       ("legs0-2", "leg"), ("legs3-5", "leg"), ("ops", "monitor")]:
        certs.issue(d, name, role)
    return d


@contextlib.contextmanager
def secured_rig(spec: Any, robot: str, pki: Path) -> Iterator[dict[str, Any]]:
    """The plant, host and leg nodes of ``spec`` in this process, each with its own certificate.

    The same nodes as ``naza walk --distributed`` runs as processes, built as tests/rigs.py's
    ``robot_rig`` builds them, every session secured.
    """
    from comms.distributed import HOST_NODE, PLANT_NODE, initial_state_from_plant, robot_leg_controller
    from comms.host_node import HostNode
    from comms.leg_node import LegNode
    from comms.lockstep import LockstepConfig
    from comms.plant_node import PlantNode
    from naza.wiring import bullet_plant
    from robot.trace import RobotTrace

    n = spec.robot.n_legs
    ep = with_protocol(free_tcp_endpoint(), "tls")
    sessions: list[Any] = []
    nodes: list[Any] = []

    def join(name: str) -> Any:
        conf = SessionConfig.connecting_to(ep, robot=robot, security=SecurityConfig(pki, name, n))
        sessions.append(open_session(conf))
        return sessions[-1]

    bullet = bullet_plant(spec)
    trace = RobotTrace()
    keys = Keys(robot)
    try:
        start = bullet.start
        sessions.append(open_session(SessionConfig.listening_on(ep, robot=robot,
                                                                security=SecurityConfig(pki, "plant", n))))
        plant = PlantNode(sessions[0], bullet, keys, LockstepConfig(leg_loss="hold"),
                          hold_thrusts=list(start.stance_thrust_n), name=PLANT_NODE, host_node=HOST_NODE,
                          parameters={"initial_body_pose": start.body_pose.tolist(),
                                      "initial_foot_world": start.foot_world.tolist()}, on_record=trace.append)
        nodes.append(plant)
        legs = [LegNode(join(f"leg{i}"), i, robot_leg_controller(spec.robot, i), keys, targets=True,
                        seed_from_plant=True) for i in range(n)]
        nodes.extend(legs)
        host_session = join("host")
        host = spec.make_host()
        pose, foot_world = initial_state_from_plant(host_session, keys, WAIT_S)
        host.reset(0.0, pose, foot_world)
        host_node = HostNode(host_session, host, keys)
        nodes.append(host_node)
        host_node.wait_for_links(WAIT_S)
        plant.wait_for_legs(WAIT_S)
        yield {"plant": plant, "host": host_node, "legs": legs, "trace": trace, "join": join, "keys": keys}
    finally:
        for node in reversed(nodes):
            node.close()
        for s in reversed(sessions):
            s.close()
        bullet.world.close()


def test_a_monitor_and_a_wrong_leg_node_cannot_touch_a_secured_run(pki: Path) -> None:
    """A monitor publishes leg commands, targets, host commands and plant states, and leg 1's
    certificate publishes leg 0's command, on every tenth tick; the run equals the reference
    bit for bit, and the plant, host and leg 0 count no rejected payload: nothing reached them
    (on a plain bus the same payloads are counted: tests/test_comms_robot_lockstep.py). The
    monitor meanwhile reads the legs' status, as ``naza status`` does.
    """
    from comms.status import StatusSubscriber

    spec = default_spec(duration_s=0.03, walk_at_s=0.01)
    ref, _ = run_reference(spec)
    robot = f"tls{os.getpid()}"
    with secured_rig(spec, robot, pki) as rig:
        k, plant = rig["keys"], rig["plant"]
        monitor, impostor = rig["join"]("ops"), rig["join"]("leg1")
        status = StatusSubscriber(monitor, k)
        cmd = encode("leg_cmd", {"t_s": 0.0, "tick": 0, "thrust_n": [500.0] * 6, "solve_us": 1.0, "ok": True,
                                 "status": "solved"})
        rogue = [(monitor, k.leg_cmd(0), cmd), (monitor, k.leg_cmd(0), b"{not json"),
                 (monitor, k.leg_target(0), b"{not json"), (monitor, k.host_cmd, b"{not json"),
                 (monitor, k.plant_state, b"{not json"), (impostor, k.leg_cmd(0), b"{not json"),
                 (impostor, k.leg_cmd(0), cmd)]
        pubs = [(s.declare_publisher(key), payload) for s, key, payload in rogue]
        try:
            for tick in range(len(ref["t_s"])):
                if tick % 10 == 5:
                    for pub, payload in pubs:
                        pub.put(payload)
                assert plant.step(), f"tick {tick}: the plant stopped: {plant.safe_stop}"
            assert status.wait_for_keys([k.leg_status(i) for i in range(spec.robot.n_legs)], WAIT_S)
            trace = rig["trace"].arrays()
            counted = {"plant": plant.rejects.total, "host": rig["host"].rejects.total,
                       "leg0": rig["legs"][0].rejects.total}
            stats = plant.stats[0]
        finally:
            status.close()
    diff = trace_difference(ref, trace)
    assert diff == dict.fromkeys(diff, 0.0)
    assert counted == {"plant": 0, "host": 0, "leg0": 0}
    # nor did a well-formed command for an old tick arrive (it would count as late); resends and duplicates
    # are left out: the plant resends a reading whose answer takes over 20 ms, which load alone causes, and
    # the leg answers the resent reading again (a duplicate)
    assert (stats.misses, stats.late, stats.rejected) == (0, 0, 0)


@pytest.mark.slow
def test_a_secured_distributed_run_walks_the_in_process_trajectory(pki: Path, tmp_path: Path) -> None:
    """``naza walk --distributed --secure DIR``'s runner: plant, host and two three-leg processes over TLS."""
    spec = default_spec(duration_s=0.05, walk_at_s=0.02)
    ref, _ = run_reference(spec)
    res = run_distributed(spec, legs_per_process=3, robot=f"tlsd{os.getpid()}", secure=pki, workdir=tmp_path)
    diff = trace_difference(ref, res.trace)
    assert len(res.trace["t_s"]) == len(ref["t_s"]) == 100
    assert diff == dict.fromkeys(diff, 0.0)
    assert res.stats["misses"] == [0] * 6 and res.stats["rejected"] == 0
    argv = json.dumps([p.read_text(errors="replace") for p in tmp_path.glob("*.log")])
    assert "TLS as 'plant'" in argv and "TLS as 'host'" in argv          # the nodes did run secured
    assert "PRIVATE KEY" not in argv
