"""``naza node``: the ``leg``, ``plant``, ``host``, ``list`` and ``info`` sub-commands.

Registered by ``naza/cli.py`` (:func:`add_node_parser`) and ``python -m naza.node``
(:func:`add_node_subcommands`); what they need from outside comms/ (scenarios, the plant) comes in
through :class:`NodeWiring`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from comms.args import (
    HelpFormatter,
    add_duration_arg,
    add_session_args,
    add_udp_arg,
    add_wall_timeout_arg,
    positive_float,
    udp_target,
)
from comms.cli_support import print_line, reports_link_errors, stop_on_signals
from comms.lockstep import TIMINGS, LockstepConfig
from comms.session import SessionConfig
from comms.session_args import add_security_args, session_config

_FMT = HelpFormatter


def _secured(conf: SessionConfig) -> str:
    return f", TLS as {conf.security.name!r}" if conf.security is not None else ""


REALTIME_DEADLINE_S = 0.5
"""The plant node's ``--deadline`` with ``--timing realtime`` when none is given (s of wall time)."""


def timing_config(timing: str, deadline_s: float | None, watchdog_s: float | None, **others: Any) -> LockstepConfig:
    """The :class:`LockstepConfig` of ``--timing``, ``--deadline`` and ``--watchdog`` (None: not given).

    ``--deadline`` is for ``--timing realtime`` only (default :data:`REALTIME_DEADLINE_S`),
    ``--watchdog`` for ``--timing deterministic`` only: a flag given for the other timing is an
    error rather than silently ignored.

    Raises:
        ValueError: a flag for the other timing, or a setting out of range.
    """
    if timing == "deterministic" and deadline_s is not None:
        raise ValueError(f"--deadline {deadline_s:g} applies to --timing realtime; deterministic timing waits "
                         "for every command (--watchdog S bounds how long a hung node can stall a tick)")
    if timing == "realtime" and watchdog_s is not None:
        raise ValueError(f"--watchdog {watchdog_s:g} applies to --timing deterministic; realtime timing waits "
                         "--deadline S per tick")
    if deadline_s is None:
        deadline_s = REALTIME_DEADLINE_S
    if watchdog_s is None:
        watchdog_s = LockstepConfig.watchdog_s
    return LockstepConfig(timing=timing, deadline_s=deadline_s, watchdog_s=watchdog_s, **others)


@dataclass(frozen=True)
class NodeWiring:
    """What the node commands need from outside comms/ (``naza.wiring`` gives the simulator's).

    Attributes:
        resolve_spec: ``resolve_spec(scenario, spec_file, duration_s) -> RunSpec``.
        serve_plant: ``serve_plant(conf, spec, lockstep, stop, progress=...) -> PlantResult``: build the
            plant of ``spec`` and serve it (:func:`comms.distributed.serve_plant`).
    """

    resolve_spec: Callable[..., Any]
    serve_plant: Callable[..., Any]


def add_node_parser(sub: argparse._SubParsersAction, wiring: NodeWiring) -> None:
    """Register ``naza node`` (``leg``, ``plant``, ``host``, ``list``, ``info``).

    Args:
        sub: the sub-command registry.
        wiring: how scenarios become specs and how the plant is built.
    """
    p = sub.add_parser(
        "node", formatter_class=_FMT, help="run a leg node, list live nodes, query a node's info",
        description="Comms nodes of the host/slave-CPU framework. 'naza node leg I' runs leg I's controller "
        "in lockstep with a plant node (same as python -m naza.node leg I).",
    )
    add_node_subcommands(p, wiring)


