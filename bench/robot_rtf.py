"""Benchmark: real-time factor of the whole PyBullet robot (sim/pybullet_robot.py).

The robot stands on flat ground, wheels locked, for N simulated seconds at 0.5 ms control
periods under the trivial force law of the tests:
static thrusts plus a little actuator damping and stiffness (``sim.length_hold.LengthHold``,
K = 2e4 N/m, D = 1e3 N s/m), every tick: read() -> force law -> apply() -> advance(). Some
stiffness is needed: pushing actuators under constant thrust have a negative geometric
stiffness (-f / l each), so with K = 0 and no actuator friction the standing robot drifts off
within seconds (1 m in 5 s). It reports the real-time factor (on wall time, and on this
process's CPU time, which other load on a shared machine does not inflate), the cost per tick
of the physics (advance) and of the sensing (read), the closure drift, the body drift, the
statics and the peak resident memory.

    python bench/robot_rtf.py [--seconds 5] [--payload-kg 0] [--physics fast|reference] [--substeps 1]
                              [--iterations 20] [--robot-run] [--json]

The world's solver settings come from the physics profile (``--physics``, default ``fast``:
one 0.5 ms step of 20 iterations; ``reference``: two 0.25 ms steps of 50), ``--substeps`` and
``--iterations`` override one of them.

A controller can replace the force law: :func:`run` takes ``per_tick``, a callable
``(t_s, sensors, robot) -> thrusts (n_legs, 6)`` called once per control period (the hook for
the six leg MPCs); its cost is reported as ``control_us``.

``--robot-run`` adds the whole closed loop as the simulations run it (:class:`sim.robot_run.RobotRun`:
host, six leg MPCs, world, trace), standing for N seconds and then walking (tripod, the paper's
0.32 m stride) for N seconds, with the real-time factor of each phase (:func:`robot_run`).

The per-tick budget table (:func:`stage_budget`, printed first; ``--stages-only`` prints it alone,
``--no-stages`` skips it) times the same RobotRun loop, standing N seconds then walking N
seconds, stage by stage against issue 10's budget per 0.5 ms tick: physics (the world's
``advance``: PyBullet's stepSimulation and the world's Python around it) <= 250 us, the six leg
controllers together <= 150 us, the host (supervisor, host and gait) <= 50 us, world glue and
trace (read, state, the state measurement after each advance, set_wheels, apply, the
LocalControl glue, TickRecord, RobotTrace.append, the closure sample) <= 50 us. It does not copy
the tick: the real :func:`robot.tick.run_tick` runs on timing wrappers around the plant, the
host stage, each leg controller and the trace (bench/stage_timing.py). Every output names the
machine (CPU model and cores from /proc/cpuinfo).

    python bench/robot_rtf.py --seconds 1 --stages-only

``--compare-profiles`` is the fidelity guard of the profiles (bench/profile_compare.py): the
default scenario (60 s unless ``--duration``) in both profiles, every walking metric side by side
with the guard's verdict, the walking targets, the swing loop's period-2 oscillation, the
largest foot-trajectory and body-pose difference, walk_trace's per-field table, then the budget
table of each profile (standing and walking, ``--seconds`` each). ``--floor`` measures the
floor of a physics step (bench/physics_floor.py): per solver iteration, per sub-step, per
closure and motor row, and the lighter leg model's estimate.

    python bench/robot_rtf.py --compare-profiles [--jobs 2] [--reuse] [--out runs/profiles]
    python bench/robot_rtf.py --floor
    python bench/robot_rtf.py --swing-margin
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import resource
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from legs.errors import ConfigError
from legs.interfaces import LegSensors
from robot.config import RobotConfig
from sim.length_hold import LengthHold
from sim.pybullet_robot import PyBulletRobot
from sim.world_config import DEFAULT_PHYSICS_PROFILE, PHYSICS_PROFILES, PyBulletRobotConfig

try:
    from bench import stage_timing as st
except ImportError:  # run as a script without the project root on the path
    import stage_timing as st  # type: ignore[no-redef]

PerTick = Callable[[float, list[LegSensors], PyBulletRobot], np.ndarray]
"""Controller hook: (plant time (s), readings, the plant) -> thrusts ``(n_legs, 6)`` (N)."""


def run(robot_config: RobotConfig, sim_config: PyBulletRobotConfig, seconds: float,
        per_tick: PerTick | None = None, stiffness_npm: float = 2e4, damping_nspm: float = 1e3) -> dict[str, Any]:
    """Stand the robot for ``seconds`` and time every phase of every tick.

    Args:
        robot_config: the robot (payload included).
        sim_config: the simulation options.
        seconds: simulated time (s).
        per_tick: controller hook; the default force law (LengthHold) when None.
        stiffness_npm: actuator length stiffness of the default force law (N/m).
        damping_nspm: actuator damping of the default force law (N s/m).

    Returns:
        A flat dict of the figures (SI units in the key names).
    """
    t0 = time.perf_counter()
    robot = PyBulletRobot(robot_config, sim_config)
    build_s = time.perf_counter() - t0
    try:
        sensors = robot.read()
        law = LengthHold(robot.static_thrusts_n(), np.array([s.lengths_m for s in sensors]),
                         stiffness_npm=stiffness_npm, damping_nspm=damping_nspm)
        pose0, _ = robot.body_state()
        ticks = max(1, int(round(seconds / robot.sample_time_s)))
        t_read = np.empty(ticks)
        t_control = np.empty(ticks)
        t_physics = np.empty(ticks)
        closure = 0.0
        drift = np.zeros(6)
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for k in range(ticks):
            a = time.perf_counter()
            sensors = robot.read()
            b = time.perf_counter()
            thrusts = law.update(sensors) if per_tick is None else per_tick(robot.t_s, sensors, robot)
            robot.apply(thrusts)
            c = time.perf_counter()
            robot.advance()
            d = time.perf_counter()
            t_read[k], t_control[k], t_physics[k] = b - a, c - b, d - c
            if k % 200 == 0 or k == ticks - 1:          # diagnostics outside the timed phases
                closure = max(closure, robot.closure_error_m())
                pose, _ = robot.body_state()
                drift = np.maximum(drift, np.abs(pose - pose0))
        wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
        balance = robot.weight_carried_n()
        _, normals = robot.foot_contacts()
        cfg = robot.config
        return {
            "simulated_s": ticks * robot.sample_time_s,
            "wall_s": wall_s,
            "real_time_factor": ticks * robot.sample_time_s / wall_s,
            "cpu_s": cpu_s,
            "real_time_factor_cpu": ticks * robot.sample_time_s / cpu_s,
            "ticks": ticks,
            "physics_step_s": robot.sample_time_s / cfg.substeps,
            "substeps": cfg.substeps,
            "solver_iterations": cfg.solver_iterations,
            "friction": cfg.friction,
            "payload_kg": robot_config.payload_kg,
            "stiffness_npm": stiffness_npm if per_tick is None else None,
            "damping_nspm": damping_nspm if per_tick is None else None,
            "total_mass_kg": robot.masses_kg()["total"],
            "build_s": build_s,
            "physics_us_median": float(np.median(t_physics) * 1e6),
            "physics_us_p99": float(np.percentile(t_physics, 99) * 1e6),
            "read_us_median": float(np.median(t_read) * 1e6),
            "read_us_p99": float(np.percentile(t_read, 99) * 1e6),
            "control_us_median": float(np.median(t_control) * 1e6),
            "tick_us_mean": float(wall_s / ticks * 1e6),
            "closure_error_max_m": closure,
            "body_drift_max_m": float(drift[:3].max()),
            "body_drift_max_rad": float(drift[3:].max()),
            "actuator_vertical_n": balance.actuator_vertical_n,
            "carried_weight_n": balance.carried_weight_n,
            "actuator_hang_n": balance.actuator_hang_n,
            "statics_residual_n": balance.residual_n,
            "contact_normal_n": float(normals.sum()),
            "total_weight_n": balance.total_weight_n,
            "peak_rss_mb": _peak_rss_mb(),
        }
    finally:
        robot.close()


def robot_run(robot_config: RobotConfig, sim_config: PyBulletRobotConfig, stand_s: float,
              walk_s: float) -> dict[str, Any]:
    """Time :class:`sim.robot_run.RobotRun` standing for ``stand_s`` then walking for ``walk_s`` (s).

    The walk starts as in tests/test_robot_walk.py (tripod gait, 0.32 m per 6 s cycle).

    Returns:
        Real-time factors on wall and CPU time per phase and the median leg-controller step (us).
    """
    from gait.config import GaitConfig
    from gait.patterns import speed_for_stride
    from sim.robot_run import RobotRun

    world = PyBulletRobot(robot_config, sim_config)
    try:
        run = RobotRun(robot_config, world)
        run.reset(world.standing_body_pose(), world.standing_foot_poses())
        out: dict[str, Any] = {}
        for phase, seconds in (("stand", stand_s), ("walk", walk_s)):
            if phase == "walk":
                speed = speed_for_stride(0.32, 3.0, 0.5)
                run.host.start_walking(run.t_s, GaitConfig(), np.array([speed, 0.0, 0.0]))
            ticks0 = len(run.trace.t_s)
            wall0, cpu0 = time.perf_counter(), time.process_time()
            run.run(seconds)
            wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
            simulated = (len(run.trace.t_s) - ticks0) * run.sample_time_s
            steps = np.asarray(run.trace.step_us[ticks0:])
            solved = np.asarray(run.trace.ok[ticks0:])
            out[phase] = {"simulated_s": simulated, "wall_s": wall_s, "real_time_factor": simulated / wall_s,
                          "cpu_s": cpu_s, "real_time_factor_cpu": simulated / cpu_s,
                          "leg_step_us_median": float(np.median(steps)), "qp_failures": int(np.sum(~solved))}
        return out
    finally:
        world.close()


STAGE_BUDGET_US: dict[str, float] = {"physics": 250.0, "legs": 150.0, "host": 50.0, "glue": 50.0}
"""Issue 10's budget per 0.5 ms tick by stage (us)."""


