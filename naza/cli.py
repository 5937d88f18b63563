"""The ``naza`` command: one entry point, one typed ``main`` per sub-command.

    naza walk [SCENARIO]     walking scenarios in PyBullet (the main job)
    naza leg-track [...]     single-leg tracking tests (the paper's Tables 2, 3, Fig. 7, arch)
    naza stand [...]         the whole robot standing, posture commands
    naza sweep SPEC          a grid of walking scenarios in parallel (local pool or Ray)
    naza status|monitor|node the Zenoh / UDP runtime
    naza view RUN_DIR        a recorded run replayed in a 3D view in the browser

Run ``naza <command> --help`` for each command's options and units.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from typing import Any, Sequence

from comms.args import DEFAULT_UDP, HelpFormatter, add_duration_arg, add_udp_arg, positive_float, udp_target


def print_json(obj: Any) -> None:
    """Print standard JSON (NaN becomes null) on stdout."""
    from sim.summary import dumps

    print(dumps(obj))


# --------------------------------------------------------------------------------------
# leg-track
def add_leg_track_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``naza leg-track``."""
    from sim.leg_track import AXES, CONTROLLERS, PLANTS, PRESETS, SIGNALS, TrackCase

    d = TrackCase()
    p = sub.add_parser(
        "leg-track",
        help="single-leg tracking tests (the paper's Table 2, Fig. 7, Table 3 and cycloid arch)",
        description="Run one Stewart leg under its controller on a plant and report tracking metrics. "
        "Without --preset and without --signal, runs the Table 3 reproduction (pitch sine 0.0873 rad at "
        "1, 2 and 4 Hz, MPC vs PI). Units: SI (m, rad, s, N, kg).",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--preset", choices=PRESETS, default=None,
                   help="run one of the paper's cases (rows printed beside the paper's numbers)")
    p.add_argument("--controller", choices=CONTROLLERS, default=d.controller, help="velocity loop")
    p.add_argument("--signal", choices=SIGNALS, default=None,
                   help="reference signal (default: the table3 preset)")
    p.add_argument("--axis", choices=AXES, default=d.axis, help="pose axis of the sine")
    p.add_argument("--amp", type=float, default=d.amp, help="sine amplitude (m for x/y/z, rad for angles)")
    p.add_argument("--freq", type=float, default=d.freq_hz, help="sine frequency (Hz)")
    p.add_argument("--step-velocity", type=float, default=d.step_velocity_mps,
                   help="leg-velocity step on every actuator (m/s)")
    p.add_argument("--arch-width", type=float, default=d.arch_width_m, help="cycloid arch width (m)")
    p.add_argument("--arch-height", type=float, default=d.arch_height_m, help="cycloid arch height (m)")
    p.add_argument("--arch-period", type=float, default=d.arch_period_s, help="time per arch (s)")
    add_duration_arg(p, None, "per signal or preset")
    p.add_argument("--plant", choices=PLANTS, default=d.plant, help="numpy rigid-body model or PyBullet leg")
    p.add_argument("--payload-kg", type=float, default=d.payload_kg,
                   help="extra platform mass unknown to the controller (kg)")
    p.add_argument("--horizon", type=int, default=d.horizon, help="MPC prediction horizon p (samples)")
    p.add_argument("--control-horizon", type=int, default=d.control_horizon, help="MPC control horizon m (samples)")
    p.add_argument("--kp", type=float, default=d.kp_per_s, help="position-loop gain Kp (1/s)")
    p.add_argument("--no-offset-free", action="store_true",
                   help="switch off the MPC disturbance estimate (the paper's MPC)")
    p.add_argument("--no-friction", action="store_true", help="plant without actuator friction")
    p.add_argument("--no-actuator-masses", action="store_true",
                   help="plant and model without cylinder/piston masses (the paper's bare platform)")
    p.add_argument("--sensors", choices=("ideal", "realistic"), default=d.sensors,
                   help="ideal: exact encoders and rates, thrust as commanded; realistic: encoder resolution and "
                        "noise, differentiated rates, a one-tick thrust delay, the cylinders' 150 Hz thrust "
                        "bandwidth (docs/sensors.md)")
    p.add_argument("--out", metavar="DIR", default=None, help="write CSV traces, PNG plots and summary.json here")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main_leg_track)


