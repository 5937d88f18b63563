"""TLS with mutual authentication and role-based access control (comms/certs.py, comms/security.py).

Every session is real Zenoh on loopback: free ``tls/127.0.0.1`` ports, multicast scouting off,
closed by its ``with`` block. Certificates are made once per module in a temporary directory.

How a denied message is observed: Zenoh's access control drops it without telling the sender,
so a test sends it, then asks the receiver a question on the same link (a query to its info
queryable, which a monitor may ask). Zenoh hands a link's messages to the callbacks in order, so
once the reply is back the denied sample would have reached the subscriber if it had passed; a
message the rules allow, sent the same way, does arrive (the contrast that makes each check able
to fail).
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import stat
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from comms import certs
from comms.cli import load_session_file, session_config
from comms.keys import Keys
from comms.security import (
    SecurityConfig,
    SecurityError,
    access_control,
    default_cert_name,
    insecure_listen_warnings,
    is_loopback_endpoint,
    leg_names,
)
from comms.session import (
    SessionConfig,
    SessionConfigError,
    SessionError,
    free_tcp_endpoint,
    open_session,
    with_protocol,
)

N_LEGS = 6                      # the default robot's legs; the rules name each leg's keys
NODE_CERTS = [("plant", "plant"), ("host", "host"), *((f"leg{i}", "leg") for i in range(N_LEGS)),
              ("legs0-2", "leg"), ("ops", "monitor")]
WAIT_S = 10.0                   # deadline of every wait for a link or a message (a loaded 2-core machine)


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The robot's CA with its node certificates, an expired monitor, and another robot's CA."""
    robot = tmp_path_factory.mktemp("pki") / "robot"
    certs.init_ca(robot)
    for name, role in NODE_CERTS:
        certs.issue(robot, name, role)
    past = dt.datetime.now(dt.timezone.utc) - dt.timedelta(days=3)
    certs.issue(robot, "old", "monitor", days=1, not_before=past)            # expired two days ago
    other = tmp_path_factory.mktemp("pki") / "other"
    certs.init_ca(other)
    certs.issue(other, "plant", "plant")
    certs.issue(other, "ops", "monitor")
    return {"robot": robot, "other": other}


def tls_endpoint() -> str:
    return with_protocol(free_tcp_endpoint(), "tls")


def secured(pki_dir: Path, name: str) -> SecurityConfig:
    return SecurityConfig(pki_dir, name, N_LEGS)