def stage_budget(robot_config: RobotConfig, sim_config: PyBulletRobotConfig, stand_s: float,
                 walk_s: float, clock_name: str = "wall") -> dict[str, Any]:
    """Time RobotRun's real tick stage by stage, standing for ``stand_s`` then walking for ``walk_s`` (s).

    The run is :class:`sim.robot_run.RobotRun` as :func:`robot_run` drives it; for each phase its
    plant, control and trace are swapped for the timing wrappers of bench/stage_timing.py (the
    control a real :class:`robot.tick.LocalControl` on the timed host stage and timed leg
    controllers), and the world's ``advance`` and bound ``stepSimulation`` are timed in place.
    ``clock_name`` ``wall`` times the stages on ``time.perf_counter``, ``cpu`` on this thread's
    CPU time (``time.thread_time``: what other load on a shared machine does not inflate).

    Returns:
        Per phase the real-time factors (wall, CPU) and per stage its mean, median and p99 per
        tick (us), its share of the tick and its budget; the timer's cost per wrapped call.
    """
    from gait.config import GaitConfig
    from gait.patterns import speed_for_stride
    from robot.tick import LocalControl
    from sim.robot_run import RobotRun

    now = {"wall": time.perf_counter, "cpu": time.thread_time}[clock_name]
    out: dict[str, Any] = {"clock": clock_name, "timer_overhead_us_per_call": st.timer_overhead_us(now),
                           "budget_us": dict(STAGE_BUDGET_US)}
    world = PyBulletRobot(robot_config, sim_config)
    try:
        run = RobotRun(robot_config, world)
        run.reset(world.standing_body_pose(), world.standing_foot_poses())
        for phase, seconds in (("stand", stand_s), ("walk", walk_s)):
            if phase == "walk":
                speed = speed_for_stride(0.32, 3.0, 0.5)
                run.host.start_walking(run.t_s, GaitConfig(), np.array([speed, 0.0, 0.0]))
            clock = st.StageClock(now)
            plant, control, trace = run.plant, run.control, run.trace
            run.plant = st.TimedPlant(plant, clock)  # type: ignore[assignment]
            timed_legs = [st.TimedLeg(c, clock) for c in control.controllers]
            local = LocalControl(st.TimedHost(control.host, clock), timed_legs, control.targets)
            run.control = st.TimedControl(local, clock)  # type: ignore[assignment]
            run.trace = st.TimedTrace(trace, clock)  # type: ignore[assignment]
            try:
                with contextlib.ExitStack() as stack:
                    stack.enter_context(st.timed_attribute(world, "advance", clock, "world.advance"))
                    if "_step_simulation" in vars(world):
                        stack.enter_context(st.timed_attribute(world, "_step_simulation", clock,
                                                               "world.step_simulation"))
                    wall0, cpu0 = time.perf_counter(), time.process_time()
                    run.run(seconds)
                    clock.end_s = now()
                    wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
            finally:
                run.plant, run.control, run.trace = plant, control, trace
            out[phase] = _stage_figures(clock, run.sample_time_s, wall_s, cpu_s, sim_config.substeps)
        return out
    finally:
        world.close()