def _default_duration(case: Any) -> float:
    if case.signal == "sine":
        return max(2.0, (case.settle_periods + 2.0) / case.freq_hz)
    if case.signal == "step":
        return 0.1
    return case.arch_period_s


def main_leg_track(args: argparse.Namespace) -> int:
    """Run ``naza leg-track``; returns the exit code."""
    from sim.leg_track import TrackCase, preset_cases, summary_row

    base = TrackCase(
        controller=args.controller, signal=args.signal or "sine", axis=args.axis, amp=args.amp, freq_hz=args.freq,
        step_velocity_mps=args.step_velocity, arch_width_m=args.arch_width, arch_height_m=args.arch_height,
        arch_period_s=args.arch_period, plant=args.plant, payload_kg=args.payload_kg, horizon=args.horizon,
        control_horizon=args.control_horizon, kp_per_s=args.kp, offset_free=not args.no_offset_free,
        friction=not args.no_friction, actuator_masses=not args.no_actuator_masses,
        model_actuator_masses=not args.no_actuator_masses, sensors=args.sensors,
        duration_s=10.0,  # placeholder, set below
    )
    preset = args.preset or (None if args.signal else "table3")
    if preset:
        cases = preset_cases(preset, base, args.duration)
    else:
        name = f"{base.signal} {base.controller}"
        cases = [replace(base, name=name, duration_s=args.duration or _default_duration(base))]
    progress = not (args.no_progress or args.json)
    results = _run_cases(cases, args.out, progress)
    rows = [summary_row(r) for r in results]
    if args.out and not args.json:
        print(f"wrote {len(results)} case(s) (CSV, MCAP, PNG) and summary.json to {args.out}", file=sys.stderr)
    if args.json:
        print_json(rows if preset else rows[0])
    else:
        print(format_table(rows))
    return 0


def _run_cases(cases: list[Any], out: str | None, progress: bool) -> list[Any]:
    """Run the cases one after the other, writing each one's CSV, MCAP and plot to ``out`` when it ends.

    ``summary.json`` is rewritten after every case: the cases run, then the cases not run yet
    (``complete`` false, ``reason`` "not run"). A signal or a failure inside a case writes that
    case's ticks so far, then raises :class:`sim.run_control.RunInterrupted` / ``RunFailed``.
    """
    import os

    from naza.record import write_track_mcap
    from sim.leg_track import CaseEnded, case_stem, pending_row, run_case, summary_row, write_case, write_summary
    from sim.run_control import RunFailed, RunInterrupted, StopSignals

    results: list[Any] = []

    def save(res: Any, reason: str | None = None) -> None:
        if out is None:
            return
        write_case(res, out)
        write_track_mcap(res, os.path.join(out, f"{case_stem(res.case)}.mcap"))
        rows = [summary_row(r) for r in results]
        if reason is not None:
            rows[-1]["reason"] = reason
        later = cases[len(results):]
        write_summary(rows + [pending_row(c) for c in later], out)

    with StopSignals() as stop:
        for case in cases:
            try:
                res = run_case(case, progress=progress, stop=stop)
            except CaseEnded as exc:
                results.append(exc.result)
                save(exc.result, exc.reason)
                if exc.reason.startswith("error: "):
                    raise RunFailed(exc.reason.removeprefix("error: "), exc.result.t_reached_s) from exc.__cause__
                raise RunInterrupted(exc.reason, exc.result.t_reached_s) from None
            results.append(res)
            save(res)
    return results


_TABLE_KEYS = (
    ("delay_s", "delay (ms)", 1e3), ("amplitude_error", "amp err", 1.0), ("rms_error", "rms err", 1.0),
    ("max_abs_error", "max err", 1.0), ("rise_time_s", "rise (ms)", 1e3), ("overshoot_pct", "overshoot %", 1.0),
    ("steady_state_error_pct", "ss err %", 1.0), ("force_min_n", "f min (N)", 1.0), ("force_max_n", "f max (N)", 1.0),
    ("mpc_solve_us_median", "step us", 1.0), ("qp_failures", "fallbacks", 1.0),
)


