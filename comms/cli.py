"""Sub-commands of ``naza`` for the comms layer: ``status``, ``monitor``, ``node`` and ``certs``.

Register them in ``naza/cli.py``::

    from comms.cli import add_certs_parser, add_monitor_parser, add_node_parser, add_status_parser
    add_status_parser(sub); add_monitor_parser(sub); add_node_parser(sub); add_certs_parser(sub)

Each parser sets ``func`` to a typed ``main_x(args) -> int``. The argument helpers every command
shares (``--duration``, ``--wall-timeout``, ``--udp``, the Zenoh session) live in :mod:`comms.args`.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from comms.args import (
    HelpFormatter,
    add_duration_arg,
    add_session_args,
    add_udp_arg,
    add_wall_timeout_arg,
    positive_float,
    session_config_from_args,  # noqa: F401 - re-exported: the plain session of add_session_args' flags
    udp_target,
)
from comms.keys import DEFAULT_ROBOT, Keys
from comms.lockstep import TIMINGS, LockstepConfig
from comms.session import DEFAULT_CONNECT, SECURE_PROTOCOL, SessionConfig, with_protocol
from comms.udp import DEFAULT_MONITOR_HOST, DEFAULT_MONITOR_PORT

_FMT = HelpFormatter


# --------------------------------------------------------------------------------------
@contextlib.contextmanager
def _stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGTERM and SIGINT while inside the block (the previous handlers are restored).

    Handlers are installed only in the main thread; elsewhere the event is never set by signals.
    """
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    for sig in previous:
        signal.signal(sig, lambda *_: stop.set())
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


_Main = Callable[[argparse.Namespace], int]


def _reports_link_errors(name: str) -> Callable[[_Main], _Main]:
    """Decorator: a session that cannot open, or a port in use, gives exit code 2 and one line on stderr."""

    def wrap(main: _Main) -> _Main:
        @functools.wraps(main)
        def run(args: argparse.Namespace) -> int:
            try:
                return main(args)
            except OSError as exc:  # SessionError is a ConnectionError, hence an OSError
                print(f"naza {name}: error: {exc}", file=sys.stderr)
                return 2

        return run

    return wrap


def _print_line(obj: Any) -> None:
    print(json.dumps(obj, separators=(",", ":"), allow_nan=False), flush=True)


def _fmt(v: Any, spec: str = ".4g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


# --------------------------------------------------------------------------------------
# security: --secure DIR, --cert NAME, --insecure, --session FILE
SESSION_FILE_KEYS: tuple[str, ...] = ("robot", "mode", "listen", "connect", "lease_ms", "secure", "cert", "insecure")
"""Keys of a ``--session`` file's ``[session]`` table (each the flag of the same name)."""


def add_security_args(p: argparse.ArgumentParser) -> None:
    """Add ``--secure DIR``, ``--cert NAME``, ``--insecure`` and ``--session FILE``."""
    g = p.add_argument_group("security (docs/comms.md, Security)")
    g.add_argument("--secure", metavar="DIR", default=None,
                   help="TLS with mutual authentication on every link and the robot's access rules, with the "
                   "certificates of DIR (naza certs): DIR/ca.crt and this node's .crt and .key; endpoints become "
                   "tls/ (default: plain links)")
    g.add_argument("--cert", metavar="NAME", default=None,
                   help="with --secure: the certificate to present (default: by role: plant, host, leg<i> / "
                   "legs<a>-<b> for a leg process, the one monitor certificate of DIR for a read-only client)")
    g.add_argument("--insecure", action="store_true",
                   help="listen on a non-loopback endpoint without TLS and without the warning (trusted network)")
    g.add_argument("--session", metavar="FILE", default=None,
                   help="TOML file with a [session] table (robot, mode, listen, connect, lease_ms, secure, cert, "
                   "insecure); flags given on the command line win")


def load_session_file(path: str) -> dict[str, Any]:
    """The ``[session]`` table of a TOML file, checked (lists of endpoints, known keys only).

    Raises:
        ValueError: the file is missing or not TOML, has no ``[session]`` table, an unknown key or
            a value of the wrong type (the key and the value are quoted).
    """
    import tomllib
    from pathlib import Path

    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"--session {path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--session {path}: not TOML: {exc}") from None
    unknown_top = sorted(set(data) - {"session"})
    if unknown_top or not isinstance(data.get("session"), dict):
        raise ValueError(f"--session {path}: expected one [session] table, got {sorted(data) or 'nothing'}")
    table = data["session"]
    unknown = sorted(set(table) - set(SESSION_FILE_KEYS))
    if unknown:
        raise ValueError(f"--session {path}: unknown key(s) {', '.join(unknown)} in [session]; known: "
                         f"{', '.join(SESSION_FILE_KEYS)}")
    types = {"robot": str, "mode": str, "secure": str, "cert": str, "insecure": bool, "lease_ms": int}
    for key, value in table.items():
        if key in ("listen", "connect"):
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise ValueError(f"--session {path}: {key} must be a list of endpoint strings, got {value!r}")
        elif not isinstance(value, types[key]) or (types[key] is int and isinstance(value, bool)):
            raise ValueError(f"--session {path}: {key} must be a {types[key].__name__}, got {value!r}")
    if "secure" in table and not Path(table["secure"]).is_absolute():
        table["secure"] = str(Path(path).resolve().parent / table["secure"])   # relative to the file
    return table


