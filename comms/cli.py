"""Sub-commands of ``naza`` for the comms layer: ``status``, ``monitor``, ``node`` and ``certs``.

Register them in ``naza/cli.py``::

    from comms.cli import add_certs_parser, add_monitor_parser, add_node_parser, add_status_parser
    add_status_parser(sub); add_monitor_parser(sub); add_node_parser(sub); add_certs_parser(sub)

Each parser sets ``func`` to a typed ``main_x(args) -> int``. ``status`` and ``monitor`` are defined
here; ``node`` in :mod:`comms.node_cli`, ``certs`` in :mod:`comms.certs_cli` (their names are
importable from here too). The argument helpers every command shares (``--duration``,
``--wall-timeout``, ``--udp``, the Zenoh session) live in :mod:`comms.args`, the security flags
(``--secure``, ``--cert``, ``--insecure``, ``--session``) and :func:`session_config` in
:mod:`comms.session_args`, what every ``main_x`` shares (signals, link errors, JSON lines) in
:mod:`comms.cli_support`.
"""

from __future__ import annotations

import argparse
import math
import queue
import sys
import time
from collections.abc import Callable
from typing import Any

from comms.args import (
    HelpFormatter,
    add_session_args,
    add_wall_timeout_arg,
    positive_float,
    session_config_from_args,  # noqa: F401 - re-exported: the plain session of add_session_args' flags
)
from comms.certs_cli import add_certs_parser, main_certs_init, main_certs_issue, main_certs_show
from comms.cli_support import print_line, reports_link_errors, stop_on_signals
from comms.keys import Keys
from comms.node_cli import (
    REALTIME_DEADLINE_S,
    NodeWiring,
    add_node_parser,
    add_node_subcommands,
    main_node,
    main_node_host,
    main_node_info,
    main_node_leg,
    main_node_list,
    main_node_plant,
    timing_config,
)
from comms.session_args import SESSION_FILE_KEYS, add_security_args, load_session_file, session_config
from comms.udp import DEFAULT_MONITOR_HOST, DEFAULT_MONITOR_PORT

_FMT = HelpFormatter