def format_table(rows: list[dict[str, Any]]) -> str:
    """Text table of metric rows; the paper's value in brackets where it printed one."""
    used = [k for k in _TABLE_KEYS if any(_finite(r.get(k[0])) for r in rows)]
    head = f"{'case':26s}" + "".join(f"{label:>22s}" for _, label, _ in used)
    lines = [head, "-" * len(head)]
    for r in rows:
        cells = []
        for key, _, scale in used:
            v = r.get(key)
            txt = "-" if not _finite(v) else (f"{v * scale:.4g}" if key != "qp_failures" else str(v))
            pv = r.get("paper", {}).get(key)
            if pv is not None:
                txt += f" [{pv * scale:.3g}]"
            cells.append(f"{txt:>22s}")
        lines.append(f"{str(r.get('case', '')):26s}" + "".join(cells))
    lines.append("[..] = the paper's value (Table 2 / Fig. 7 / Table 3; its Table 3 is a hardware experiment)")
    return "\n".join(lines)


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


# --------------------------------------------------------------------------------------
# stand
def add_physics_arg(p: argparse.ArgumentParser, default: str | None, shown: str) -> None:
    """``--physics NAME``: the PyBullet world's physics profile (sim.world_config.PHYSICS_PROFILES).

    The name is checked where it is used (an unknown one is refused naming it and the choices).
    """
    from sim.world_config import PHYSICS_PROFILES

    names = ", ".join(f"{k} ({v.substeps} sub-step(s) x {v.solver_iterations} solver iterations)"
                      for k, v in PHYSICS_PROFILES.items())
    p.add_argument("--physics", default=default, metavar="NAME", help=f"physics profile: {names} (default: {shown})")


