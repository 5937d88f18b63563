"""Benchmark: the distributed robot runtime on this machine (loopback, scouting off).

One command, one table:

* the default scenario (no payload, stand 0.2 s, tripod walk) in process (``RobotRun.step``) and
  distributed (a plant, a host and leg processes, ``comms.distributed.run_distributed``):
  real-time factor of each, the barrier latency per tick (sending the readings to having every
  command: median, p99), lockstep misses (commands later than the barrier's deadline with
  ``--timing realtime``, or its watchdog in the default deterministic timing) per minute of
  wall time, the maximum difference between the two trajectories (body pose and twist, feet,
  thrusts, contacts);
* with ``--soak-s S``: the status topics (body state, gait phase, six leg status) published at
  ``--rate`` Hz of wall time for S seconds by one session and received by another: delivered
  rate per topic against the configured rate, and messages lost (gaps in the sequence that
  each message's ``t_s`` carries). ``--soak-s 300`` is the 5-minute soak.

    python bench/distributed.py [--seconds 1.0] [--legs-per-process 1] [--timing deterministic|realtime]
                                [--deadline 0.5] [--soak-s 10] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from typing import Any


def bench_run(seconds: float, legs_per_process: int, progress: bool, timing: str = "deterministic",
              deadline_s: float = 0.5) -> dict[str, Any]:
    """In-process and distributed runs of the default scenario; their figures (``timing``: the plant's barrier)."""
    from comms.distributed import default_spec, run_distributed
    from naza.wiring import run_reference
    from robot.trace import trace_difference

    spec = default_spec(duration_s=seconds)
    ref, ref_wall = run_reference(spec, progress=progress)
    res = run_distributed(spec, legs_per_process=legs_per_process, timing=timing, deadline_s=deadline_s,
                          progress=progress)
    diff = trace_difference(ref, res.trace)
    st = res.stats
    misses = int(sum(st["misses"])) + int(st["host_misses"])
    return {
        "sim_s": st["sim_s"], "ticks": st["ticks"], "legs_per_process": legs_per_process, "timing": timing,
        "tick_wait_s": st["tick_wait_s"],
        "processes": 2 + math.ceil(spec.robot.n_legs / legs_per_process),
        "rtf_in_process": st["sim_s"] / ref_wall, "rtf_distributed": st["rtf"],
        "barrier_median_us": st["barrier_median_us"], "barrier_p99_us": st["barrier_p99_us"],
        "tick_median_us": st["tick_median_us"], "tick_p99_us": st["tick_p99_us"],
        "lockstep_misses": misses, "misses_per_min": misses / (st["wall_s"] / 60.0),
        "resends": int(sum(st["resends"])) + int(st["host_resends"]),
        "startup_s": res.wall_s - st["wall_s"], "max_difference": max(diff.values()), "difference": diff,
    }


def bench_soak(soak_s: float, rate_hz: float, progress: bool) -> dict[str, Any]:
    """Status topics at ``rate_hz`` (wall clock) for ``soak_s`` seconds between two sessions."""
    from comms.keys import Keys
    from comms.schema import decode
    from comms.session import SessionConfig, free_tcp_endpoint, open_session
    from comms.status import StatusPublisher

    keys = Keys("soak")
    n_legs = 6
    ep = free_tcp_endpoint()
    received: dict[str, list[int]] = {}
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:
        key = str(sample.key_expr)
        kind = keys.parse(key).kind  # type: ignore[union-attr]
        msg = decode(kind, sample.payload.to_bytes())
        with lock:
            received.setdefault(key, []).append(round(msg["t_s"] * rate_hz))

    with open_session(SessionConfig.listening_on(ep, robot=keys.robot)) as sub_s, \
            open_session(SessionConfig.connecting_to(ep, robot=keys.robot)) as pub_s:
        sub = sub_s.declare_subscriber(keys.everything, on_sample)
        pub = StatusPublisher(pub_s, keys, n_legs, rate_hz)
        while not pub._body.matching_status.matching:  # noqa: SLF001 - wait for the route before counting
            time.sleep(0.01)
        n = int(round(soak_s * rate_hz))
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, unit="msg", desc="soak", mininterval=0.5, file=sys.stderr)
        t0 = time.perf_counter()
        zeros = [0.0] * 6
        for k in range(n):
            target = t0 + k / rate_hz
            now = time.perf_counter()
            if target > now:
                time.sleep(target - now)
            t_s = k / rate_hz
            legs = [{"t_s": t_s, "leg": i, "lengths_m": [1.0] * 6, "rates_mps": zeros, "thrust_n": zeros,
                     "tracking_error_m": 0.0, "solve_us": 0.0, "mpc_status": "solved", "deadline_misses": 0,
                     "qp_failures": 0} for i in range(n_legs)]
            pub.publish(t_s, body={"t_s": t_s, "pose": zeros, "twist": zeros, "mode": "walking"},
                        gait={"t_s": t_s, "gait": "tripod", "phase": 0.5, "in_swing": [False] * n_legs},
                        legs=legs, force=True)
            if bar is not None and k % 100 == 99:
                bar.update(100)
        wall = time.perf_counter() - t0
        time.sleep(0.5)  # the last messages in flight
        if bar is not None:
            bar.close()
        pub.close()
        sub.undeclare()
    topics = {}
    for key, seqs in sorted(received.items()):
        got = set(seqs)
        topics[key] = {"received": len(seqs), "lost": n - len(got & set(range(n))),
                       "duplicates": len(seqs) - len(got), "rate_hz": len(seqs) / wall}
    missing = [k for k in [keys.body_state, keys.gait_phase, *[keys.leg_status(i) for i in range(n_legs)]]
               if k not in topics]
    for key in missing:
        topics[key] = {"received": 0, "lost": n, "duplicates": 0, "rate_hz": 0.0}
    return {"soak_s": wall, "configured_hz": rate_hz, "sent_per_topic": n, "topics": topics,
            "lost_total": sum(t["lost"] for t in topics.values())}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table (or JSON)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=1.0, help="simulated time of the scenario (s)")
    p.add_argument("--legs-per-process", type=int, default=1, help="legs per leg process")
    p.add_argument("--timing", choices=("deterministic", "realtime"), default="deterministic",
                   help="the plant's barrier: wait for every command, or a wall-clock deadline per tick")
    p.add_argument("--deadline", type=float, default=0.5, help="--timing realtime: the deadline (s of wall time)")
    p.add_argument("--soak-s", type=float, default=10.0, help="status soak duration (s of wall time; 0: skip)")
    p.add_argument("--rate", type=float, default=100.0, help="status rate of the soak (Hz)")
    p.add_argument("--no-run", action="store_true", help="skip the robot runs (soak only)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    out: dict[str, Any] = {}
    progress = not args.json
    if not args.no_run:
        out["run"] = bench_run(args.seconds, args.legs_per_process, progress, args.timing, args.deadline)
    if args.soak_s > 0:
        out["soak"] = bench_soak(args.soak_s, args.rate, progress)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    if "run" in out:
        r = out["run"]
        rows = [
            ("scenario", f"default: stand 0.2 s, tripod walk; {r['sim_s']:.2f} s = {r['ticks']} ticks"),
            ("processes", f"{r['processes']} (plant, host, {r['legs_per_process']} leg(s) per leg process)"),
            ("barrier timing", f"{r['timing']} (a tick waits at most {r['tick_wait_s']:g} s of wall time)"),
            ("real-time factor, in process", f"{r['rtf_in_process']:.3f}"),
            ("real-time factor, distributed", f"{r['rtf_distributed']:.3f} (target >= 0.3)"),
            ("barrier latency median / p99",
             f"{r['barrier_median_us'] / 1e3:.2f} ms / {r['barrier_p99_us'] / 1e3:.2f} ms"),
            ("whole tick median / p99", f"{r['tick_median_us'] / 1e3:.2f} ms / {r['tick_p99_us'] / 1e3:.2f} ms"),
            ("lockstep misses", f"{r['lockstep_misses']} ({r['misses_per_min']:.2f} per minute), "
                                f"{r['resends']} resends"),
            ("start-up (processes, worlds, links)", f"{r['startup_s']:.1f} s"),
            ("max |in-process - distributed|", f"{r['max_difference']:.3g}"),
        ]
        _table(rows)
    if "soak" in out:
        s = out["soak"]
        print(f"\nstatus soak: {s['soak_s']:.1f} s at {s['configured_hz']:g} Hz per topic, "
              f"{s['sent_per_topic']} sent per topic, lost in total: {s['lost_total']}")
        _table([(k, f"{t['rate_hz']:.2f} Hz, received {t['received']}, lost {t['lost']}, dup {t['duplicates']}")
                for k, t in s["topics"].items()])
    return 0


def _table(rows: list[tuple[str, str]]) -> None:
    w = max(len(a) for a, _ in rows)
    print(f"{'figure':<{w}}  value")
    print(f"{'-' * w}  {'-' * 40}")
    for a, b in rows:
        print(f"{a:<{w}}  {b}")


if __name__ == "__main__":
    raise SystemExit(main())