def _stage_figures(clock: st.StageClock, sample_time_s: float, wall_s: float, cpu_s: float,
                   substeps: int) -> dict[str, Any]:
    """The stage table of one phase from its clock."""
    per = clock.per_tick()
    tick = per["tick"]
    n = tick.size
    zero = np.zeros(n)

    def g(key: str) -> np.ndarray:
        return per.get(key, zero)

    physics = g("world.advance")
    legs, host = g("leg.update"), g("host.step")
    parts = {
        "read": g("plant.read"),
        "state (before and after)": g("plant.state"),
        "state measurement (after advance)": g("plant.advance") - physics,
        "set_wheels": g("plant.set_wheels"),
        "apply": g("plant.apply"),
        "LocalControl glue (leg_step loop, ControlOutput)": g("control.step") - host - legs,
        "RobotTrace.append": g("trace.append"),
        "closure sample (1 tick in 20)": g("plant.closure_error_m"),
    }
    measured = sum(g(k) for k in ("plant.read", "plant.state", "plant.set_wheels", "plant.apply", "plant.advance",
                                  "control.step", "trace.append", "plant.closure_error_m"))
    parts["run_tick rest (sensor tuple, TickRecord), loop"] = tick - measured
    glue = sum(parts.values())
    rows: list[tuple[str, str | None, np.ndarray]] = [("physics (world.advance)", "physics", physics)]
    if "world.step_simulation" in per:
        step = g("world.step_simulation")
        rows += [(f"  stepSimulation x {substeps}", None, step),
                 ("  world around it (friction law, joint query, motor forces)", None, physics - step)]
    rows += [("six leg controllers", "legs", legs), ("  per leg (mean of six)", None, legs / 6.0),
             ("host (supervisor, host, gait)", "host", host), ("world glue and trace", "glue", glue)]
    rows += [(f"  {name}", None, v) for name, v in parts.items()]
    rows.append(("whole tick", "tick", tick))
    mean_tick = float(tick.mean()) if n else float("nan")
    stages = []
    for name, budget_key, v in rows:
        budget = sample_time_s * 1e6 if budget_key == "tick" else STAGE_BUDGET_US.get(budget_key or "")
        mean = float(v.mean()) if n else float("nan")
        stages.append({"stage": name, "key": budget_key, "budget_us": budget, "mean_us": mean * 1e6,
                       "median_us": float(np.median(v)) * 1e6 if n else float("nan"),
                       "p99_us": float(np.percentile(v, 99)) * 1e6 if n else float("nan"),
                       "share": mean / mean_tick if n else float("nan")})
    simulated = n * sample_time_s
    return {"ticks": n, "simulated_s": simulated, "wall_s": wall_s, "cpu_s": cpu_s,
            "real_time_factor": simulated / wall_s, "real_time_factor_cpu": simulated / cpu_s,
            "wrapped_calls_per_tick": clock.calls_per_tick(), "stages": stages}


