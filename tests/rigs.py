"""Test rigs: a stand-in robot of numpy legs, local Zenoh networks, the robot's nodes in one process.

Nothing here runs at import. The stand-in robot is :class:`comms.lockstep.LegPlantsRobot`
over :class:`sim.leg_plant.NumpyLegPlant` legs at their neutral pose; the networks are peer
sessions on ``tcp/127.0.0.1`` free ports with multicast scouting off.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import zenoh

from comms.keys import Keys
from comms.lockstep import LegPlantsRobot
from comms.node import SineReference
from comms.session import SessionConfig, free_tcp_endpoint, open_session
from legs.config import LegConfig
from legs.controller import ControllerConfig, LegController


def standin_robot(n_legs: int, leg: LegConfig | None = None) -> LegPlantsRobot:
    """``n_legs`` numpy leg plants (default leg, friction and actuator masses on) at neutral, t = 0."""
    from sim.leg_plant import NumpyLegPlant

    cfg = leg or LegConfig()
    return LegPlantsRobot([NumpyLegPlant(cfg) for _ in range(n_legs)], [cfg.neutral_pose()] * n_legs)


def standin_controllers(n_legs: int, leg: LegConfig | None = None, velocity_loop: str = "mpc") -> list[LegController]:
    """One fresh :class:`LegController` per leg, as ``naza node leg`` builds them."""
    cfg = leg or LegConfig()
    return [LegController(cfg, ControllerConfig(velocity_loop=velocity_loop), f"leg {i}") for i in range(n_legs)]


def sine_reference(amp: float = 0.01, freq_hz: float = 2.0, axis: str = "z", phase_per_leg_rad: float = 0.5,
                   leg: LegConfig | None = None) -> SineReference:
    """The :class:`SineReference` that ``naza node leg --reference sine`` builds from the same numbers."""
    cfg = leg or LegConfig()
    return SineReference(tuple(float(v) for v in cfg.neutral_pose()), axis, amp, freq_hz, phase_per_leg_rad)


class SlowController:
    """Wraps a leg controller; sleeps ``delay_s`` inside its update on the given calls (a slow slave CPU).

    Calls count from 0; a leg node calls ``update`` once per tick (a resent tick is answered from
    its cache), so call ``k`` is tick ``k`` as long as the node skips no tick (with a wall-clock
    deadline it may skip one after a late answer). Every other attribute is the wrapped controller's.
    """

    def __init__(self, inner: Any, calls: Collection[int], delay_s: float) -> None:
        self.inner, self.slow_calls, self.delay_s, self.calls = inner, frozenset(calls), delay_s, 0

    def update(self, t_s: float, reference: Any, sensors: Any) -> Any:
        if self.calls in self.slow_calls:
            time.sleep(self.delay_s)  # the fault under test, not a wait of the test
        self.calls += 1
        return self.inner.update(t_s, reference, sensors)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


@dataclass
class LocalNetwork:
    """A hub session listening on a free loopback port, and the config for others to join it."""

    endpoint: str
    """``tcp/127.0.0.1:<port>`` the hub listens on."""
    robot: str
    """Robot name of every session."""
    hub: zenoh.Session
    """The listening session."""
    sessions: list[zenoh.Session]
    """Sessions opened by :meth:`join` (closed with the network)."""

    def join(self) -> zenoh.Session:
        """Open one more peer session connected to the hub (listening on an ephemeral loopback port)."""
        session = open_session(SessionConfig.connecting_to(self.endpoint, robot=self.robot))
        self.sessions.append(session)
        return session


@contextlib.contextmanager
def local_network(robot: str) -> Iterator[LocalNetwork]:
    """A :class:`LocalNetwork`; every session is closed on exit, joined ones first."""
    endpoint = free_tcp_endpoint()
    hub = open_session(SessionConfig.listening_on(endpoint, robot=robot))
    net = LocalNetwork(endpoint, robot, hub, [])
    try:
        yield net
    finally:
        for session in reversed(net.sessions):
            session.close()
        hub.close()


def leg_node_command(index: int, endpoint: str, robot: str, extra: Sequence[str] = ()) -> list[str]:
    """The argv of ``python -m naza.node leg <index>`` connecting to ``endpoint``."""
    return [sys.executable, "-m", "naza.node", "leg", str(index), "--connect", endpoint, "--robot", robot, *extra]


@contextlib.contextmanager
def leg_node_processes(commands: Sequence[Sequence[str]], log_dir: Path) -> Iterator[list[subprocess.Popen[bytes]]]:
    """Start one process per command (stderr to ``log_dir/node<k>.log``); stop them all on exit.

    Each process is stopped by its own handle: SIGTERM, then SIGKILL after 5 s.
    """
    procs: list[subprocess.Popen[bytes]] = []
    logs: list[IO[bytes]] = []
    try:
        for k, argv in enumerate(commands):
            fh: IO[bytes] = open(log_dir / f"node{k}.log", "wb")  # noqa: SIM115 - closed in finally
            logs.append(fh)
            procs.append(subprocess.Popen(list(argv), stdout=subprocess.DEVNULL, stderr=fh))
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        for fh in logs:
            fh.close()


@dataclass
class RobotRig:
    """Plant, host and leg nodes of a robot run, each with its own session, all in this process."""

    plant: Any
    """The :class:`comms.plant_node.PlantNode`."""
    host: Any
    """The :class:`comms.host_node.HostNode`."""
    legs: list[Any]
    """The :class:`comms.leg_node.LegNode` s, index = leg."""
    bullet: Any
    """The :class:`sim.bullet_plant.BulletPlant`."""
    trace: Any
    """The :class:`robot.trace.RobotTrace` the plant node records."""
    network: LocalNetwork
    """The sessions (the plant's is the hub)."""


@contextlib.contextmanager
def robot_rig(spec: Any, robot: str, lockstep: Any = None,
              wrap_leg: Callable[[int, Any], Any] | None = None) -> Iterator[RobotRig]:
    """A :class:`RobotRig` of ``spec`` (a :class:`comms.distributed.RunSpec`) on loopback; closed on exit.

    The same nodes as ``naza walk --distributed`` runs as processes, built the same way
    (``lockstep`` default: ``LockstepConfig(leg_loss="hold")``, deterministic timing).
    ``wrap_leg(i, controller)``, when given, returns the controller leg node ``i`` runs (e.g. a
    :class:`SlowController`).
    """
    from comms.distributed import HOST_NODE, PLANT_NODE, initial_state_from_plant, robot_leg_controller
    from comms.host_node import HostNode
    from comms.leg_node import LegNode
    from comms.lockstep import LockstepConfig
    from comms.plant_node import PlantNode
    from naza.wiring import bullet_plant
    from robot.trace import RobotTrace

    bullet = bullet_plant(spec)
    nodes: list[Any] = []
    trace = RobotTrace()
    try:
        start = bullet.start
        with local_network(robot) as net:
            try:
                keys = Keys(robot)
                plant = PlantNode(net.hub, bullet, keys, lockstep or LockstepConfig(leg_loss="hold"),
                                  hold_thrusts=list(start.stance_thrust_n), name=PLANT_NODE, host_node=HOST_NODE,
                                  parameters={"initial_body_pose": start.body_pose.tolist(),
                                              "initial_foot_world": start.foot_world.tolist()},
                                  on_record=trace.append)
                nodes.append(plant)
                ctrls = [robot_leg_controller(spec.robot, i) for i in range(spec.robot.n_legs)]
                if wrap_leg is not None:
                    ctrls = [wrap_leg(i, c) for i, c in enumerate(ctrls)]
                legs = [LegNode(net.join(), i, c, keys, targets=True, seed_from_plant=True)
                        for i, c in enumerate(ctrls)]
                nodes.extend(legs)
                host_session = net.join()
                host = spec.make_host()
                pose, foot_world = initial_state_from_plant(host_session, keys, 10.0)
                host.reset(0.0, pose, foot_world)
                host_node = HostNode(host_session, host, keys)
                nodes.append(host_node)
                host_node.wait_for_links(10.0)
                plant.wait_for_legs(10.0)
                yield RobotRig(plant, host_node, legs, bullet, trace, net)
            finally:
                for node in reversed(nodes):  # before their sessions close
                    node.close()
    finally:
        bullet.world.close()
