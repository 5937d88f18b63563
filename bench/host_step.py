"""Benchmark: the host stage alone (supervisor, host and gait) per 0.5 ms tick, standing and walking.

The host is ticked exactly as :class:`robot.tick.LocalControl` ticks it (``HostSupervisor.step`` on a
:class:`robot.tick.PlantState`, which runs :func:`robot.tick.host_step`), without PyBullet and
without the leg controllers: the plant state is the host's own body reference with every wheel on
the ground (standing and walking read neither; wheel mode levels on the measured pose, so its
figures here are those of a perfect plant). The robot stands for ``--seconds`` and then walks
(``--gait``, the paper's 0.32 m stride) for ``--seconds``; each tick is timed on the wall clock
and on this thread's CPU time (``time.thread_time``, which other load does not inflate). The mean
counts every tick, the max shows the slowest (a first tick that loads compiled code shows there).

    python bench/host_step.py [--seconds 2] [--gait tripod] [--json] [--profile runs/host.prof]

``--profile`` runs cProfile over the walking phase instead and writes its statistics there
(the table printed sorted by own time); the timings are then not representative.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys
import time
from typing import Any

import numpy as np

from gait.config import GaitConfig
from gait.patterns import make_gait, speed_for_stride
from robot.config import RobotConfig
from robot.frames import foot_world_from_leg
from robot.host import HostController
from robot.supervisor import HostSupervisor
from robot.tick import PlantState

try:
    from bench import stage_timing as st
except ImportError:  # run as a script without the project root on the path
    import stage_timing as st  # type: ignore[no-redef]

SAMPLE_TIME_S = 5e-4
"""The control period (s)."""
STRIDE_M = 0.32
"""The paper's stride (m)."""


def standing_start(robot: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
    """Level body pose ``(6,)`` with every wheel on flat ground and the feet ``(n_legs, 6)`` in the world."""
    leg = robot.leg.neutral_pose()
    hips = robot.hips_m()
    z = float(-(hips[0, 2] + leg[2]) + robot.foot_to_wheel_contact_m())
    body = np.array([0.0, 0.0, z, 0.0, 0.0, 0.0])
    return body, np.array([foot_world_from_leg(robot, i, body, leg) for i in range(robot.n_legs)])


def _state(host: HostController, t_s: float, n: int) -> PlantState:
    body = host.body_reference(t_s)[0]
    return PlantState(t_s, np.ones(n, dtype=bool), body, np.zeros(6), np.full(n, 1.0))


def run(seconds: float, gait: str, profile: str | None = None) -> dict[str, Any]:
    """Stand ``seconds`` then walk ``seconds``; per phase the tick figures (us)."""
    robot = RobotConfig()
    host = HostController(robot)
    sup = HostSupervisor(host)
    body, feet = standing_start(robot)
    host.reset(0.0, body, feet)
    n_ticks = int(round(seconds / SAMPLE_TIME_S))
    out: dict[str, Any] = {"seconds": seconds, "gait": gait, "machine": st.machine_line(st.machine())}
    k = 0
    for phase in ("stand", "walk"):
        if phase == "walk":
            pattern = make_gait(gait, robot.n_legs)
            cfg = GaitConfig(gait=gait)
            speed = speed_for_stride(STRIDE_M, cfg.arch.duration_s, pattern.duty_factor)
            host.start_walking(k * SAMPLE_TIME_S, cfg, np.array([speed, 0.0, 0.0]))
        wall = np.empty(n_ticks)
        cpu = np.empty(n_ticks)
        prof = cProfile.Profile() if (profile and phase == "walk") else None
        if prof is not None:
            prof.enable()
        for j in range(n_ticks):
            state = _state(host, k * SAMPLE_TIME_S, robot.n_legs)
            w0, c0 = time.perf_counter(), time.thread_time()
            sup.step(state)
            cpu[j] = time.thread_time() - c0
            wall[j] = time.perf_counter() - w0
            k += 1
        if prof is not None:
            prof.disable()
            prof.dump_stats(profile)
            pstats.Stats(prof).sort_stats("tottime").print_stats(30)
        out[phase] = {name: {"median_us": float(np.median(x) * 1e6), "p99_us": float(np.percentile(x, 99) * 1e6),
                             "mean_us": float(np.mean(x) * 1e6), "max_us": float(np.max(x) * 1e6)}
                      for name, x in (("wall", wall), ("cpu", cpu))}
        out[phase]["mode"] = host.mode.value
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the host's per-tick figures, standing and walking."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per phase (s)")
    p.add_argument("--gait", default="tripod", help="gait to walk (tripod, ripple, wave)")
    p.add_argument("--profile", default=None, help="cProfile the walking phase into this file")
    p.add_argument("--json", action="store_true", help="print JSON")
    args = p.parse_args(argv)
    if not args.seconds > 0:
        print(f"--seconds must be > 0, got {args.seconds}", file=sys.stderr)
        return 2
    res = run(args.seconds, args.gait, args.profile)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"host stage per 0.5 ms tick ({res['machine']}), {args.seconds:g} s each, gait {args.gait}")
    print(f"{'phase':<6} {'clock':<5} {'median us':>10} {'p99 us':>10} {'mean us':>10} {'max us':>10}")
    for phase in ("stand", "walk"):
        for clock in ("wall", "cpu"):
            f = res[phase][clock]
            print(f"{phase:<6} {clock:<5} {f['median_us']:10.1f} {f['p99_us']:10.1f} {f['mean_us']:10.1f} "
                  f"{f['max_us']:10.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
