"""SessionConfig -> zenoh.Config, endpoint checks, and two sessions talking over loopback."""

from __future__ import annotations

import json
import threading

import pytest

from comms.session import (
    DEFAULT_LISTEN,
    EPHEMERAL_LISTEN,
    EndpointError,
    SessionConfig,
    SessionConfigError,
    SessionError,
    free_tcp_endpoint,
    open_session,
    validate_endpoint,
)


def _get(conf: SessionConfig, key: str) -> object:
    return json.loads(conf.to_zenoh().get_json(key))


def test_defaults_stay_on_loopback() -> None:
    c = SessionConfig()
    assert c.mode == "peer" and c.listen_endpoints == (DEFAULT_LISTEN,) == ("tcp/127.0.0.1:7447",)
    assert _get(c, "mode") == "peer"
    assert _get(c, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(c, "scouting/multicast/enabled") is False
    joining = SessionConfig.connecting_to("tcp/127.0.0.1:9000", robot="r2")
    assert joining.listen_endpoints == (EPHEMERAL_LISTEN,) and joining.keys.root == "naza/r2"
    assert _get(joining, "connect/endpoints") == ["tcp/127.0.0.1:9000"]
    client = SessionConfig(mode="client", connect=["tcp/127.0.0.1:9000"])
    assert client.listen_endpoints == () and client.connect == ("tcp/127.0.0.1:9000",)
    assert _get(client, "listen/endpoints") == []
    assert _get(SessionConfig(lease_ms=500), "transport/link/tx/lease") == 500


@pytest.mark.parametrize(
    ("endpoint", "match"),
    [
        ("127.0.0.1:7447", r"listen endpoint '127.0.0.1:7447' must start with one of tcp/, udp/"),
        ("http/127.0.0.1:80", "must start with one of tcp/"),
        ("tcp/", "has no address after tcp/"),
        ("tcp/localhost", "address 'localhost' must be <host>:<port>"),
        ("tcp/127.0.0.1:99999", "port 99999 outside 0..65535"),
    ],
)
def test_bad_listen_endpoints(endpoint: str, match: str) -> None:
    with pytest.raises(EndpointError, match=match):
        SessionConfig(listen=(endpoint,))


def test_endpoint_forms() -> None:
    assert validate_endpoint("udp/[::1]:7447") == "udp/[::1]:7447"
    assert validate_endpoint("tcp/127.0.0.1:0") == "tcp/127.0.0.1:0"
    assert validate_endpoint("unixsock-stream//tmp/naza.sock")
    assert validate_endpoint("tcp/127.0.0.1:7447#iface=lo", "connect")
    with pytest.raises(EndpointError, match="connect endpoint 'tcp/127.0.0.1:0': port 0 outside 1..65535"):
        SessionConfig(connect=("tcp/127.0.0.1:0",))


def test_inconsistent_configs() -> None:
    with pytest.raises(SessionConfigError, match="mode must be one of peer, client, router, got 'server'"):
        SessionConfig(mode="server")
    with pytest.raises(SessionConfigError, match="a client does not listen"):
        SessionConfig(mode="client", listen=("tcp/127.0.0.1:1",), connect=("tcp/127.0.0.1:2",))
    with pytest.raises(SessionConfigError, match="a client needs a connect endpoint"):
        SessionConfig(mode="client")
    with pytest.raises(SessionConfigError, match="got the string 'tcp/127.0.0.1:1'"):
        SessionConfig(connect="tcp/127.0.0.1:1")  # type: ignore[arg-type]
    with pytest.raises(SessionConfigError, match="lease_ms must be an integer >= 100"):
        SessionConfig(lease_ms=10)
    with pytest.raises(ValueError, match="robot name 'a b' contains whitespace"):
        SessionConfig(robot="a b")


def test_free_endpoint_and_pub_sub() -> None:
    ep = free_tcp_endpoint()
    assert ep.startswith("tcp/127.0.0.1:") and int(ep.rsplit(":", 1)[1]) > 0
    got = threading.Event()
    box: list[bytes] = []
    with open_session(SessionConfig.listening_on(ep, robot="t")) as hub, \
            open_session(SessionConfig.connecting_to(ep, robot="t")) as peer:

        def on_sample(sample: object) -> None:
            box.append(sample.payload.to_bytes())  # type: ignore[attr-defined]
            got.set()

        sub = hub.declare_subscriber("naza/t/probe", on_sample)
        pub = peer.declare_publisher("naza/t/probe")
        # the subscription reaches the peer asynchronously: wait for the match, then put; zenoh 1.10
        # may still drop the first puts on a link that just opened, so put until one arrives
        matched = threading.Event()
        listener = pub.declare_matching_listener(lambda status: matched.set() if status.matching else None)
        assert pub.matching_status or matched.wait(5.0)
        for _ in range(100):
            pub.put(b"hello")
            if got.wait(0.05):
                break
        assert got.is_set() and set(box) == {b"hello"}
        listener.undeclare()
        sub.undeclare()
    with pytest.raises(SessionError, match="address|in use|bind|Can not create"):
        with open_session(SessionConfig.listening_on(ep)) as a, open_session(SessionConfig.listening_on(ep)):
            del a