def add_node_subcommands(p: argparse.ArgumentParser, wiring: NodeWiring) -> None:
    """The ``leg``, ``plant``, ``host``, ``list`` and ``info`` sub-commands (naza node, python -m naza.node)."""
    from legs.controller import VELOCITY_LOOPS as CONTROLLERS
    from legs.interfaces import AXES

    p.set_defaults(wiring=wiring)

    nsub = p.add_subparsers(dest="node_command", required=True, metavar="NODE_COMMAND")
    leg = nsub.add_parser(
        "leg", formatter_class=_FMT, help="run leg nodes until SIGTERM/SIGINT or --wall-timeout",
        description="Subscribe to naza/<robot>/leg/<I>/sensors, run the leg controller on each reading and "
        "publish the thrusts (N) on .../leg/<I>/cmd with the same tick. References: --reference target (robot "
        "runs: the host node's per-tick .../leg/<I>/target, controller built as in process for the robot of "
        "--scenario/--spec; several indices run several nodes in one process), --reference sine (one leg of "
        "legs.config.LegConfig, neutral pose plus a sine, deterministic) or --reference topic (sample and hold "
        "of .../leg/<I>/ref, neutral pose until the first).",
    )
    leg.add_argument("index", type=int, nargs="+", help="leg index (several with --reference target)")
    add_session_args(leg)
    add_security_args(leg)
    _add_spec_args(leg)
    leg.add_argument("--name", default=None, help="node name (default leg<I>)")
    leg.add_argument("--controller", choices=CONTROLLERS, default="mpc", help="velocity loop (sine/topic)")
    leg.add_argument("--reference", choices=("target", "sine", "topic"), default="sine",
                     help="where references come from")
    leg.add_argument("--axis", choices=AXES, default="z", help="axis of the sine reference")
    leg.add_argument("--amp", type=float, default=0.0, help="sine amplitude (m for x/y/z, rad for angles); 0 holds")
    leg.add_argument("--freq", type=positive_float, default=1.0, help="sine frequency (Hz)")
    leg.add_argument("--phase-per-leg", type=float, default=0.0, help="sine phase offset per leg index (rad)")
    leg.add_argument("--status-hz", type=positive_float, default=100.0, help="leg status rate (Hz of plant time)")
    add_wall_timeout_arg(leg, "SIGTERM/SIGINT")
    leg.add_argument("--json", action="store_true", help="print the node's counters as one JSON line at exit")
    leg.set_defaults(func=main_node_leg)

    plant = nsub.add_parser(
        "plant", formatter_class=_FMT, help="run the PyBullet robot as the plant node (robot runs)",
        description="Build the scenario's PyBullet world standing, wait for the host node and every leg node, "
        "then step in lockstep: per tick publish plant/state and leg/<i>/sensors, wait for host/cmd and every "
        "leg/<i>/cmd, apply, advance. --timing deterministic (default): a tick waits for every command however "
        "long it takes, so the trajectory is the in-process one on any machine under any load; a dead node is "
        "noticed by its liveliness token, a hung one after --watchdog s of wall time. --timing realtime: a tick "
        "waits up to --deadline s of wall time and a later command is a miss (the leg's last thrust held). A "
        "leg that dies is held at its last thrust and rejoins when restarted. Exits after the scenario's "
        "duration.",
    )
    add_session_args(plant)
    add_security_args(plant)
    _add_spec_args(plant)
    add_duration_arg(plant, None, "the scenario's")
    plant.add_argument("--timing", choices=TIMINGS, default="deterministic",
                       help="deterministic: wait for every command (simulation); realtime: wall-clock deadline")
    plant.add_argument("--deadline", type=positive_float, default=None, metavar="S",
                       help=f"--timing realtime: wall time a tick waits for every command (s; default "
                       f"{REALTIME_DEADLINE_S})")
    plant.add_argument("--watchdog", type=positive_float, default=None, metavar="S",
                       help=f"--timing deterministic: wall time without a command after which a node counts as "
                       f"hung and the tick as missed (s; default {LockstepConfig.watchdog_s})")
    plant.add_argument("--max-misses", type=int, default=3, help="missed ticks in a row that drop a leg")
    plant.add_argument("--start-timeout", type=positive_float, default=120.0,
                       help="how long to wait for the host and leg nodes (s)")
    plant.add_argument("--leg-groups", type=leg_groups_arg, default=None, metavar="A-B,...",
                       help="the legs each leg process serves, e.g. 0-2,3-5: one readings and one commands message "
                       "per group and tick, and every target in one message (default: one of each per leg)")
    plant.add_argument("--trace", default=None, help="write the trace (.npz) here at the end")
    plant.add_argument("--stats", default=None, help="write the counters and timings (JSON) here at the end")
    plant.add_argument("--progress", action="store_true", help="progress bar on stderr")
    plant.add_argument("--json", action="store_true", help="print the counters as one JSON line at exit")
    plant.set_defaults(func=main_node_plant)

    host = nsub.add_parser(
        "host", formatter_class=_FMT, help="run the host node (gait, state machine, leg watchdog)",
        description="Ask the plant node for the initial state, reset the host standing there, then answer every "
        "plant/state tick with leg/<i>/target and host/cmd; publish body/state and gait/phase; watch every leg "
        "node's liveliness (safe stop when one goes, resume once all answer again). Exits when the plant leaves.",
    )
    add_session_args(host)
    add_security_args(host)
    _add_spec_args(host)
    host.add_argument("--status-hz", type=positive_float, default=100.0,
                      help="body state / gait phase rate (Hz of plant time)")
    host.add_argument("--no-resume", action="store_true", help="stay in safe stop after a leg rejoins")
    host.add_argument("--rejoin-settle", type=float, default=0.1,
                      help="plant time every leg must answer before resuming (s)")
    add_udp_arg(host)
    host.add_argument("--start-timeout", type=positive_float, default=120.0,
                      help="how long to wait for the plant and the leg nodes (s)")
    host.add_argument("--json", action="store_true", help="print the counters as one JSON line at exit")
    host.add_argument("--stats", default=None, help="write the counters (JSON) here at exit")
    host.set_defaults(func=main_node_host)

    lst = nsub.add_parser("list", formatter_class=_FMT, help="names of the live nodes (liveliness tokens)")
    add_session_args(lst)
    add_security_args(lst)
    lst.add_argument("--timeout", type=positive_float, default=1.0, help="how long to collect replies (s)")
    lst.add_argument("--json", action="store_true", help="print a JSON list")
    lst.set_defaults(func=main_node_list)

    info = nsub.add_parser("info", formatter_class=_FMT, help="a node's version and parameters (its queryable)")
    info.add_argument("name", help="node name, e.g. leg0 or plant")
    add_session_args(info)
    add_security_args(info)
    info.add_argument("--timeout", type=positive_float, default=1.0, help="how long to wait for the reply (s)")
    info.set_defaults(func=main_node_info)