def print_stage_table(fig: dict[str, Any]) -> None:
    """Print the budget table of :func:`stage_budget`, standing then walking."""
    overhead = fig["timer_overhead_us_per_call"]
    clock = "wall time (perf_counter)" if fig["clock"] == "wall" else "this thread's CPU time (thread_time)"
    for phase, title in (("stand", "standing"), ("walk", "walking (tripod, 0.32 m stride)")):
        p = fig[phase]
        print(f"\nRobotRun per 0.5 ms tick, {title}: {p['simulated_s']:.2f} s simulated ({p['ticks']} ticks) in "
              f"{p['wall_s']:.1f} s wall, {p['cpu_s']:.1f} s CPU: RTF {p['real_time_factor']:.3f} (wall), "
              f"{p['real_time_factor_cpu']:.3f} (CPU)   [target >= 1.0]; stages on {clock}")
        width = max(len(s["stage"]) for s in p["stages"])
        print(f"{'stage':<{width}}  {'budget':>6}  {'mean':>7}  {'median':>7}  {'p99':>7}  {'share':>6}  vs budget")
        for s in p["stages"]:
            b = s["budget_us"]
            verdict = "" if b is None else ("within" if s["mean_us"] <= b else f"{s['mean_us'] / b:.1f}x over")
            budget = "" if b is None else f"{b:.0f}"
            print(f"{s['stage']:<{width}}  {budget:>6}  {s['mean_us']:>7.0f}  {s['median_us']:>7.0f}  "
                  f"{s['p99_us']:>7.0f}  {100 * s['share']:>5.1f}%  {verdict}")
        print(f"(us per tick; {p['wrapped_calls_per_tick']:.0f} timed calls per tick at ~{overhead:.2f} us each "
              f"= ~{p['wrapped_calls_per_tick'] * overhead:.0f} us of timer cost, inside the whole tick)")


