"""TLS with mutual authentication and role-based access control for a robot's Zenoh bus.

A secured node (``--secure DIR``) opens every link as ``tls/...`` with Zenoh's own TLS
transport (``transport/link/tls``): it presents its certificate (``DIR/<name>.crt``, signed by
the robot's CA ``DIR/ca.crt``) on the links it listens on and on those it opens, checks the
peer's against the same CA (``enable_mtls``), and drops a link when the peer's certificate
expires. A peer without a certificate, with one from another CA, or with an expired one, cannot
open a link at all.

On top of that every secured node runs the same Zenoh access control (``access_control``), built
by :func:`access_control` from the robot's key space (:mod:`comms.keys`) and the certificate
names (:mod:`comms.certs`): with ``default_permission: deny``, a peer may send a node only what
its role allows (ingress), and a node sends a peer only what its role may read (egress):

=========================  ===========================================  =====================================
peer (certificate name)    may publish to the node (ingress put)        may read (egress put / reply)
=========================  ===========================================  =====================================
``host``                   leg/<i>/target, leg/<i>/ref, host/cmd,       everything of the robot
                           legs/target, body/state, gait/phase
``plant``                  plant/state, leg/<i>/sensors,                everything of the robot
                           group/<a>-<b>/sensors
``leg<i>``, ``legs<a>-<b>`` leg/<i>/cmd, leg/<i>/status of its legs,     everything of the robot
                           group/<a>-<b>/cmd of exactly its legs
any other (a monitor)      nothing                                      body/state, gait/phase, leg/*/status,
                                                                        node/*/health, node/*/info, alive/*
=========================  ===========================================  =====================================

Each robot node also announces only its own presence: node/<name>/health, the node/<name>/info
queryable and its replies, the alive/<name> liveliness token. A monitor may subscribe to the
status keys and query info and liveliness; it may not subscribe to commands, sensors or
targets, nor declare a queryable or a token.

Zenoh drops a denied message silently (its logs say so at trace level only:
``RUST_LOG=zenoh::net::routing::interceptor::access_control=trace``); a monitor's publisher on a
command key never sees a matching subscriber, because the nodes do not announce their command
subscribers to it, and the node it aimed at never receives the sample.

The UDP status stream (:mod:`comms.udp`) is not covered: it carries status only, never commands.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import logging
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography.exceptions import InvalidSignature

from comms.certs import (
    CA_CERT,
    CertError,
    check_key_mode,
    common_name,
    leg_cert_name,
    legs_of_name,
    read_cert,
    role_of_name,
)

log = logging.getLogger(__name__)

ALL_MESSAGES: tuple[str, ...] = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")
"""Every message kind Zenoh's access control filters."""

_READ_MESSAGES = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]


class SecurityError(ValueError):
    """A secured session cannot be configured (missing, foreign or expired certificate, wrong endpoint)."""


# --------------------------------------------------------------------------------------
# non-loopback listening without TLS
def endpoint_host(endpoint: str) -> str | None:
    """The host part of ``<proto>/<host>:<port>[?...]`` (None for a unix socket or no port)."""
    proto, _, rest = endpoint.partition("/")
    if proto == "unixsock-stream":
        return None
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    host, sep, _ = address.rpartition(":")
    if not sep:
        return None
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def is_loopback_endpoint(endpoint: str) -> bool:
    """Whether ``endpoint`` can only be reached from this machine (127.0.0.0/8, ::1, localhost, a unix socket).

    ``0.0.0.0`` and ``[::]`` (every interface) and any other name or address are not loopback.
    """
    host = endpoint_host(endpoint)
    if host is None:
        return endpoint.startswith("unixsock-stream/")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def insecure_listen_warnings(listen: Iterable[str]) -> list[str]:
    """One warning per listen endpoint that other machines may reach over a plain (not TLS) link."""
    return [
        f"warning: listening on {ep} without --secure: anyone who can reach it can read the robot's bus and publish "
        "leg commands, targets and plant states into it; run every node with --secure DIR (naza certs), or "
        "pass --insecure on a network you trust"
        for ep in listen if not is_loopback_endpoint(ep)
    ]


# --------------------------------------------------------------------------------------
# the node's certificate
def _check_valid_now(cert: Any, path: Path) -> None:
    now = dt.datetime.now(dt.timezone.utc)
    if now < cert.not_valid_before_utc:
        raise SecurityError(f"certificate {path} is not valid before {cert.not_valid_before_utc.isoformat()}")
    if now > cert.not_valid_after_utc:
        renew = (f"`naza certs init {path.parent} --force` and every node certificate again" if path.name == CA_CERT
                 else f"`naza certs issue {path.parent} {path.stem} --role {role_of_name(path.stem)} --force`")
        raise SecurityError(f"certificate {path} expired on {cert.not_valid_after_utc.isoformat()}; renew it with "
                            f"{renew}")