def _add_spec_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("scenario")
    g.add_argument("--scenario", default=None, help="scenario name or TOML path (sim.scenario); default: the "
                   "built-in one (stand 0.2 s, then a tripod walk)")
    g.add_argument("--spec", default=None, help="spec file written by a local distributed run (overrides "
                   "--scenario)")


def _spec_of(args: argparse.Namespace, duration_s: float | None = None) -> Any:
    return args.wiring.resolve_spec(args.scenario, args.spec, duration_s)


@reports_link_errors("node plant")
def leg_groups_arg(text: str) -> list[list[int]]:
    """``--leg-groups 0-2,3-5`` (``A-B`` or ``A`` per group) as lists of legs.

    Raises:
        argparse.ArgumentTypeError: a group that is not ``A-B`` with integers A <= B.
    """
    groups = []
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        if not a.isdigit() or (sep and not b.isdigit()) or (sep and int(b) < int(a)):
            raise argparse.ArgumentTypeError(f"leg group {part!r} is not A-B (legs A..B, A <= B) or A")
        groups.append(list(range(int(a), int(b if sep else a) + 1)))
    return groups


def main_node_plant(args: argparse.Namespace) -> int:
    """Run ``naza node plant``; returns the exit code (1 when the plant stopped safely)."""
    from comms.distributed import save_plant_result

    lockstep = timing_config(args.timing, args.deadline, args.watchdog, max_consecutive_misses=args.max_misses,
                             start_timeout_s=args.start_timeout, leg_loss="hold")
    spec = _spec_of(args, args.duration)
    conf = session_config(args, "plant", n_legs=spec.robot.n_legs, listens=True)
    print(f"plant: {conf.keys.root}, listen {list(conf.listen_endpoints)}, connect {list(conf.connect)}"
          f"{_secured(conf)}", file=sys.stderr, flush=True)
    with stop_on_signals() as stop:
        if args.leg_groups is not None:
            from comms.keys import check_leg_groups

            check_leg_groups(args.leg_groups, spec.robot.n_legs)
            result = args.wiring.serve_plant(conf, spec, lockstep, stop, progress=args.progress,
                                             leg_groups=args.leg_groups)
        else:
            result = args.wiring.serve_plant(conf, spec, lockstep, stop, progress=args.progress)
    st = result.stats
    print(f"plant: {st['ticks']} ticks, {st['sim_s']:.3f} s simulated in {st['wall_s']:.1f} s (RTF "
          f"{st['rtf']:.3f}), tick median {st['tick_median_us']:.0f} us p99 {st['tick_p99_us']:.0f} us, "
          f"misses {st['misses']}", file=sys.stderr, flush=True)
    if args.trace is not None:
        save_plant_result(result, args.trace, args.stats)
    elif args.stats is not None:
        from pathlib import Path

        Path(args.stats).write_text(json.dumps(st, indent=1))
    if args.json:
        print_line({k: v for k, v in st.items() if not (isinstance(v, float) and not math.isfinite(v))})
    return 1 if st["safe_stop"] else 0


@reports_link_errors("node host")
def main_node_host(args: argparse.Namespace) -> int:
    """Run ``naza node host``; returns the exit code."""
    from comms.distributed import serve_host
    from comms.host_node import HostNodeConfig
    from comms.udp import UdpStatusSender
    from robot.supervisor import SupervisorConfig

    spec = _spec_of(args)
    conf = session_config(args, "host", n_legs=spec.robot.n_legs)
    config = HostNodeConfig(status_rate_hz=args.status_hz,
                            supervisor=SupervisorConfig(resume_on_rejoin=not args.no_resume,
                                                        rejoin_settle_s=args.rejoin_settle),
                            start_timeout_s=args.start_timeout)
    target = udp_target(args.udp)
    udp = None if target is None else UdpStatusSender(target[0], target[1], args.status_hz)
    print(f"host: {conf.keys.root}, connect {list(conf.connect)}{_secured(conf)}", file=sys.stderr, flush=True)
    try:
        with stop_on_signals() as stop:
            counters = serve_host(conf, spec, stop, args.start_timeout, config, udp)
    finally:
        if udp is not None:
            udp.close()
    print(f"host: {counters['ticks']} ticks, mode {counters['mode']}, faults {counters['faults']}",
          file=sys.stderr, flush=True)
    if args.stats is not None:
        from pathlib import Path

        Path(args.stats).write_text(json.dumps(counters, indent=1))
    if args.json:
        print_line(counters)
    return 0


