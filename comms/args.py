"""Argument helpers shared by every ``naza`` sub-command (one flag name, one help text each).

The words the CLI uses, defined here once:

- ``--duration S``: **simulated** seconds to run (``naza walk``, ``stand``, ``leg-track``,
  ``node plant``). Never wall time.
- ``--wall-timeout S``: **wall-clock** seconds after which a command that otherwise runs until
  Ctrl-C stops by itself (``naza status``, ``monitor``, ``node leg``).
- ``--udp HOST:PORT``: where status datagrams go (a ``naza monitor``); ``off`` sends none.
- ``--robot``, ``--connect``, ``--listen``, ``--mode``, ``--lease-ms``: the Zenoh session.

:class:`HelpFormatter` prints each option's default once: appended as ``(default: X)`` when
the help text does not speak of its default itself, and never for a default of None or an
off switch.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from comms.keys import DEFAULT_ROBOT
from comms.session import DEFAULT_CONNECT, MODES, SessionConfig
from comms.udp import DEFAULT_MONITOR_HOST, DEFAULT_MONITOR_PORT

UDP_OFF = "off"
"""The ``--udp`` value that sends no datagram."""
DEFAULT_UDP = f"{DEFAULT_MONITOR_HOST}:{DEFAULT_MONITOR_PORT}"
"""The monitor ``naza monitor`` listens on by default."""


class HelpFormatter(argparse.HelpFormatter):
    """Help with each default shown once: ``(default: X)`` appended only where it says something.

    Nothing is appended when the help text already names its default (it contains "default"),
    when the default is None (the help says what happens instead) or for a store-true switch.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if "default" in text or action.default is None or action.default is argparse.SUPPRESS:
            return text
        if action.nargs == 0:                        # switches: store_true / store_false / count
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            return f"{text} (default: %(default)s)"
        return text


def positive_float(text: str) -> float:
    """``type=`` of a finite number > 0 (argparse quotes the text when it is not)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


# --------------------------------------------------------------------------------------
# time
def add_duration_arg(p: argparse.ArgumentParser | Any, default: float | None, default_text: str | None = None,
                     ) -> None:
    """Add ``--duration S``: simulated seconds to run.

    Args:
        p: parser or argument group.
        default: the default (s); None when the command derives it (say how in ``default_text``).
        default_text: how the default is chosen when ``default`` is None, e.g. "the scenario's".
    """
    text = "simulated seconds to run (not wall time)"
    if default is None and default_text:
        text += f" (default: {default_text})"
    p.add_argument("--duration", type=positive_float, default=default, metavar="S", help=text)


def add_wall_timeout_arg(p: argparse.ArgumentParser | Any, until: str = "Ctrl-C") -> None:
    """Add ``--wall-timeout S``: stop after S seconds of wall-clock time (default: run until ``until``)."""
    p.add_argument("--wall-timeout", type=positive_float, default=None, metavar="S",
                   help=f"stop after this many seconds of wall-clock time (default: run until {until})")


# --------------------------------------------------------------------------------------
# UDP status
def add_udp_arg(p: argparse.ArgumentParser | Any, default: str = UDP_OFF) -> None:
    """Add ``--udp HOST:PORT``: send status datagrams to a monitor; ``off`` for none.

    Read the value with :func:`udp_target`.
    """
    p.add_argument("--udp", default=default, metavar="HOST:PORT",
                   help=f"send status datagrams to the UDP monitor (`naza monitor`) at HOST:PORT; '{UDP_OFF}' "
                   "sends none")


def udp_target(text: str | None) -> tuple[str, int] | None:
    """``(host, port)`` of a ``--udp`` value, None for ``off`` (or None).

    Raises:
        ValueError: not HOST:PORT with a port in 1..65535 (the value is quoted).
    """
    if text is None or text == UDP_OFF:
        return None
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"--udp must be HOST:PORT with a port in 1..65535, or '{UDP_OFF}', got {text!r}")
    return host, int(port)


# --------------------------------------------------------------------------------------
# Zenoh session
def add_session_args(p: argparse.ArgumentParser) -> None:
    """Add ``--robot``, ``--connect``, ``--listen``, ``--mode`` and ``--lease-ms``."""
    g = p.add_argument_group("zenoh session")
    g.add_argument("--robot", default=DEFAULT_ROBOT, help="robot name: keys live under naza/<robot>/")
    g.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                   help=f"endpoint to connect to, repeatable (default: {DEFAULT_CONNECT})")
    g.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                   help="endpoint to listen on, repeatable (default: tcp/127.0.0.1:0, loopback only)")
    g.add_argument("--mode", choices=MODES, default="peer", help="zenoh session mode")
    g.add_argument("--lease-ms", type=int, default=None,
                   help="transport lease (ms): how fast a hung (not killed) peer is dropped (default: zenoh's 10 s)")


def session_config_from_args(args: argparse.Namespace) -> SessionConfig:
    """The :class:`SessionConfig` of :func:`add_session_args`'s arguments (connect default: the host)."""
    connect = tuple(args.connect) if args.connect else (DEFAULT_CONNECT,)
    listen = tuple(args.listen) if args.listen else None
    return SessionConfig(mode=args.mode, listen=listen, connect=connect, robot=args.robot, lease_ms=args.lease_ms)


__all__ = ["DEFAULT_UDP", "UDP_OFF", "HelpFormatter", "add_duration_arg", "add_session_args", "add_udp_arg",
           "add_wall_timeout_arg", "positive_float", "session_config_from_args", "udp_target"]