def six_mpc_per_tick(robot_config: RobotConfig) -> PerTick:
    """The robot's own controllers as the hook: host references and six leg MPCs (one each)."""
    from robot.controller import RobotLegControllers
    from robot.frames import foot_world_from_leg
    from robot.host import HostController

    state: dict[str, Any] = {}

    def per_tick(t_s: float, sensors: list[LegSensors], robot: PyBulletRobot) -> np.ndarray:
        if not state:
            body, _ = robot.body_state()
            feet = np.array([foot_world_from_leg(robot_config, i, body, s.true_pose) for i, s in enumerate(sensors)])
            host = HostController(robot_config)
            host.reset(t_s, body, feet)
            legs = RobotLegControllers(robot_config)
            legs.reset(t_s, sensors, robot.static_thrusts_n())
            state.update(host=host, legs=legs)
        refs = state["host"].references(t_s)
        return np.array([c.thrust_n for c in state["legs"].update(t_s, refs, sensors)])

    return per_tick


def _peak_rss_mb() -> float:
    """Peak resident set size of this process (MB); ru_maxrss is in kB on Linux, bytes on macOS."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a table (or JSON)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated time (s, default 5)")
    ap.add_argument("--payload-kg", type=float, default=0.0, help="payload on the body (kg, 0 to 400; default 0)")
    ap.add_argument("--physics", default=DEFAULT_PHYSICS_PROFILE, metavar="NAME",
                    help=f"physics profile, one of {sorted(PHYSICS_PROFILES)} (default {DEFAULT_PHYSICS_PROFILE})")
    ap.add_argument("--substeps", type=int, default=None,
                    help="physics steps per 0.5 ms control period (default: the profile's)")
    ap.add_argument("--iterations", type=int, default=None,
                    help="constraint solver iterations per physics step (default: the profile's)")
    ap.add_argument("--no-friction", action="store_true", help="switch actuator friction off")
    ap.add_argument("--stiffness", type=float, default=2e4, help="force law's length stiffness K (N/m, default 2e4)")
    ap.add_argument("--damping", type=float, default=1e3, help="force law's damping D (N s/m, default 1e3)")
    ap.add_argument("--no-mpc", action="store_true", help="skip the run with the six leg MPCs")
    ap.add_argument("--robot-run", action="store_true",
                    help="also time RobotRun (host + six MPCs + world) standing, then walking, --seconds each")
    ap.add_argument("--stages-only", action="store_true",
                    help="print the per-tick budget table alone (RobotRun standing, then walking, --seconds each)")
    ap.add_argument("--no-stages", action="store_true", help="skip the per-tick budget table")
    ap.add_argument("--stage-clock", choices=("wall", "cpu"), default="wall",
                    help="time the stages on wall time (default) or on this thread's CPU time (loaded machines)")
    ap.add_argument("--compare-profiles", action="store_true",
                    help="the fidelity guard: the default scenario in both profiles side by side, then the budget "
                    "table of each (standing and walking, --seconds each)")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="with --compare-profiles: simulated seconds of the scenario (default: its own, 60)")
    ap.add_argument("--out", default="runs/profiles", metavar="DIR",
                    help="with --compare-profiles: where the captures go (DIR/fast, DIR/reference)")
    ap.add_argument("--reuse", action="store_true", help="with --compare-profiles: reuse captures found in --out")
    ap.add_argument("--jobs", type=int, default=1, choices=(1, 2),
                    help="with --compare-profiles: captures run at once (2 on an idle 2-core machine)")
    ap.add_argument("--floor", action="store_true",
                    help="the physics floor: step cost per solver iteration, sub-step, closure and motor row, and "
                    "the lighter leg model's estimate (bench/physics_floor.py)")
    ap.add_argument("--swing-margin", action="store_true",
                    help="the swing loop with the legs' input-rate weight R lowered (5e-4 .. 1e-4) in both profiles: "
                    "where one physics step starts to oscillate (bench/profile_compare.py)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    if not args.seconds > 0.0:
        ap.error(f"--seconds must be > 0, got {args.seconds}")
    if args.stages_only and args.no_stages:
        ap.error("--stages-only and --no-stages exclude each other")
    if args.duration is not None and not args.duration > 0.0:
        ap.error(f"--duration must be > 0 s, got {args.duration}")
    try:
        base = PyBulletRobotConfig(friction=not args.no_friction).with_physics(args.physics)
        overrides = {k: v for k, v in (("substeps", args.substeps), ("solver_iterations", args.iterations))
                     if v is not None}
        sim_config = dataclasses.replace(base, **overrides)
    except ConfigError as exc:
        ap.error(str(exc))
    robot_config = RobotConfig(payload_kg=args.payload_kg)
    if args.compare_profiles:
        return _compare_profiles(args, robot_config)
    if args.floor:
        return _floor(args)
    if args.swing_margin:
        return _swing_margin(args)
    out: dict[str, Any] = {"machine": st.machine()}
    if not args.no_stages:
        out["stages"] = stage_budget(robot_config, sim_config, args.seconds, args.seconds, args.stage_clock)
    if args.stages_only:
        if args.json:
            print(json.dumps(out, indent=2))
        else:
            print(st.machine_line(out["machine"]))
            print_stage_table(out["stages"])
        return 0
    out.update(run(robot_config, sim_config, args.seconds, stiffness_npm=args.stiffness,
                   damping_nspm=args.damping))
    mpc = None
    if not args.no_mpc:
        mpc = run(robot_config, sim_config, args.seconds, per_tick=six_mpc_per_tick(robot_config))
        out["mpc"] = mpc
    if args.robot_run:
        out["robot_run"] = robot_run(robot_config, sim_config, args.seconds, args.seconds)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(st.machine_line(out["machine"]))
    if "stages" in out:
        print_stage_table(out["stages"])
        print()
    rows = [
        ("simulated / wall time", f"{out['simulated_s']:.2f} s / {out['wall_s']:.2f} s"),
        ("real-time factor (wall; CPU time of this process)",
         f"{out['real_time_factor']:.3f}; {out['real_time_factor_cpu']:.3f}"),
        ("physics step, substeps, solver iterations",
         f"{out['physics_step_s'] * 1e3:.2f} ms, {out['substeps']}, {out['solver_iterations']}"),
        ("robot mass (payload)", f"{out['total_mass_kg']:.1f} kg ({out['payload_kg']:.0f} kg)"),
        ("physics per tick (advance), median / p99",
         f"{out['physics_us_median']:.0f} / {out['physics_us_p99']:.0f} us"),
        ("sensing per tick (read), median / p99", f"{out['read_us_median']:.0f} / {out['read_us_p99']:.0f} us"),
        ("force law per tick, median", f"{out['control_us_median']:.0f} us"),
        ("whole tick, mean", f"{out['tick_us_mean']:.0f} us"),
        ("closure error, max", f"{out['closure_error_max_m']:.2e} m"),
        ("body drift, max", f"{out['body_drift_max_m']:.2e} m, {out['body_drift_max_rad']:.2e} rad"),
        ("statics: thrust up / body+payload / hang",
         f"{out['actuator_vertical_n']:.1f} / {out['carried_weight_n']:.1f} / {out['actuator_hang_n']:.1f} N"),
        ("ground normal / robot weight", f"{out['contact_normal_n']:.1f} / {out['total_weight_n']:.1f} N"),
        ("build time", f"{out['build_s']:.2f} s"),
        ("peak RSS", f"{out['peak_rss_mb']:.0f} MB"),
    ]
    if mpc is not None:
        rows += [
            ("six leg MPCs: real-time factor (wall; CPU)",
             f"{mpc['real_time_factor']:.3f}; {mpc['real_time_factor_cpu']:.3f}   [target >= 1.0]"),
            ("six leg MPCs: physics / sensing / host + 6 MPCs per tick, median",
             f"{mpc['physics_us_median']:.0f} / {mpc['read_us_median']:.0f} / {mpc['control_us_median']:.0f} us"),
            ("six leg MPCs: one MPC step (control / 6)", f"{mpc['control_us_median'] / 6:.0f} us"),
            ("six leg MPCs: body drift, max", f"{mpc['body_drift_max_m']:.2e} m, {mpc['body_drift_max_rad']:.2e} rad"),
            ("six leg MPCs: peak RSS", f"{mpc['peak_rss_mb']:.0f} MB"),
        ]
    for phase, fig in out.get("robot_run", {}).items():
        rows.append((f"RobotRun {phase}: real-time factor (wall; CPU), leg step median",
                     f"{fig['real_time_factor']:.3f}; {fig['real_time_factor_cpu']:.3f}, "
                     f"{fig['leg_step_us_median']:.0f} us   [distributed runtime needs >= 0.3]"))
    width = max(len(name) for name, _ in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    return 0


def _compare_profiles(args: argparse.Namespace, robot_config: RobotConfig) -> int:
    """``--compare-profiles``: the guard's comparison, then each profile's budget table."""
    try:
        from bench import profile_compare as pc
    except ImportError:  # run as a script without the project root on the path
        import profile_compare as pc  # type: ignore[no-redef]

    prefixes = pc.capture(args.duration, args.out, args.reuse, args.jobs)
    fig: dict[str, Any] = {"machine": st.machine(), "comparison": pc.compare(prefixes), "stages": {}}
    for profile in pc.PROFILES:
        cfg = PyBulletRobotConfig(friction=not args.no_friction).with_physics(profile)
        fig["stages"][profile] = stage_budget(robot_config, cfg, args.seconds, args.seconds, args.stage_clock)
    if args.json:
        print(json.dumps(fig, indent=2, default=str))
        return 0 if fig["comparison"]["guard_held"] else 1
    print(st.machine_line(fig["machine"]))
    pc.print_comparison(fig["comparison"])
    try:
        from bench import walk_trace
    except ImportError:
        import walk_trace  # type: ignore[no-redef]
    print("\nper trace field (bench/walk_trace.py compare fast reference):")
    walk_trace.compare(prefixes["fast"], prefixes["reference"])
    for profile in pc.PROFILES:
        p = PHYSICS_PROFILES[profile]
        print(f"\n=== budget table, physics profile {profile} ({p.substeps} x {p.solver_iterations} iterations) ===")
        print_stage_table(fig["stages"][profile])
    return 0 if fig["comparison"]["guard_held"] else 1


def _swing_margin(args: argparse.Namespace) -> int:
    """``--swing-margin``: the swing loop's period-2 amplitude against the legs' input-rate weight."""
    try:
        from bench import profile_compare as pc
    except ImportError:  # run as a script without the project root on the path
        import profile_compare as pc  # type: ignore[no-redef]

    rows = []
    for profile, weight in (("fast", 5e-4), ("fast", 3e-4), ("fast", 2e-4), ("fast", 1e-4), ("reference", 1e-4)):
        if not args.json:
            print(f"  {profile}, R = {weight:g}", file=sys.stderr)
        rows.append(pc.swing_margin(profile, weight))
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print("swing loop, 0.3 s standing then 1.5 s tripod walking (400 kg), legs' input-rate weight R lowered "
          "(the robot's: 1e-3)")
    print(f"{'profile':>9}  {'R':>6}  {'period-2 thrust max':>19}  {'p99':>8}  {'foot max':>9}  {'thrust max':>10}  "
          "QP fallbacks")
    for r in rows:
        print(f"{r['physics']:>9}  {r['input_rate_weight']:>6g}  {r['swing_osc_thrust_n_max']:>17.3g} N  "
              f"{r['swing_osc_thrust_n_p99']:>6.3g} N  {r['swing_osc_foot_um_max']:>6.3g} um  "
              f"{r['thrust_max_n']:>8.0f} N  {r['qp_failures']}")
    return 0


def _floor(args: argparse.Namespace) -> int:
    """``--floor``: the physics floor tables (standing, 400 kg)."""
    try:
        from bench import physics_floor as pf
    except ImportError:  # run as a script without the project root on the path
        import physics_floor as pf  # type: ignore[no-redef]

    robot_config = RobotConfig(payload_kg=400.0)
    fast = PyBulletRobotConfig(friction=not args.no_friction).with_physics("fast")
    reference = PyBulletRobotConfig(friction=not args.no_friction).with_physics("reference")
    fig = pf.physics_floor(robot_config, fast, reference,
                           progress=None if args.json else lambda m: print(f"  {m}", file=sys.stderr))
    fig["machine"] = st.machine()
    if args.json:
        print(json.dumps(fig, indent=2))
        return 0
    print(st.machine_line(fig["machine"]))
    pf.print_floor(fig, robot_config.n_legs * robot_config.leg.n_actuators)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