def _merged(args: argparse.Namespace) -> dict[str, Any]:
    """The session settings of the flags, a ``--session`` file filling in what the flags left unset."""
    given = {"robot": args.robot if args.robot != DEFAULT_ROBOT else None,
             "mode": args.mode if args.mode != "peer" else None, "listen": args.listen, "connect": args.connect,
             "lease_ms": args.lease_ms, "secure": args.secure, "cert": args.cert,
             "insecure": args.insecure or None}
    file = load_session_file(args.session) if getattr(args, "session", None) else {}
    out = {k: (v if v is not None else file.get(k)) for k, v in given.items()}
    out["robot"] = out["robot"] or DEFAULT_ROBOT
    out["mode"] = out["mode"] or "peer"
    out["insecure"] = bool(out["insecure"])
    return out


def session_config(args: argparse.Namespace, role: str, legs: tuple[int, ...] = (), n_legs: int | None = None,
                   listens: bool = False) -> SessionConfig:
    """The session of a command: the flags (and ``--session`` file), secured with ``--secure``.

    Args:
        args: parsed flags of :func:`comms.args.add_session_args` and :func:`add_security_args`.
        role: ``plant``, ``host``, ``leg`` or ``monitor`` (read-only clients): which certificate
            is presented by default.
        legs: a leg process's legs.
        n_legs: legs of the robot (default: the default robot model's).
        listens: the node listens by default and connects only when told (the plant); otherwise it
            connects to ``tcp/127.0.0.1:7447`` (``tls/`` when secured) by default.

    Raises:
        comms.security.SecurityError: the certificate directory or certificate is not usable.
        ValueError: a bad ``--session`` file, endpoint or mode.
    """
    from comms.security import SecurityConfig, default_cert_name, default_n_legs

    m = _merged(args)
    security = None
    if m["secure"] is not None:
        name = m["cert"] or default_cert_name(m["secure"], role, legs)
        security = SecurityConfig(m["secure"], name, n_legs if n_legs is not None else default_n_legs())
    elif m["cert"] is not None:
        raise ValueError(f"--cert {m['cert']} needs --secure DIR")
    listen = tuple(m["listen"]) if m["listen"] else None
    if m["connect"]:
        connect: tuple[str, ...] = tuple(m["connect"])
    elif listens:
        connect = ()
    else:
        connect = (with_protocol(DEFAULT_CONNECT, SECURE_PROTOCOL) if security else DEFAULT_CONNECT,)
    return SessionConfig(mode=m["mode"], listen=listen, connect=connect, robot=m["robot"], lease_ms=m["lease_ms"],
                         security=security, insecure=m["insecure"])


def _secured(conf: SessionConfig) -> str:
    return f", TLS as {conf.security.name!r}" if conf.security is not None else ""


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