@dataclass(frozen=True)
class SecurityConfig:
    """A node's TLS identity and the robot's access rules.

    Checked at construction, so a node fails before it opens anything: the CA, the certificate
    and the key exist, the key is not readable by others, the certificate's common name is
    ``name``, the CA signed it and it is valid now.

    Raises:
        SecurityError: any of those does not hold (the message names the file).
    """

    directory: Path
    """The certificate directory (``naza certs init``): ``ca.crt``, ``<name>.crt``, ``<name>.key``."""
    name: str
    """This node's certificate name (its common name; :mod:`comms.certs` says what it may do)."""
    n_legs: int
    """Legs of the robot (the access rules name every leg's keys)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "directory", Path(self.directory))
        if not isinstance(self.n_legs, int) or isinstance(self.n_legs, bool) or self.n_legs < 1:
            raise SecurityError(f"n_legs must be an integer >= 1, got {self.n_legs!r}")
        d = self.directory
        if not d.is_dir():
            raise SecurityError(f"--secure {d}: no such directory (create it with `naza certs init {d}`)")
        for path in (self.ca_path, self.cert_path, self.key_path):
            if not path.is_file():
                raise SecurityError(f"--secure {d}: {path.name} is missing (issue it with `naza certs issue {d} "
                                    f"{self.name} --role {role_of_name(self.name)}` on the machine that holds the "
                                    f"CA, and copy "
                                    f"{CA_CERT}, {self.name}.crt and {self.name}.key here)")
        try:
            check_key_mode(self.key_path)
            ca, cert = read_cert(self.ca_path), read_cert(self.cert_path)
        except CertError as exc:
            raise SecurityError(str(exc)) from None
        if common_name(cert) != self.name:
            raise SecurityError(f"{self.cert_path} is issued to {common_name(cert)!r}, not {self.name!r}")
        try:
            cert.verify_directly_issued_by(ca)
        except (ValueError, TypeError, InvalidSignature) as exc:
            raise SecurityError(f"{self.cert_path} is not signed by the CA {self.ca_path} "
                                f"({type(exc).__name__}{': ' + str(exc) if str(exc) else ''})") from None
        _check_valid_now(cert, self.cert_path)
        _check_valid_now(ca, self.ca_path)

    @property
    def ca_path(self) -> Path:
        """The robot's CA certificate."""
        return self.directory / CA_CERT

    @property
    def cert_path(self) -> Path:
        """This node's certificate."""
        return self.directory / f"{self.name}.crt"

    @property
    def key_path(self) -> Path:
        """This node's private key (mode 0600)."""
        return self.directory / f"{self.name}.key"

    def tls(self) -> dict[str, Any]:
        """Zenoh's ``transport/link/tls`` settings: this certificate on both sides of a link, mutual auth."""
        cert, key = str(self.cert_path.resolve()), str(self.key_path.resolve())
        return {"root_ca_certificate": str(self.ca_path.resolve()), "enable_mtls": True,
                "listen_certificate": cert, "listen_private_key": key,
                "connect_certificate": cert, "connect_private_key": key,
                "verify_name_on_connect": True, "close_link_on_expiration": True}

    def access_control(self, root: str) -> dict[str, Any]:
        """Zenoh's ``access_control`` settings of the robot whose keys live under ``root``."""
        return access_control(root, self.n_legs)

    def __repr__(self) -> str:  # paths only; no key material is ever read into this object
        return f"SecurityConfig(directory={str(self.directory)!r}, name={self.name!r}, n_legs={self.n_legs})"


def leg_names(n_legs: int) -> dict[int, list[str]]:
    """Per leg, every certificate name that may command it: ``leg<i>`` and each ``legs<a>-<b>`` with a <= i <= b."""
    names: dict[int, list[str]] = {i: [f"leg{i}"] for i in range(n_legs)}
    for a in range(n_legs):
        for b in range(a + 1, n_legs):
            for i in range(a, b + 1):
                names[i].append(f"legs{a}-{b}")
    return names