def _fmt(v: Any, spec: str = ".4g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


# --------------------------------------------------------------------------------------
# naza status
def add_status_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``naza status``."""
    p = sub.add_parser(
        "status", formatter_class=_FMT,
        help="live robot status from Zenoh (table, --json lines, --hz rates)",
        description="Subscribe to naza/<robot>/body/state, gait/phase, leg/*/status and node/*/health and show "
        "them: a live table by default, one JSON line per message with --json, message rates per topic with "
        "--hz (like ros2 topic hz). Units: SI (m, rad, s, N); solve times in microseconds. Exit code 1 when "
        "--wall-timeout is given and nothing arrived.",
    )
    add_session_args(p)
    add_security_args(p)
    p.add_argument("--json", action="store_true", help="one JSON line per message (with --hz: per rate report)")
    p.add_argument("--hz", action="store_true", help="print message rates per topic every --interval seconds")
    add_wall_timeout_arg(p)
    p.add_argument("--interval", type=positive_float, default=1.0, help="table / rate refresh period (s, wall)")
    p.set_defaults(func=main_status)


def format_status(keys: Keys, latest: dict[str, tuple[str, dict[str, Any]]], alive: set[str],
                  rejected: int) -> str:
    """Text table of the latest status messages."""
    lines = [f"robot {keys.robot} ({keys.root})"]
    body = latest.get(keys.body_state)
    if body:
        m = body[1]
        pose = " ".join(f"{v:+.4f}" for v in m["pose"])
        lines.append(f"body  t={m['t_s']:.3f} s  mode={m['mode']}  pose [m m m rad rad rad] {pose}")
    gait = latest.get(keys.gait_phase)
    swing: list[bool] = []
    if gait:
        m = gait[1]
        swing = m["in_swing"]
        lines.append(f"gait  t={m['t_s']:.3f} s  {m['gait']}  phase {m['phase']:.3f}")
    legs = sorted((m["leg"], m) for kind, m in latest.values() if kind == "leg_status")
    if legs:
        lines.append(f"{'leg':>4} {'swing':>5} {'t (s)':>9} {'err (mm)':>9} {'solve (us)':>10} "
                     f"{'dl miss':>7} {'qp fail':>7}  status")
        for i, m in legs:
            sw = ("yes" if swing[i] else "no") if i < len(swing) else "-"
            err = None if m["tracking_error_m"] is None else m["tracking_error_m"] * 1e3
            lines.append(f"{i:>4} {sw:>5} {m['t_s']:>9.3f} {_fmt(err, '.3f'):>9} {m['solve_us']:>10.0f} "
                         f"{m['deadline_misses']:>7} {m['qp_failures']:>7}  {m['mpc_status']}")
    health = sorted((m["node"], m) for kind, m in latest.values() if kind == "node_health")
    for name, m in health:
        lines.append(f"node {name}: {m['state']} {m['detail']}".rstrip())
    lines.append(f"alive: {', '.join(sorted(alive)) or '-'}   rejected payloads: {rejected}")
    if len(lines) == 2 and not body:
        lines.insert(1, "no status received yet")
    return "\n".join(lines)


@reports_link_errors("status")
def main_status(args: argparse.Namespace) -> int:
    """Run ``naza status``; returns the exit code."""
    from comms.session import open_session
    from comms.status import StatusSubscriber

    conf = session_config(args, "monitor")
    keys = conf.keys
    lines: queue.SimpleQueue[tuple[str, str, dict[str, Any]]] = queue.SimpleQueue()
    echo = args.json and not args.hz
    on_message: Callable[[str, str, dict[str, Any]], None] | None = (
        (lambda key, kind, msg: lines.put((key, kind, msg))) if echo else None
    )
    end = math.inf if args.wall_timeout is None else time.monotonic() + args.wall_timeout
    tty = sys.stdout.isatty()
    with stop_on_signals() as stop, open_session(conf) as session:
        sub = StatusSubscriber(session, keys, on_message=on_message)

        def report() -> None:
            if echo:
                while not lines.empty():
                    key, kind, msg = lines.get_nowait()
                    print_line({"key": key, "kind": kind, "msg": msg})
            elif args.hz and args.json:
                print_line({"rates": {k: s.as_dict() for k, s in sub.meter.stats().items()}})
            elif args.hz:
                print(sub.meter.format() + "\n", flush=True)
            else:
                table = format_status(keys, sub.latest(), sub.liveliness.alive, sub.rejects.total)
                print(("\x1b[2J\x1b[H" if tty else "") + table + ("" if tty else "\n"), flush=True)

        try:
            next_report = time.monotonic() + args.interval
            while not stop.is_set() and time.monotonic() < end:
                if echo:
                    try:
                        key, kind, msg = lines.get(timeout=max(0.0, min(0.1, end - time.monotonic())))
                    except queue.Empty:
                        continue
                    print_line({"key": key, "kind": kind, "msg": msg})
                    continue
                stop.wait(max(0.0, min(next_report, end) - time.monotonic()))
                if time.monotonic() >= next_report:
                    next_report += args.interval
                    report()
            report()
            received = sub.received
        finally:
            sub.close()
    if args.wall_timeout is not None and received == 0:
        print(f"naza status: no status received on {keys.root}/... within {args.wall_timeout} s "
              f"(connect {', '.join(conf.connect)})", file=sys.stderr)
        return 1
    return 0


# --------------------------------------------------------------------------------------
# naza monitor
def add_monitor_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``naza monitor``."""
    p = sub.add_parser(
        "monitor", formatter_class=_FMT,
        help="receive the UDP status datagrams (lost / out-of-order / duplicate counts)",
        description="Bind a UDP port and receive the JSON status datagrams of UdpStatusSender; count, per "
        "sender, lost, out-of-order and duplicate datagrams by sequence number. Prints a summary every "
        "--interval seconds, or one JSON line per datagram with --json; always a final summary. Exit code 1 "
        "when --wall-timeout is given and nothing arrived.",
    )
    p.add_argument("--port", type=int, default=DEFAULT_MONITOR_PORT, help="UDP port to bind")
    p.add_argument("--host", default=DEFAULT_MONITOR_HOST, help="address to bind (0.0.0.0: every interface)")
    add_wall_timeout_arg(p)
    p.add_argument("--interval", type=positive_float, default=1.0, help="summary period (s, wall)")
    p.add_argument("--json", action="store_true", help="one JSON line per datagram, then a summary line")
    p.set_defaults(func=main_monitor)


def _format_monitor(summary: dict[str, Any]) -> str:
    lines = [f"udp monitor on port {summary['port']}"]
    for sender, s in summary["senders"].items():
        rate = "-" if s["rate_hz"] is None else f"{s['rate_hz']:.1f} Hz"
        lines.append(f"  {sender}: received {s['received']}  lost {s['lost']}  out-of-order {s['out_of_order']}  "
                     f"duplicates {s['duplicates']}  restarts {s['restarts']}  rate {rate}")
    if not summary["senders"]:
        lines.append("  no datagrams yet")
    if summary["rejected"]:
        lines.append(f"  rejected: {summary['rejected']}")
    return "\n".join(lines)


@reports_link_errors("monitor")
def main_monitor(args: argparse.Namespace) -> int:
    """Run ``naza monitor``; returns the exit code."""
    from comms.udp import UdpMonitor, datagram_json

    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    end = math.inf if args.wall_timeout is None else time.monotonic() + args.wall_timeout
    total = 0
    with stop_on_signals() as stop, UdpMonitor(args.port, args.host) as mon:
        next_report = time.monotonic() + args.interval
        while not stop.is_set():
            now = time.monotonic()
            if now >= end:
                break
            dg = mon.receive(min(0.1, end - now, max(0.001, next_report - now)))
            if dg is not None:
                total += 1
                if args.json:
                    print(datagram_json(dg), flush=True)
            if not args.json and time.monotonic() >= next_report:
                next_report += args.interval
                print(_format_monitor(mon.summary()), flush=True)
        summary = mon.summary()
    if args.json:
        print_line({"summary": summary})
    else:
        print(_format_monitor(summary), flush=True)
    if args.wall_timeout is not None and total == 0:
        print(f"naza monitor: no datagram on udp port {summary['port']} within {args.wall_timeout} s",
              file=sys.stderr)
        return 1
    return 0


__all__ = ["REALTIME_DEADLINE_S", "SESSION_FILE_KEYS", "NodeWiring", "add_certs_parser", "add_monitor_parser",
           "add_node_parser", "add_node_subcommands", "add_security_args", "add_status_parser", "format_status",
           "load_session_file", "main_certs_init", "main_certs_issue", "main_certs_show", "main_monitor",
           "main_node", "main_node_host", "main_node_info", "main_node_leg", "main_node_list", "main_node_plant",
           "main_status", "session_config", "session_config_from_args", "timing_config"]