@_reports_link_errors("status")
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
    with _stop_on_signals() as stop, open_session(conf) as session:
        sub = StatusSubscriber(session, keys, on_message=on_message)

        def report() -> None:
            if echo:
                while not lines.empty():
                    key, kind, msg = lines.get_nowait()
                    _print_line({"key": key, "kind": kind, "msg": msg})
            elif args.hz and args.json:
                _print_line({"rates": {k: s.as_dict() for k, s in sub.meter.stats().items()}})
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
                    _print_line({"key": key, "kind": kind, "msg": msg})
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


@_reports_link_errors("monitor")
def main_monitor(args: argparse.Namespace) -> int:
    """Run ``naza monitor``; returns the exit code."""
    from comms.udp import UdpMonitor, datagram_json

    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    end = math.inf if args.wall_timeout is None else time.monotonic() + args.wall_timeout
    total = 0
    with _stop_on_signals() as stop, UdpMonitor(args.port, args.host) as mon:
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
        _print_line({"summary": summary})
    else:
        print(_format_monitor(summary), flush=True)
    if args.wall_timeout is not None and total == 0:
        print(f"naza monitor: no datagram on udp port {summary['port']} within {args.wall_timeout} s",
              file=sys.stderr)
        return 1
    return 0


# --------------------------------------------------------------------------------------
# naza node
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


@_reports_link_errors("node plant")
def main_node_plant(args: argparse.Namespace) -> int:
    """Run ``naza node plant``; returns the exit code (1 when the plant stopped safely)."""
    from comms.distributed import save_plant_result

    lockstep = timing_config(args.timing, args.deadline, args.watchdog, max_consecutive_misses=args.max_misses,
                             start_timeout_s=args.start_timeout, leg_loss="hold")
    spec = _spec_of(args, args.duration)
    conf = session_config(args, "plant", n_legs=spec.robot.n_legs, listens=True)
    print(f"plant: {conf.keys.root}, listen {list(conf.listen_endpoints)}, connect {list(conf.connect)}"
          f"{_secured(conf)}", file=sys.stderr, flush=True)
    with _stop_on_signals() as stop:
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
        _print_line({k: v for k, v in st.items() if not (isinstance(v, float) and not math.isfinite(v))})
    return 1 if st["safe_stop"] else 0


@_reports_link_errors("node host")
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
        with _stop_on_signals() as stop:
            counters = serve_host(conf, spec, stop, args.start_timeout, config, udp)
    finally:
        if udp is not None:
            udp.close()
    print(f"host: {counters['ticks']} ticks, mode {counters['mode']}, faults {counters['faults']}",
          file=sys.stderr, flush=True)
    if args.json:
        _print_line(counters)
    return 0


def main_node(args: argparse.Namespace) -> int:
    """Dispatch ``naza node <command>``; returns the exit code."""
    return int(args.func(args))


@_reports_link_errors("node leg")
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
        with _stop_on_signals() as stop:
            counters = serve_legs(conf, spec, args.index, stop, args.wall_timeout, args.status_hz)
        if args.json:
            for c in counters:
                _print_line(c)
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
    with _stop_on_signals() as stop, open_session(conf) as session:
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
        _print_line(counters)
    return 0


@_reports_link_errors("node list")
def main_node_list(args: argparse.Namespace) -> int:
    """Run ``naza node list``; returns the exit code."""
    from comms.presence import alive_nodes
    from comms.session import open_session

    conf = session_config(args, "monitor")
    with open_session(conf) as session:
        names = alive_nodes(session, conf.keys, args.timeout)
    if args.json:
        _print_line(names)
    else:
        print("\n".join(names) if names else f"no live node under {conf.keys.root}", flush=True)
    return 0


@_reports_link_errors("node info")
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