def main_node(args: argparse.Namespace) -> int:
    """Dispatch ``naza node <command>``; returns the exit code."""
    return int(args.func(args))


@reports_link_errors("node leg")
def main_node_leg(args: argparse.Namespace) -> int:
    """Run ``naza node leg I``; returns the exit code."""
    from comms.leg_node import LegNode
    from comms.node import SineReference
    from comms.session import open_session
    from legs.config import LegConfig
    from legs.controller import ControllerConfig, LegController
    from legs.interfaces import LegReference

    if args.reference == "target":
        from comms.distributed import serve_legs

        if args.name is not None:
            raise ValueError("--name is for --reference sine/topic; robot leg nodes are named leg<I>")
        spec = _spec_of(args)
        conf = session_config(args, "leg", legs=tuple(args.index), n_legs=spec.robot.n_legs)
        with stop_on_signals() as stop:
            counters = serve_legs(conf, spec, args.index, stop, args.wall_timeout, args.status_hz)
        if args.json:
            for c in counters:
                print_line(c)
        return 0
    if len(args.index) != 1:
        raise ValueError(f"--reference {args.reference} runs one leg node; got indices {args.index}")
    args.index = args.index[0]
    conf = session_config(args, "leg", legs=(args.index,))
    if conf.secure and args.name is not None:
        raise ValueError("--name does not apply with --secure: a leg node is named leg<I>, the name the access "
                         "rules know")
    leg_cfg = LegConfig()
    controller = LegController(leg_cfg, ControllerConfig(velocity_loop=args.controller), f"leg {args.index}")
    neutral = leg_cfg.neutral_pose()
    params: dict[str, Any] = {"reference_kind": args.reference}
    if args.reference == "sine":
        ref_fn = SineReference(tuple(float(v) for v in neutral), args.axis, args.amp, args.freq, args.phase_per_leg)
        params.update(axis=args.axis, amp=args.amp, freq_hz=args.freq, phase_per_leg_rad=args.phase_per_leg)
        initial = None
    else:
        ref_fn = None
        initial = LegReference(neutral.copy())
    with stop_on_signals() as stop, open_session(conf) as session:
        node = LegNode(session, args.index, controller, conf.keys, reference_fn=ref_fn, initial_reference=initial,
                       name=args.name, status_rate_hz=args.status_hz, parameters=params)
        try:
            print(f"{node.name}: ready on {conf.keys.leg_sensors(args.index)} -> {conf.keys.leg_cmd(args.index)}",
                  file=sys.stderr, flush=True)
            stop.wait(args.wall_timeout)
            counters = {"node": node.name, "commands": node.commands, "last_tick": node.last_tick,
                        "errors": node.errors, "stale": node.stale, "skipped": node.skipped,
                        "deadline_misses": node.deadline_misses, "rejected": node.rejects.by_problem()}
        finally:
            node.close()
    if args.json:
        print_line(counters)
    return 0


@reports_link_errors("node list")
def main_node_list(args: argparse.Namespace) -> int:
    """Run ``naza node list``; returns the exit code."""
    from comms.presence import alive_nodes
    from comms.session import open_session

    conf = session_config(args, "monitor")
    with open_session(conf) as session:
        names = alive_nodes(session, conf.keys, args.timeout)
    if args.json:
        print_line(names)
    else:
        print("\n".join(names) if names else f"no live node under {conf.keys.root}", flush=True)
    return 0


@reports_link_errors("node info")
def main_node_info(args: argparse.Namespace) -> int:
    """Run ``naza node info NAME``; returns the exit code (1 when the node does not answer)."""
    from comms.presence import query_info
    from comms.session import open_session

    conf = session_config(args, "monitor")
    with open_session(conf) as session:
        try:
            info = query_info(session, conf.keys, args.name, args.timeout)
        except TimeoutError as exc:
            print(f"naza node info: {exc}", file=sys.stderr)
            return 1
    print(json.dumps(info, indent=2), flush=True)
    return 0


__all__ = ["REALTIME_DEADLINE_S", "NodeWiring", "add_node_parser", "add_node_subcommands", "main_node",
           "main_node_host", "main_node_info", "main_node_leg", "main_node_list", "main_node_plant", "timing_config"]