def add_stand_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``naza stand``."""
    from sim.stand import StandCase

    d = StandCase()
    p = sub.add_parser("stand", help="the whole robot standing in PyBullet, every leg under its own MPC",
                       description="Stand BIT-NAZA on flat ground (six legs, each with its own MPC) and "
                       "optionally blend to a new body posture. Units: SI, angles in degrees.",
                       formatter_class=HelpFormatter)
    add_duration_arg(p, d.duration_s)
    p.add_argument("--payload-kg", type=float, default=d.payload_kg, help="payload on the body (kg, 0..400)")
    p.add_argument("--raise", dest="raise_m", type=float, default=0.0, help="posture: raise the body by (m)")
    p.add_argument("--roll", type=float, default=0.0, help="posture: body roll (deg)")
    p.add_argument("--pitch", type=float, default=0.0, help="posture: body pitch (deg)")
    p.add_argument("--no-ground-disturbance", action="store_true",
                   help="do not give the stance MPCs the ground reaction as a measured disturbance")
    add_physics_arg(p, d.physics, d.physics)
    p.add_argument("--out", metavar="DIR", default=None, help="write stand.csv, stand.png, summary.json here")
    p.add_argument("--frames", metavar="DIR", default=None, help="write PNG frames of the run here (no display needed)")
    p.add_argument("--gui", action="store_true", help="open PyBullet's GUI (needs a display)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main_stand)


def main_stand(args: argparse.Namespace) -> int:
    """Run ``naza stand``."""
    from sim.stand import StandCase, run_stand

    case = StandCase(duration_s=args.duration, payload_kg=args.payload_kg, raise_m=args.raise_m,
                     roll_deg=args.roll, pitch_deg=args.pitch, ground_disturbance=not args.no_ground_disturbance,
                     frames_dir=args.frames, gui=args.gui, physics=args.physics)
    metrics, _ = run_stand(case, progress=not (args.no_progress or args.json), out_dir=args.out)
    if args.json:
        print_json(metrics)
    else:
        for k, v in metrics.items():
            print(f"{k:24s} {v:.4g}" if isinstance(v, float) else f"{k:24s} {v}")
    return 0


# --------------------------------------------------------------------------------------
# walk
def add_walk_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``naza walk``."""
    from sim.scenario import DEFAULT_SCENARIO

    p = sub.add_parser(
        "walk", help="run a walking scenario in PyBullet (the main job), status on Zenoh while it runs",
        description="Run a scenario (a shipped name or a TOML file; --list shows the shipped ones) with every "
        "leg under its own MPC. Writes walk.csv, per_leg.csv, PNG plots and summary.json to --out, prints a "
        "summary. While it runs, an embedded Zenoh peer listens on --listen (loopback) so `naza status` can "
        "watch. Units: SI (m, rad, s, N, kg).",
        formatter_class=HelpFormatter)
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help="shipped scenario name or TOML path")
    p.add_argument("--list", action="store_true", help="list the shipped scenarios and exit")
    add_duration_arg(p, None, "the scenario's")
    p.add_argument("--payload-kg", type=float, default=None, metavar="KG", help="payload (default: the scenario's)")
    from sim.world_config import DEFAULT_PHYSICS_PROFILE

    add_physics_arg(p, None, f"the scenario's [world] physics key, else {DEFAULT_PHYSICS_PROFILE}")
    p.add_argument("--sensors", choices=("ideal", "realistic"), default=None,
                   help="sensor profile (default: the scenario's [sensors] table, ideal when it has none): ideal "
                        "is the true state, realistic the robot's encoders, load cells, IMU, latencies and "
                        "cylinder dynamics with the host on the state estimate (docs/sensors.md)")
    p.add_argument("--out", metavar="DIR", default=None, help="output directory (default: runs/<scenario>)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--robot", default="naza", help="robot name in the Zenoh key space")
    p.add_argument("--listen", default=None, metavar="ENDPOINT",
                   help="Zenoh listen endpoint of the embedded peer (default: tcp/127.0.0.1:7447)")
    p.add_argument("--no-zenoh", action="store_true", help="no Zenoh session (nothing listens)")
    p.add_argument("--insecure", action="store_true",
                   help="no warning for a plain --listen endpoint other machines can reach (a trusted network)")
    p.add_argument("--status-hz", type=float, default=100.0, help="status rate per simulated second")
    add_udp_arg(p, DEFAULT_UDP)
    p.add_argument("--frames", metavar="DIR", default=None, help="write PNG frames (headless)")
    p.add_argument("--gui", action="store_true", help="open PyBullet's GUI (needs a display)")
    from naza.view.cli import add_view_args

    add_view_args(p, walk=True)
    p.add_argument("--distributed", action="store_true",
                   help="run the plant, the host and the leg nodes as separate processes on loopback (same "
                   "trajectory as in process); they are started and stopped by this command")
    p.add_argument("--secure", metavar="DIR", default=None,
                   help="with --distributed: TLS with mutual authentication and the robot's access rules between "
                   "the nodes, with DIR's certificates (naza certs: plant, host and one per leg process)")
    p.add_argument("--legs-per-process", type=int, default=1, metavar="N",
                   help="with --distributed: legs per leg process (1: six leg processes)")
    p.add_argument("--timing", choices=("deterministic", "realtime"), default=None,
                   help="with --distributed: the plant's barrier; deterministic (default) waits for every command "
                   "(the in-process trajectory on any machine), realtime waits --deadline s of wall time per tick "
                   "and holds a late leg's last thrust")
    p.add_argument("--deadline", type=positive_float, default=None, metavar="S",
                   help="with --distributed --timing realtime: wall time a tick waits for every command (s; "
                   "default 0.5)")
    p.add_argument("--watchdog", type=positive_float, default=None, metavar="S",
                   help="with --distributed (deterministic): wall time without a command after which a node "
                   "counts as hung (s; default 30)")
    p.set_defaults(func=main_walk)


_WALK_SUMMARY = ("scenario", "duration_s", "payload_kg", "distance_m", "mean_speed_mps", "expected_speed_mps",
                 "speed_error_pct", "lateral_drift_m", "lateral_drift_pct", "heading_error_deg", "roll_max_deg",
                 "pitch_max_deg", "roll_error_deg_max", "pitch_error_deg_max", "height_error_mm_max", "swing_rms_mm",
                 "stance_rms_mm", "stance_slip_mm_max",
                 "force_max_n", "force_limit_n", "qp_failures", "deadline_misses", "control_steps",
                 "lockstep_misses", "fell", "rtf", "final_mode")