# --------------------------------------------------------------------------------------
# naza certs
def add_certs_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``naza certs`` (``init``, ``issue``, ``show``)."""
    from comms.certs import DEFAULT_CA_DAYS, DEFAULT_NODE_DAYS, ROLES

    p = sub.add_parser(
        "certs", formatter_class=_FMT, help="create a robot's CA and its node certificates (for --secure)",
        description="Certificates for `--secure DIR`: a CA per robot (`init`), then one certificate per node "
        "(`issue`): the name is the role's (host, plant, leg<i> or legs<a>-<b>; any other name for a monitor), "
        "because the access rules match it. Keys are EC P-256, mode 0600, never printed. Copy ca.crt and a "
        "node's .crt and .key to the machine that runs it; ca.key stays where certificates are issued.",
    )
    csub = p.add_subparsers(dest="certs_command", required=True, metavar="CERTS_COMMAND")
    init = csub.add_parser("init", formatter_class=_FMT, help="create the robot's CA in DIR")
    init.add_argument("dir", metavar="DIR", help="certificate directory (created with mode 0700)")
    init.add_argument("--robot", default=DEFAULT_ROBOT, help="robot name (in the CA's name)")
    init.add_argument("--days", type=positive_float, default=DEFAULT_CA_DAYS, help="validity (days)")
    init.add_argument("--force", action="store_true", help="replace an existing CA (its certificates stop working)")
    init.set_defaults(func=main_certs_init)
    issue = csub.add_parser("issue", formatter_class=_FMT, help="issue a node certificate signed by DIR's CA")
    issue.add_argument("dir", metavar="DIR", help="certificate directory holding the CA")
    issue.add_argument("name", metavar="NAME", help="node name: host, plant, leg<i>, legs<a>-<b>, or a monitor's")
    issue.add_argument("--role", choices=ROLES, required=True, help="what the node may do (docs/comms.md)")
    issue.add_argument("--host", action="append", default=[], metavar="HOST",
                       help="a DNS name or IP address the node is reached at, repeatable (by default only "
                       "127.0.0.1 and localhost, which are always in)")
    issue.add_argument("--days", type=positive_float, default=DEFAULT_NODE_DAYS, help="validity (days)")
    issue.add_argument("--force", action="store_true", help="replace an existing certificate of that name")
    issue.set_defaults(func=main_certs_issue)
    show = csub.add_parser("show", formatter_class=_FMT, help="list DIR's certificates (no key is read)")
    show.add_argument("dir", metavar="DIR", help="certificate directory")
    show.add_argument("--json", action="store_true", help="print a JSON list")
    show.set_defaults(func=main_certs_show)


def main_certs_init(args: argparse.Namespace) -> int:
    """Run ``naza certs init DIR``; returns the exit code."""
    from comms.certs import init_ca

    made = init_ca(args.dir, args.robot, args.days, overwrite=args.force)
    print(f"CA {made.name}: {made.cert_path} (until {made.not_after:%Y-%m-%d}), key {made.key_path} (mode 0600; "
          f"keep it on this machine)\nsha256 {made.fingerprint}", flush=True)
    return 0


def main_certs_issue(args: argparse.Namespace) -> int:
    """Run ``naza certs issue DIR NAME --role ROLE``; returns the exit code."""
    from comms.certs import issue

    made = issue(args.dir, args.name, args.role, args.host, args.days, overwrite=args.force)
    print(f"{made.role} {made.name}: {made.cert_path}, key {made.key_path} (mode 0600), until "
          f"{made.not_after:%Y-%m-%d}, names {', '.join(made.sans)}\nsha256 {made.fingerprint}", flush=True)
    return 0


def main_certs_show(args: argparse.Namespace) -> int:
    """Run ``naza certs show DIR``; returns the exit code."""
    from pathlib import Path

    from comms.certs import describe

    if not Path(args.dir).is_dir():
        raise ValueError(f"{args.dir}: no such directory")
    rows = describe(args.dir)
    if args.json:
        _print_line(rows)
        return 0
    for r in rows:
        print(f"{r['file']:16s} {r['role']:8s} {r['name']:28s} until {str(r['not_after'])[:10]}  "
              f"key {r['key']}  {', '.join(map(str, r['sans']))}", flush=True)
    if not rows:
        print(f"no certificate in {args.dir}", flush=True)
    return 0
