"""Leg nodes as real processes (`python -m naza.node leg I ...`) in lockstep with a plant node.

Shows: the trajectory equals the in-process one exactly; killing a leg process is noticed
through liveliness (the latency is printed; its target, < 100 ms, is a speed figure shown by
``bench/distributed.py --kill-drill``) and triggers the safe stop; the nodes answer
`naza node list` and `naza node info`.

Nothing here depends on the machine's speed: the barrier's watchdog is the default, generous one
(a slow tick is waited for, never missed), so only the liveliness token can stop the plant, and
the listing and the info query get a few seconds (their replies travel between processes that a
loaded machine schedules late).
"""

from __future__ import annotations

import argparse
import json
import math
import threading
import time
from pathlib import Path

import pytest

from comms.cli import add_node_parser
from comms.keys import Keys
from comms.lockstep import LockstepConfig, SafeStop, max_abs_difference, run_in_process
from comms.plant_node import PlantNode
from naza.wiring import node_wiring
from tests.rigs import (
    leg_node_command,
    leg_node_processes,
    local_network,
    sine_reference,
    standin_controllers,
    standin_robot,
)

N_LEGS = 2
N_TICKS = 200
LIST_WINDOW_S = 3.0
"""How long ``naza node list`` collects tokens (s): a new session learns the tokens of processes that a
loaded machine may schedule late (the default 1 s once fell short)."""
SINE = {"amp": 0.01, "freq_hz": 2.0, "axis": "z", "phase_per_leg_rad": 0.5}
SINE_ARGS = ["--reference", "sine", "--amp", "0.01", "--freq", "2", "--axis", "z", "--phase-per-leg", "0.5"]


def _node_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    add_node_parser(sub, node_wiring())
    return parser.parse_args(["node", *argv])


def test_leg_processes_lockstep_and_kill(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    robot = "proc-test"
    keys = Keys(robot)
    local = run_in_process(standin_robot(N_LEGS), standin_controllers(N_LEGS), sine_reference(**SINE), N_TICKS)
    stops: list[SafeStop] = []
    stopped = threading.Event()

    def on_stop(s: SafeStop) -> None:
        stops.append(s)
        stopped.set()

    killed_at: list[float] = []
    with local_network(robot) as net:
        plant = PlantNode(net.hub, standin_robot(N_LEGS), keys, LockstepConfig(), on_safe_stop=on_stop)
        commands = [leg_node_command(i, net.endpoint, robot, SINE_ARGS) for i in range(N_LEGS)]
        try:
            with leg_node_processes(commands, tmp_path) as procs:
                t0 = time.perf_counter()
                plant.wait_for_legs(30.0)
                startup_s = time.perf_counter() - t0
                dist = plant.run(N_TICKS)
                misses = [s.misses for s in plant.stats]

                args = _node_args(["list", "--connect", net.endpoint, "--robot", robot, "--json", "--timeout",
                                   str(LIST_WINDOW_S)])
                assert args.func(args) == 0
                listed = json.loads(capsys.readouterr().out)
                args = _node_args(["info", "leg1", "--connect", net.endpoint, "--robot", robot, "--timeout", "10"])
                assert args.func(args) == 0
                info = json.loads(capsys.readouterr().out)

                def on_tick(tick: int) -> None:
                    if tick == N_TICKS + 10:
                        killed_at.append(time.perf_counter())
                        procs[1].kill()  # SIGKILL: no goodbye from leg 1

                more = plant.run(N_TICKS, on_tick)
                assert stopped.wait(5.0), "the killed leg was not noticed"
                assert procs[1].wait(5.0) != 0
                plant.close()  # disarm before leg 0 is stopped in its turn
                procs[0].terminate()
                assert procs[0].wait(10.0) == 0  # SIGTERM: clean exit
        finally:
            plant.close()
    logs = "\n".join(p.read_text() for p in sorted(tmp_path.glob("node*.log")))
    diff = max_abs_difference(local, dist)
    (stop,) = stops
    latency_ms = (stop.detected_s - killed_at[0]) * 1e3
    lat = dist.latency_summary_us()
    print(f"\nleg processes: start-up {startup_s:.2f} s; max |distributed - in-process| = {diff!r}")
    print(f"tick latency distributed (processes) median {lat['median_us']:.0f} us  p99 {lat['p99_us']:.0f} us")
    print(f"killed leg process noticed through liveliness after {latency_ms:.2f} ms")
    assert "leg0: ready" in logs and "leg1: ready" in logs, logs
    assert dist.n_ticks == N_TICKS and misses == [0, 0] and diff == 0.0, logs
    assert listed == ["leg0", "leg1", "plant"]
    assert info["node"] == "leg1" and info["parameters"]["leg"] == 1 and info["parameters"]["amp"] == 0.01
    assert stop.leg == 1 and "leg node 'leg1' (leg 1) lost" in stop.reason
    # the tick after the kill (or the one after it, when leg 1 still answered the first) waits for
    # leg 1 until its token goes: no tick is missed, none is run without it
    assert more.n_ticks <= 12 and [s.misses for s in plant.stats] == [0, 0]
    assert math.isfinite(latency_ms) and latency_ms > 0.0


def test_node_info_of_a_missing_node(capsys: pytest.CaptureFixture[str]) -> None:
    with local_network("proc-none") as net:
        args = _node_args(["info", "ghost", "--connect", net.endpoint, "--robot", net.robot, "--timeout", "0.3"])
        assert args.func(args) == 1
        args = _node_args(["list", "--connect", net.endpoint, "--robot", net.robot, "--timeout", "0.3"])
        assert args.func(args) == 0
    captured = capsys.readouterr()
    assert "node 'ghost' did not answer on naza/proc-none/node/ghost/info" in captured.err
    assert "no live node under naza/proc-none" in captured.out