def main_walk(args: argparse.Namespace) -> int:
    """Run ``naza walk``."""
    import os

    from sim.scenario import list_scenarios, load_scenario

    if args.list:
        for name in list_scenarios():
            sc = load_scenario(name)
            print(f"{name:14s} {sc.duration_s:5.0f} s  {sc.description}")
        return 0
    scenario = load_scenario(args.scenario).with_overrides(args.duration, args.payload_kg, args.physics,
                                                           args.sensors)
    out_dir = args.out or os.path.join("runs", scenario.name)
    udp = udp_target(args.udp)
    if not args.distributed:
        if args.secure is not None:
            raise ValueError("--secure applies to --distributed (the links between the node processes); an "
                             "in-process run has none, and its embedded peer publishes status only")
        for flag, given in (("--timing", args.timing), ("--deadline", args.deadline), ("--watchdog", args.watchdog)):
            if given is not None:
                raise ValueError(f"{flag} applies to --distributed (the plant node's barrier); an in-process "
                                 "run has no barrier")
    from naza.view.cli import chain_ticks, open_live_view

    view = open_live_view(args, scenario)
    if args.distributed:
        metrics = _walk_distributed(args, scenario, out_dir)
        return _print_walk(args, metrics, out_dir)
    from naza.embedded import EmbeddedStatus
    from naza.record import WALK_MCAP, WalkMcap
    from sim.run_control import StopSignals
    from sim.walk import run_walk

    try:
        status = EmbeddedStatus(args.robot, args.listen, args.status_hz, udp, zenoh_on=not args.no_zenoh,
                                n_legs=scenario.robot.n_legs, insecure=args.insecure)
    except BaseException:
        if view is not None:
            view.close()
        raise
    try:
        if not args.json:
            where = "no Zenoh" if args.no_zenoh else f"status on zenoh {status.endpoint} (robot {args.robot!r})"
            if udp is not None:
                where += f", UDP status to {udp[0]}:{udp[1]}"
            print(f"naza walk: {scenario.name}: {scenario.description} [{scenario.duration_s:g} s, "
                  f"{scenario.robot.payload_kg:g} kg; {where}; writing {out_dir}/]", file=sys.stderr)
        os.makedirs(out_dir, exist_ok=True)
        mcap = WalkMcap(os.path.join(out_dir, WALK_MCAP), scenario.robot, scenario.record.csv_every, args.robot)
        with StopSignals() as stop:
            metrics, _ = run_walk(scenario, out_dir=out_dir, progress=not (args.no_progress or args.json),
                                  gui=args.gui, frames_dir=args.frames,
                                  on_tick=chain_ticks(status.on_tick, view and view.on_tick), sinks=[mcap],
                                  stop=stop, keep_trace=False)
    finally:
        status.close()
        if view is not None:
            view.close()
    return _print_walk(args, metrics, out_dir)


def _print_walk(args: argparse.Namespace, metrics: dict[str, Any], out_dir: str) -> int:
    if args.json:
        print_json(metrics)
    else:
        for k in _WALK_SUMMARY:
            v = metrics.get(k)
            if v is None:                # not measured by this kind of run
                continue
            print(f"{k:22s} {v:.4g}" if isinstance(v, float) else f"{k:22s} {v}")
        for table in ("estimation", "touchdowns"):     # runs behind the robot's sensors (docs/sensors.md)
            for k, v in metrics.get(table, {}).items():
                print(f"{table[:3]}.{k:18s} {v:.4g}" if isinstance(v, float) else f"{table[:3]}.{k:18s} {v}")
        print(f"wrote {out_dir}/walk.csv, walk.mcap, per_leg.csv, summary.json and the plots")
    return 1 if metrics["fell"] else 0