def raw_client(endpoint: str, ca: Path | None, cert: Path | None, key: Path | None) -> zenoh.Config:
    """A Zenoh client config with these TLS files, bypassing SecurityConfig's own checks (an attacker's)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    tls: dict[str, object] = {"enable_mtls": cert is not None}
    if ca is not None:
        tls["root_ca_certificate"] = str(ca)
    if cert is not None:
        tls.update(connect_certificate=str(cert), connect_private_key=str(key))
    conf.insert_json5("transport/link/tls", json.dumps(tls))
    return conf


# --------------------------------------------------------------------------------------
# certificates
def test_certs_are_written_with_key_modes_roles_and_names(pki: dict[str, Path]) -> None:
    d = pki["robot"]
    assert stat.S_IMODE(d.stat().st_mode) == certs.DIR_MODE
    for key in d.glob("*.key"):
        assert stat.S_IMODE(key.stat().st_mode) == certs.KEY_MODE, key
    rows = {r["name"]: r for r in certs.describe(d)}
    assert rows["plant"]["role"] == "plant" and rows["legs0-2"]["role"] == "leg" and rows["ops"]["role"] == "monitor"
    assert {"127.0.0.1", "localhost"} <= set(rows["leg3"]["sans"])
    assert certs.legs_of_name("legs0-2") == (0, 1, 2) and certs.leg_cert_name([3, 4]) == "legs3-4"


@pytest.mark.parametrize(("name", "role", "match"), [
    ("ops", "host", "a host certificate must be named 'host'"),
    ("host", "leg", "a leg certificate must be named leg<i> or legs<a>-<b>"),
    ("legs3-1", "leg", "a leg certificate must be named"),
    ("leg2", "monitor", "a monitor certificate may not be named 'leg2'"),
    ("a/b", "monitor", "contains '/'"),
    ("ops", "admin", "role must be one of host, leg, plant, monitor"),
])
def test_a_name_that_does_not_fit_its_role_is_refused(tmp_path: Path, name: str, role: str, match: str) -> None:
    certs.init_ca(tmp_path)
    with pytest.raises(certs.CertError, match=match):
        certs.issue(tmp_path, name, role)
    assert not list(tmp_path.glob(f"{name}*"))


def test_the_ca_is_not_replaced_and_issuing_needs_one(tmp_path: Path) -> None:
    with pytest.raises(certs.CertError, match="holds no CA"):
        certs.issue(tmp_path, "plant", "plant")
    certs.init_ca(tmp_path)
    with pytest.raises(certs.CertError, match="already holds a CA"):
        certs.init_ca(tmp_path)
    certs.issue(tmp_path, "plant", "plant", hosts=["robot-a.local", "10.0.0.5"])
    with pytest.raises(certs.CertError, match="already holds a certificate for 'plant'"):
        certs.issue(tmp_path, "plant", "plant")
    with pytest.raises(certs.CertError, match="neither an IP address nor a DNS name"):
        certs.issue(tmp_path, "ops", "monitor", hosts=["bad name"])
    assert {"robot-a.local", "10.0.0.5"} <= set(certs.describe(tmp_path)[1]["sans"])


def test_the_certs_command_prints_no_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from naza.cli import main

    d = tmp_path / "pki"
    assert main(["certs", "init", str(d)]) == 0
    assert main(["certs", "issue", str(d), "host", "--role", "host", "--host", "robot-b"]) == 0
    assert main(["certs", "show", str(d)]) == 0
    assert main(["certs", "issue", str(d), "host", "--role", "leg"]) == 2
    out = capsys.readouterr()
    assert "a leg certificate must be named" in out.err and "Traceback" not in out.err
    keys = [p.read_text() for p in d.glob("*.key")]
    assert len(keys) == 2 and all("PRIVATE KEY" in k for k in keys)
    body = "".join(k.splitlines()[1] for k in keys)   # a line of each key's base64
    assert "PRIVATE KEY" not in out.out + out.err and body[:40] not in out.out + out.err
    assert "robot-b" in out.out and "0600" in out.out


# --------------------------------------------------------------------------------------
# the node's own checks before it opens anything
def test_security_config_refuses_what_zenoh_would_refuse_later(pki: dict[str, Path], tmp_path: Path) -> None:
    d = pki["robot"]
    with pytest.raises(SecurityError, match="nobody.crt is missing"):
        secured(d, "nobody")
    with pytest.raises(SecurityError, match="expired on"):
        secured(d, "old")
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "ca.crt").write_bytes((d / "ca.crt").read_bytes())
    for suffix in (".crt", ".key"):
        (mixed / f"ops{suffix}").write_bytes((pki["other"] / f"ops{suffix}").read_bytes())
    os.chmod(mixed / "ops.key", 0o600)
    with pytest.raises(SecurityError, match="is not signed by the CA"):
        secured(mixed, "ops")
    os.chmod(mixed / "ops.key", 0o644)
    with pytest.raises(SecurityError, match="has mode 0644: group or others can read it"):
        secured(mixed, "ops")


def test_endpoints_of_a_secured_session_are_tls_and_tls_needs_a_certificate(pki: dict[str, Path]) -> None:
    sec = secured(pki["robot"], "plant")
    assert SessionConfig(security=sec).listen_endpoints == ("tls/127.0.0.1:7447",)
    assert SessionConfig(connect=("tls/127.0.0.1:7447",), security=sec).listen_endpoints == ("tls/127.0.0.1:0",)
    with pytest.raises(SessionConfigError, match=r"'tcp/127.0.0.1:7447' is not tls/.*tls/127.0.0.1:7447"):
        SessionConfig(listen=("tcp/127.0.0.1:7447",), security=sec)
    with pytest.raises(SessionConfigError, match="'tls/127.0.0.1:7447' needs a certificate: pass --secure DIR"):
        SessionConfig(connect=("tls/127.0.0.1:7447",))


def test_default_certificates_by_role(pki: dict[str, Path], tmp_path: Path) -> None:
    d = pki["robot"]
    assert default_cert_name(d, "plant") == "plant" and default_cert_name(d, "leg", (0, 1, 2)) == "legs0-2"
    with pytest.raises(SecurityError, match="several monitor certificates \\(old, ops\\)"):
        default_cert_name(d, "monitor")
    with pytest.raises(SecurityError, match="one run of consecutive legs"):
        default_cert_name(d, "leg", (0, 2))
    certs.init_ca(tmp_path)
    certs.issue(tmp_path, "ops", "monitor")
    assert default_cert_name(tmp_path, "monitor") == "ops"


def test_the_rules_name_every_leg_and_only_its_own_processes() -> None:
    names = leg_names(N_LEGS)
    assert names[0][0] == "leg0" and "legs0-5" in names[3] and "legs4-5" not in names[3]
    acl = access_control("naza/r", N_LEGS)
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["leg2-publish"]["key_exprs"] == ["naza/r/leg/2/cmd", "naza/r/leg/2/status"]
    assert acl["default_permission"] == "deny"
    assert {s["id"] for s in acl["subjects"]} >= {"authenticated", "robot", "host", "plant", "leg5"}
    monitor = {m for r in acl["policies"] if r["id"] == "monitors" for rid in r["rules"]
               for m in rules[rid]["messages"]}
    assert "put" in monitor   # egress only: what the nodes send a monitor
    assert all("ingress" not in rules[rid]["flows"] or "put" not in rules[rid]["messages"]
               for p in acl["policies"] if p["id"] == "monitors" for rid in p["rules"])
    # a leg process's group command: only the certificate of exactly that group may put it
    assert rules["group3-5-publish"]["key_exprs"] == ["naza/r/group/3-5/cmd"]
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["group3-5"]["cert_common_names"] == ["legs3-5"]
    assert subjects["group2-2"]["cert_common_names"] == ["leg2"]
    assert "naza/r/legs/target" in rules["host-publish"]["key_exprs"]
    assert "naza/r/group/*/sensors" in rules["plant-publish"]["key_exprs"]


# --------------------------------------------------------------------------------------
# who may connect
@pytest.fixture
def secured_plant(pki: dict[str, Path]) -> Iterator[tuple[str, zenoh.Session]]:
    ep = tls_endpoint()
    with open_session(SessionConfig.listening_on(ep, security=secured(pki["robot"], "plant"))) as session:
        yield ep, session


def test_a_peer_with_a_robot_certificate_connects(pki: dict[str, Path], secured_plant: tuple) -> None:
    ep, plant = secured_plant
    with zenoh.open(raw_client(ep, pki["robot"] / "ca.crt", pki["robot"] / "ops.crt", pki["robot"] / "ops.key")) as s:
        assert list(s.info.peers_zid()) == [plant.info.zid()]


@pytest.mark.parametrize("who", ["no certificate", "no certificate, no CA", "another CA's certificate",
                                 "another CA's certificate and CA", "expired certificate", "plain tcp"])
def test_a_client_without_a_valid_certificate_cannot_connect(pki: dict[str, Path], secured_plant: tuple,
                                                             who: str) -> None:
    ep, plant = secured_plant
    r, o = pki["robot"], pki["other"]
    if who == "plain tcp":
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([with_protocol(ep, "tcp")]))
        conf.insert_json5("scouting/multicast/enabled", "false")
    else:
        conf = {"no certificate": raw_client(ep, r / "ca.crt", None, None),
                "no certificate, no CA": raw_client(ep, None, None, None),
                "another CA's certificate": raw_client(ep, r / "ca.crt", o / "ops.crt", o / "ops.key"),
                "another CA's certificate and CA": raw_client(ep, o / "ca.crt", o / "ops.crt", o / "ops.key"),
                "expired certificate": raw_client(ep, r / "ca.crt", r / "old.crt", r / "old.key")}[who]
    with pytest.raises(zenoh.ZError, match="Unable to connect"):   # a client gives up when its link is refused
        zenoh.open(conf).close()


def test_a_node_refuses_a_peer_whose_certificate_another_ca_signed(pki: dict[str, Path]) -> None:
    """The other direction: a genuine node connecting to an impostor plant (another CA's certificate).

    A client fails at once; a peer would keep retrying (Zenoh's peers do not exit on a failed
    connect) and never link.
    """
    ep = tls_endpoint()
    impostor = SessionConfig.listening_on(ep, security=secured(pki["other"], "plant"))
    with open_session(impostor):
        with pytest.raises(SessionError, match="the peer may have refused this certificate"):
            open_session(SessionConfig.connecting_to(ep, mode="client", security=secured(pki["robot"], "ops"))).close()


# --------------------------------------------------------------------------------------
# what each role may publish
class Inbox:
    """Samples a session receives on some keys, with a wait for a count."""

    def __init__(self, session: zenoh.Session, keys: list[str]) -> None:
        self.got: list[tuple[str, bytes]] = []
        self._cond = threading.Condition()
        self._subs = [session.declare_subscriber(k, self._on) for k in keys]

    def _on(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.got.append((str(sample.key_expr), sample.payload.to_bytes()))
            self._cond.notify_all()

    def wait(self, n: int, timeout_s: float = WAIT_S) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: len(self.got) >= n, timeout_s)


def _round_trip(session: zenoh.Session, keys: Keys, node: str) -> None:
    """A query to ``node``'s info and its reply: every earlier message of this link has been delivered."""
    replies = list(session.get(keys.node_info(node), timeout=WAIT_S))
    assert [r.ok.payload.to_bytes() for r in replies if r.ok is not None] == [b"{}"], f"{node} did not answer"


def _matched(pub: zenoh.Publisher, timeout_s: float = WAIT_S) -> bool:
    """Wait until ``pub`` has a matching subscriber (the subscriber's declaration got through)."""
    ev = threading.Event()
    listener = pub.declare_matching_listener(lambda status: ev.set() if status.matching else None)
    try:
        return pub.matching_status.matching or ev.wait(timeout_s)
    finally:
        listener.undeclare()


def test_only_each_role_publishes_its_keys(pki: dict[str, Path]) -> None:
    """A monitor publishes no command, target or state; leg 1 cannot command leg 0; the owners can."""
    d, keys = pki["robot"], Keys("acl")
    ep = tls_endpoint()
    watched = [keys.leg_cmd(0), keys.leg_target(0), keys.plant_state, keys.host_cmd, keys.body_state,
               keys.leg_sensors(0)]
    with open_session(SessionConfig.listening_on(ep, robot="acl", security=secured(d, "plant"))) as plant:
        inbox = Inbox(plant, watched)
        info = plant.declare_queryable(keys.node_info("plant"), lambda q: q.reply(q.key_expr, b"{}"))
        peers = {n: open_session(SessionConfig.connecting_to(ep, robot="acl", security=secured(d, n)))
                 for n in ("host", "ops", "leg0", "leg1")}
        try:
            ops_pubs = {k: peers["ops"].declare_publisher(k) for k in watched}
            sent = [(peers["leg1"].declare_publisher(keys.leg_cmd(0)), b"from leg1"),
                    (peers["leg1"].declare_publisher(keys.plant_state), b"from leg1"),
                    (peers["host"].declare_publisher(keys.leg_target(0)), b"from host"),
                    (peers["leg0"].declare_publisher(keys.leg_cmd(0)), b"from leg0")]
            # a robot node learns of the plant's subscribers, so leg 1's samples are sent and the plant's
            # rules drop them on arrival (ingress)
            assert all(_matched(pub) for pub, _ in sent)
            for pub in ops_pubs.values():
                pub.put(b"from ops")
            for pub, payload in sent:
                pub.put(payload)
            for name in ("ops", "leg1", "host", "leg0"):
                _round_trip(peers[name], keys, "plant")
            assert inbox.wait(2)
            assert sorted(inbox.got) == [(keys.leg_cmd(0), b"from leg0"), (keys.leg_target(0), b"from host")]
            # the nodes never announce their command subscribers to a monitor: its publishers have no match
            # (body/state is a status key: a monitor may see who subscribes to it, not publish on it)
            assert [k for k, p in ops_pubs.items() if p.matching_status.matching] == [keys.body_state]
        finally:
            info.undeclare()
            for s in peers.values():
                s.close()


def test_a_monitor_reads_status_and_health_but_not_commands_or_sensors(pki: dict[str, Path]) -> None:
    d, keys = pki["robot"], Keys("ro")
    ep = tls_endpoint()
    with open_session(SessionConfig.listening_on(ep, robot="ro", security=secured(d, "plant"))) as plant, \
            open_session(SessionConfig.connecting_to(ep, robot="ro", security=secured(d, "ops"))) as ops:
        info = plant.declare_queryable(keys.node_info("plant"), lambda q: q.reply(q.key_expr, b"{}"))
        inbox = Inbox(ops, [keys.leg_sensors(0), keys.plant_state, keys.node_health("plant")])
        pubs = {k: plant.declare_publisher(k) for k in (keys.leg_sensors(0), keys.plant_state,
                                                         keys.node_health("plant"))}
        assert _matched(pubs[keys.node_health("plant")])     # the monitor's subscription to health got through
        for key, pub in pubs.items():
            pub.put(key.encode())
        _round_trip(ops, keys, "plant")
        assert inbox.wait(1)
        assert inbox.got == [(keys.node_health("plant"), keys.node_health("plant").encode())]
        # its subscriptions to sensors and state never reached the plant
        assert not pubs[keys.leg_sensors(0)].matching_status.matching
        assert not pubs[keys.plant_state].matching_status.matching
        info.undeclare()


# --------------------------------------------------------------------------------------
# the warning for a plain listener other machines can reach
@pytest.mark.parametrize(("endpoint", "loopback"), [
    ("tcp/127.0.0.1:7447", True), ("tcp/127.0.0.2:7447", True), ("tcp/localhost:7447", True),
    ("tcp/[::1]:7447", True), ("tcp/0.0.0.0:7447", False), ("tcp/[::]:7447", False),
    ("tcp/192.168.1.20:0", False), ("udp/10.0.0.5:7447", False), ("tcp/robot-a.local:7447", False),
])
def test_loopback_endpoints(endpoint: str, loopback: bool) -> None:
    assert is_loopback_endpoint(endpoint) is loopback
    assert bool(insecure_listen_warnings([endpoint])) is not loopback


def test_a_plain_non_loopback_listener_warns_unless_secure_or_insecure(pki: dict[str, Path],
                                                                        caplog: pytest.LogCaptureFixture) -> None:
    plain = SessionConfig(listen=("tcp/0.0.0.0:7447",))
    (text,) = plain.listen_warnings()
    assert "tcp/0.0.0.0:7447 without --secure" in text and "--insecure" in text
    assert SessionConfig(listen=("tcp/0.0.0.0:7447",), insecure=True).listen_warnings() == []
    assert SessionConfig(listen=("tls/0.0.0.0:7447",), security=secured(pki["robot"], "plant")).listen_warnings() == []
    assert SessionConfig(listen=("tcp/127.0.0.1:7447",)).listen_warnings() == []
    # open_session logs it before it binds: an address of TEST-NET-1 (RFC 5737) binds nowhere
    with caplog.at_level(logging.WARNING, logger="comms.session"), pytest.raises(SessionError):
        open_session(SessionConfig(listen=("tcp/192.0.2.1:0",))).close()
    assert any("listening on tcp/192.0.2.1:0 without --secure" in r.getMessage() for r in caplog.records)


def test_the_node_commands_warn_and_insecure_silences(caplog: pytest.LogCaptureFixture,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """``naza node list --listen`` on an address that binds nowhere: the warning, then the bind error.

    The warning is a log record of ``comms.session`` (WARNING): with no logging configured, as
    in the ``naza`` command, Python's last-resort handler prints it on stderr.
    """
    from naza.cli import main

    args = ["node", "list", "--listen", "tcp/192.0.2.1:0", "--connect", free_tcp_endpoint(), "--timeout", "0.1"]
    for extra, warned in (([], True), (["--insecure"], False)):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="comms.session"):
            assert main([*args, *extra]) == 2
        assert "cannot open a zenoh" in capsys.readouterr().err
        text = " ".join(r.getMessage() for r in caplog.records)
        assert ("listening on tcp/192.0.2.1:0 without --secure" in text) is warned, text


# --------------------------------------------------------------------------------------
# the command line and the session file
def test_session_flags_and_file(pki: dict[str, Path], tmp_path: Path) -> None:
    from naza.cli import build_parser

    d = pki["robot"]
    conf = session_config(build_parser().parse_args(["node", "host", "--secure", str(d)]), "host")
    assert conf.secure and conf.security.name == "host" and conf.connect == ("tls/127.0.0.1:7447",)
    file = tmp_path / "robot.toml"
    file.write_text(f'[session]\nsecure = "{d}"\ncert = "ops"\nconnect = ["tls/127.0.0.1:7999"]\nrobot = "r2"\n')
    conf = session_config(build_parser().parse_args(["status", "--session", str(file)]), "monitor")
    assert conf.security.name == "ops" and conf.connect == ("tls/127.0.0.1:7999",) and conf.robot == "r2"
    conf = session_config(build_parser().parse_args(["status", "--session", str(file), "--robot", "r3"]), "monitor")
    assert conf.robot == "r3"                                        # the flag wins
    file.write_text('[session]\nsecur = "x"\n')
    with pytest.raises(ValueError, match="unknown key\\(s\\) secur in \\[session\\]"):
        load_session_file(str(file))
    file.write_text('[session]\nlisten = "tcp/127.0.0.1:0"\n')
    with pytest.raises(ValueError, match="listen must be a list of endpoint strings"):
        load_session_file(str(file))
    with pytest.raises(ValueError, match="--cert ops needs --secure DIR"):
        session_config(build_parser().parse_args(["status", "--cert", "ops"]), "monitor")


def test_a_node_is_reached_only_at_the_names_its_certificate_carries(tmp_path: Path) -> None:
    """``--host`` matters: a plant listening on 127.0.0.2 (loopback) is refused there until its
    certificate names 127.0.0.2, as a machine's address must be named for the others to reach it.
    """
    certs.init_ca(tmp_path)
    certs.issue(tmp_path, "plant", "plant")                       # 127.0.0.1 and localhost only
    certs.issue(tmp_path, "ops", "monitor")
    ep = "tls/127.0.0.2:" + free_tcp_endpoint("127.0.0.2").rsplit(":", 1)[1]
    client = SessionConfig.connecting_to(ep, mode="client", security=secured(tmp_path, "ops"))
    with open_session(SessionConfig.listening_on(ep, security=secured(tmp_path, "plant"))):
        with pytest.raises(SessionError, match="Unable to connect"):
            open_session(client).close()
    certs.issue(tmp_path, "plant", "plant", hosts=["127.0.0.2"], overwrite=True)
    with open_session(SessionConfig.listening_on(ep, security=secured(tmp_path, "plant"))) as plant:
        with open_session(client) as s:
            assert list(s.info.peers_zid()) == [plant.info.zid()]


def test_a_link_closes_when_the_peer_certificate_expires(tmp_path: Path) -> None:
    """``close_link_on_expiration``: a host whose certificate lasts 4 s is dropped when it expires."""
    certs.init_ca(tmp_path)
    certs.issue(tmp_path, "plant", "plant")
    issued = dt.datetime.now(dt.timezone.utc)
    certs.issue(tmp_path, "host", "host", days=4 / 86400, not_before=issued)
    ep = tls_endpoint()
    with open_session(SessionConfig.listening_on(ep, security=secured(tmp_path, "plant"))) as plant, \
            open_session(SessionConfig.connecting_to(ep, security=secured(tmp_path, "host"))) as host:
        linked = threading.Event()
        while not linked.wait(0.05):                       # linked before the certificate expires
            if list(plant.info.peers_zid()) == [host.info.zid()]:
                linked.set()
            assert dt.datetime.now(dt.timezone.utc) < issued + dt.timedelta(seconds=4), "never linked"
        gone = threading.Event()
        end = issued + dt.timedelta(seconds=4 + WAIT_S)
        while not gone.wait(0.05) and dt.datetime.now(dt.timezone.utc) < end:
            if not list(plant.info.peers_zid()):
                gone.set()
        closed_at = dt.datetime.now(dt.timezone.utc)
    assert gone.is_set(), "the link outlived the certificate"
    # not before the expiry (one second of slack: validity is stored to the second)
    assert closed_at >= issued + dt.timedelta(seconds=3)