def access_control(root: str, n_legs: int) -> dict[str, Any]:
    """The access rules of a robot (see the module docstring), as Zenoh's ``access_control`` table.

    Args:
        root: the robot's key prefix, ``naza/<robot>``.
        n_legs: legs of the robot.
    """
    status = [f"{root}/body/state", f"{root}/gait/phase", f"{root}/leg/*/status", f"{root}/node/*/health"]
    presence = [f"{root}/node/*/info", f"{root}/alive/*"]
    per_leg = leg_names(n_legs)
    robot_names = sorted({"host", "plant", *(n for names in per_leg.values() for n in names)})

    def rule(rid: str, messages: Sequence[str], flows: Sequence[str], keys: Sequence[str]) -> dict[str, Any]:
        return {"id": rid, "messages": list(messages), "flows": list(flows), "permission": "allow",
                "key_exprs": list(keys)}

    def own(name: str) -> list[str]:
        return [f"{root}/node/{name}/health", f"{root}/node/{name}/info", f"{root}/alive/{name}"]

    own_messages = ["put", "reply", "declare_queryable", "liveliness_token"]
    rules = [
        rule("monitor-read", _READ_MESSAGES, ["ingress", "egress"], [*status, *presence]),
        rule("monitor-receive", ["put", "reply", "liveliness_token"], ["egress"], [*status, *presence]),
        rule("announce", ["declare_queryable", "liveliness_token"], ["egress"], [f"{root}/**"]),
        rule("robot-receive", ALL_MESSAGES, ["egress"], [f"{root}/**"]),
        rule("robot-read", _READ_MESSAGES, ["ingress"], [f"{root}/**"]),
        rule("host-publish", ["put"], ["ingress"], [f"{root}/leg/*/target", f"{root}/leg/*/ref", f"{root}/host/cmd",
                                                    f"{root}/legs/target", f"{root}/body/state",
                                                    f"{root}/gait/phase"]),
        rule("host-presence", own_messages, ["ingress"], own("host")),
        rule("plant-publish", ["put"], ["ingress"], [f"{root}/plant/state", f"{root}/leg/*/sensors",
                                                     f"{root}/group/*/sensors"]),
        rule("plant-presence", own_messages, ["ingress"], own("plant")),
    ]
    subjects: list[dict[str, Any]] = [
        {"id": "authenticated", "link_protocols": ["tls"]},
        {"id": "robot", "cert_common_names": robot_names},
        {"id": "host", "cert_common_names": ["host"]},
        {"id": "plant", "cert_common_names": ["plant"]},
    ]
    policies: list[dict[str, Any]] = [
        {"id": "monitors", "rules": ["monitor-read", "monitor-receive", "announce"], "subjects": ["authenticated"]},
        {"id": "robot", "rules": ["robot-receive", "robot-read"], "subjects": ["robot"]},
        {"id": "host", "rules": ["host-publish", "host-presence"], "subjects": ["host"]},
        {"id": "plant", "rules": ["plant-publish", "plant-presence"], "subjects": ["plant"]},
    ]
    for i, names in per_leg.items():
        rules.append(rule(f"leg{i}-publish", ["put"], ["ingress"], [f"{root}/leg/{i}/cmd", f"{root}/leg/{i}/status"]))
        rules.append(rule(f"leg{i}-presence", own_messages, ["ingress"], own(f"leg{i}")))
        subjects.append({"id": f"leg{i}", "cert_common_names": names})
        policies.append({"id": f"leg{i}", "rules": [f"leg{i}-publish", f"leg{i}-presence"], "subjects": [f"leg{i}"]})
    for a in range(n_legs):       # a leg process's commands of its group in one message (comms.leg_group)
        for b in range(a, n_legs):
            name = f"leg{a}" if a == b else f"legs{a}-{b}"
            gid = f"group{a}-{b}"
            rules.append(rule(f"{gid}-publish", ["put"], ["ingress"], [f"{root}/group/{a}-{b}/cmd"]))
            subjects.append({"id": gid, "cert_common_names": [name]})
            policies.append({"id": gid, "rules": [f"{gid}-publish"], "subjects": [gid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


# --------------------------------------------------------------------------------------
# which certificate a command presents
def default_cert_name(directory: str | Path, role: str, legs: Sequence[int] = ()) -> str:
    """The certificate a command presents when ``--cert`` is not given.

    ``plant`` and ``host`` present the certificate of that name, a leg process ``leg<i>`` or
    ``legs<a>-<b>`` for its legs, and a read-only client (``monitor``) the one monitor
    certificate of the directory.

    Raises:
        SecurityError: legs that are not one consecutive run, or not exactly one monitor
            certificate in the directory.
    """
    if role in ("plant", "host"):
        return role
    if role == "leg":
        try:
            return leg_cert_name(legs)
        except CertError as exc:
            raise SecurityError(f"{exc}; with --secure a leg process serves one run of legs") from None
    d = Path(directory)
    found = sorted(p.stem for p in d.glob("*.crt")
                   if p.name != CA_CERT and p.with_suffix(".key").is_file()
                   and p.stem not in ("host", "plant") and legs_of_name(p.stem) is None)
    if len(found) != 1:
        what = "no monitor certificate" if not found else f"several monitor certificates ({', '.join(found)})"
        raise SecurityError(f"--secure {d}: {what} with its key; pass --cert NAME (issue one with "
                            f"`naza certs issue {d} NAME --role monitor`)")
    return found[0]


def default_n_legs() -> int:
    """Legs of the default robot model (for read-only clients, which load no scenario)."""
    from robot.config import RobotConfig

    return RobotConfig().n_legs


__all__ = ["ALL_MESSAGES", "SecurityConfig", "SecurityError", "access_control", "default_cert_name",
           "default_n_legs", "endpoint_host", "insecure_listen_warnings", "is_loopback_endpoint", "leg_names"]
