"""The security flags of the comms sub-commands and the session they make.

``--secure DIR``, ``--cert NAME``, ``--insecure`` and ``--session FILE`` (:func:`add_security_args`),
read together with the Zenoh session flags of :func:`comms.args.add_session_args` by
:func:`session_config`.
"""

from __future__ import annotations

import argparse
from typing import Any

from comms.keys import DEFAULT_ROBOT
from comms.session import DEFAULT_CONNECT, SECURE_PROTOCOL, SessionConfig, with_protocol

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


__all__ = ["SESSION_FILE_KEYS", "add_security_args", "load_session_file", "session_config"]
