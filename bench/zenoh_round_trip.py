"""Benchmark: the floor under the distributed lockstep, a bare loopback Zenoh round trip between two processes.

``python bench/distributed.py --round-trip N`` prints it beside the lockstep's figures; on its own::

    python bench/zenoh_round_trip.py [N]

prints the median, p90 and p99 of N round trips (default 2000) of a 900-byte payload (us).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np


def round_trip(n: int, size: int = 900) -> dict[str, Any]:
    """``n`` round trips of a ``size``-byte payload to an echo process and back (us).

    Both ends as the lockstep's: lockstep publishers (express, real-time, blocking), direct
    callbacks; this process's waiting thread is woken by its callback through a condition, as the
    plant's is. The echo process is stopped by its own handle.
    """
    from comms.session import SessionConfig, free_tcp_endpoint, open_session
    from comms.wire import direct, lockstep_publisher

    ep = free_tcp_endpoint()
    cond = threading.Condition()
    got = [0]

    def on_pong(sample: Any) -> None:
        with cond:
            got[0] += 1
            cond.notify()

    with open_session(SessionConfig.listening_on(ep, robot="rtt")) as session:
        pub = lockstep_publisher(session, "rtt/ping")
        sub = session.declare_subscriber("rtt/pong", direct(on_pong))
        echo = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), ep],
                                stdout=subprocess.DEVNULL)
        try:
            end = time.monotonic() + 60.0
            while not pub.matching_status.matching and time.monotonic() < end:
                time.sleep(0.01)
            payload = b"x" * size
            for _ in range(50):     # the links' first messages, not counted
                _ping(pub, payload, cond, got)
            times = np.array([_ping(pub, payload, cond, got) for _ in range(n)]) * 1e6
        finally:
            echo.kill()
            echo.wait()
            sub.undeclare()
    return {"n": n, "size_bytes": size, "median_us": float(np.median(times)),
            "p90_us": float(np.percentile(times, 90)), "p99_us": float(np.percentile(times, 99))}


def _ping(pub: Any, payload: bytes, cond: threading.Condition, got: list[int]) -> float:
    t0 = time.perf_counter()
    with cond:
        want = got[0] + 1
        pub.put(payload)
        if not cond.wait_for(lambda: got[0] >= want, 5.0):
            raise RuntimeError("round trip: no answer within 5 s")
    return time.perf_counter() - t0


def _echo(endpoint: str) -> None:
    """The other end of :func:`round_trip`: put every ping back (until killed)."""
    from comms.session import SessionConfig, open_session
    from comms.wire import direct, lockstep_publisher

    with open_session(SessionConfig.connecting_to(endpoint, robot="rtt")) as session:
        pub = lockstep_publisher(session, "rtt/pong")
        session.declare_subscriber("rtt/ping", direct(lambda sample: pub.put(sample.payload.to_bytes())))
        threading.Event().wait()


def main(argv: list[str] | None = None) -> int:
    """Print N round trips (argv: [N]), or serve as the echo process (argv: [ENDPOINT])."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) == 1 and args[0].startswith("tcp/"):
        _echo(args[0])   # the echo process of round_trip()
        return 0
    n = int(args[0]) if args else 2000
    print(json.dumps(round_trip(n), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