def _walk_distributed(args: argparse.Namespace, scenario: Any, out_dir: str) -> dict[str, Any]:
    """``naza walk --distributed``: the nodes as processes; metrics from the plant's trace (it is complete)."""
    import os

    from comms.cli import timing_config
    from comms.distributed import run_distributed
    from naza.record import WALK_MCAP, write_trace_mcap
    from naza.wiring import spec_from_scenario
    from robot.trace import write_trace_csv
    from sim.walk import fell_from_trace, trace_metrics, write_outputs

    for flag, given in (("--gui", args.gui), ("--frames", args.frames), ("--no-zenoh", args.no_zenoh)):
        if given:
            raise ValueError(f"{flag} does not apply to --distributed (the plant node owns the world and the "
                             "nodes talk over Zenoh)")
    lockstep = timing_config(args.timing or "deterministic", args.deadline, args.watchdog)
    if args.legs_per_process < 1 or args.legs_per_process > scenario.robot.n_legs:
        raise ValueError(f"--legs-per-process must be in 1..{scenario.robot.n_legs}, got {args.legs_per_process}")
    if not args.json:
        print(f"naza walk: {scenario.name} distributed: plant, host and leg processes on loopback "
              f"({args.legs_per_process} leg(s) per process, {lockstep.timing} timing)", file=sys.stderr)
    os.makedirs(out_dir, exist_ok=True)
    result = run_distributed(spec_from_scenario(scenario), legs_per_process=args.legs_per_process,
                             robot=args.robot, timing=lockstep.timing, deadline_s=lockstep.deadline_s,
                             watchdog_s=lockstep.watchdog_s, progress=not (args.no_progress or args.json),
                             workdir=os.path.join(out_dir, "nodes"), endpoint=args.listen, secure=args.secure)
    arrays = result.trace
    dt = scenario.world.sample_time_s
    metrics = trace_metrics(scenario, arrays, fell_from_trace(arrays), result.wall_s, dt)
    stats = result.stats
    # deadline misses (leg control steps over the 0.5 ms period) come from the trace's step times, which
    # the leg nodes send with their commands; the plant counts lockstep misses: leg commands that did not
    # reach it within the barrier deadline (realtime timing) or the watchdog (deterministic timing: a hung
    # node) and whose last thrust it held
    metrics["lockstep_misses"] = int(sum(stats.get("misses", [])))
    metrics["rtf"] = stats.get("rtf", metrics["rtf"])
    metrics["distributed"] = {k: stats[k] for k in ("timing", "barrier_median_us", "barrier_p99_us", "tick_median_us",
                                                    "tick_p99_us", "misses", "resends", "rejected") if k in stats}
    if "estimation" in stats:      # a robot behind its sensors (docs/sensors.md): the plant node's estimation errors
        metrics["sensors"], metrics["estimation"] = stats["sensors"], stats["estimation"]
    if "touchdowns" in stats.get("host", {}):     # the host's adaptation of the gait to the ground
        metrics["touchdowns"] = stats["host"]["touchdowns"]
    write_trace_csv(arrays, os.path.join(out_dir, "walk.csv"), scenario.record.csv_every, arrays.get("status"))
    write_trace_mcap(arrays, os.path.join(out_dir, WALK_MCAP), scenario.robot, scenario.record.csv_every, args.robot)
    metrics.update(complete=True, reason="fell" if metrics["fell"] else "finished", t_reached_s=metrics["duration_s"],
                   duration_planned_s=scenario.duration_s)
    write_outputs(scenario, arrays, metrics, out_dir)
    return metrics


# --------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``naza`` argument parser with every sub-command."""
    parser = argparse.ArgumentParser(prog="naza", description="BIT-NAZA simulation and gait service")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_leg_track_parser(sub)
    add_stand_parser(sub)
    add_walk_parser(sub)
    from naza.sweep.cli import add_sweep_parser

    add_sweep_parser(sub)
    from comms.cli import add_certs_parser, add_monitor_parser, add_node_parser, add_status_parser
    from naza.wiring import node_wiring

    add_status_parser(sub)
    add_monitor_parser(sub)
    add_node_parser(sub, node_wiring())
    add_certs_parser(sub)
    from naza.view.cli import add_view_parser
    from sim.scenario import load_scenario

    add_view_parser(sub, load_scenario, HelpFormatter)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``naza`` console script."""
    from legs.errors import ConfigError, WorkspaceError
    from robot.host_common import HostStateError

    parser = build_parser()
    args = parser.parse_args(argv)
    from sim.run_control import RunFailed, RunInterrupted

    try:
        return int(args.func(args))
    except RunInterrupted as exc:     # the run directory holds what was run (summary.json: complete false)
        print(f"naza {args.command}: interrupted ({exc.signal_name}) at t = {exc.t_s:.3f} s; what was run is "
              "written (summary.json: complete false)", file=sys.stderr)
        return exc.exit_code
    except RunFailed as exc:
        cause = exc.__cause__
        written = "what was run is written (summary.json: complete false)"
        if isinstance(cause, (ConfigError, HostStateError, WorkspaceError)):
            # the scenario asked for what the robot refuses (the message names it): a user error
            print(f"naza {args.command}: error: {cause}; {written}", file=sys.stderr)
            return 2
        import traceback  # anything else failing inside the simulation: a failure

        if cause is not None:
            traceback.print_exception(cause, file=sys.stderr)
        print(f"naza {args.command}: error: {exc}; {written}", file=sys.stderr)
        return 1
    except (ConfigError, ValueError) as exc:
        print(f"naza {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:      # a command the robot refused mid-run, a Zenoh session that cannot open
        print(f"naza {args.command}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"naza {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
