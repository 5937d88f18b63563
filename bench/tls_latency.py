"""Benchmark: what TLS with mutual authentication and the access rules add to the lockstep barrier.

One command, one table, plain and secured side by side in one run (rounds alternate, so both see
the same load on a shared machine):

* **barrier**: the plant's half of the lockstep without the physics and the controllers: a plant
  session publishes a leg_sensors reading to each of ``--legs`` leg processes, each answers at
  once with a leg_cmd, and the barrier time is from the first put to the last answer (what
  ``LockstepTrace.tick_latency_s`` measures in a robot run, minus the controller's compute).
  Plain ``tcp/`` against ``tls/`` with the robot's certificates and access rules (the leg
  processes present ``leg<i>``, the plant ``plant``); median and p99 per mode, and the ratio;
* with ``--robot-s S``: the distributed robot (``run_distributed``, the default scenario for S
  simulated seconds) plain and with ``--secure``: the plant's barrier median / p99 and RTF.

    python bench/tls_latency.py [--ticks 2000] [--rounds 3] [--legs 6] [--robot-s 0.2] [--json]

Every session is on loopback with scouting off; every process it starts, it stops.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import sys
import tempfile
import threading
import time
from importlib.metadata import version
from pathlib import Path
from typing import Any

SENSORS_BYTES = 420   # + an 8-byte tick tag: near a leg_sensors message in JSON (about 450 B: 6 lengths, 6 rates,
                      # 6 held thrusts at full float precision, tick, time)
CMD_BYTES = 260       # + the tag: near a leg_cmd message (about 230 B: 6 thrusts, solver figures, tick, time)
WARMUP_TICKS = 100    # first ticks of a round left out (links and caches warming up)


def _conf(endpoint: str, robot: str, name: str | None, secure: str | None, n_legs: int, listen: bool) -> Any:
    from comms.security import SecurityConfig
    from comms.session import SessionConfig

    sec = None if secure is None else SecurityConfig(secure, name, n_legs)
    if listen:
        return SessionConfig.listening_on(endpoint, robot=robot, security=sec)
    return SessionConfig.connecting_to(endpoint, robot=robot, security=sec)


def _echo(endpoint: str, robot: str, leg: int, secure: str | None, n_legs: int, ready: Any, stop: Any) -> None:
    """A leg process: answer every leg_sensors sample with a leg_cmd carrying the same tick tag."""
    import zenoh

    from comms.keys import Keys
    from comms.session import open_session

    keys = Keys(robot)
    pad = b" " * CMD_BYTES
    with open_session(_conf(endpoint, robot, f"leg{leg}", secure, n_legs, listen=False)) as s:
        pub = s.declare_publisher(keys.leg_cmd(leg), priority=zenoh.Priority.REAL_TIME, express=True)

        def on(sample: zenoh.Sample) -> None:
            pub.put(sample.payload.to_bytes()[:8] + pad)

        sub = s.declare_subscriber(keys.leg_sensors(leg), on)
        ready.set()
        stop.wait()
        sub.undeclare()
        pub.undeclare()


def barrier_round(secure: str | None, ticks: int, n_legs: int, robot: str) -> list[float]:
    """One round: ``ticks`` barriers (s) of a plant session against ``n_legs`` echo processes."""
    import zenoh

    from comms.keys import Keys
    from comms.session import free_tcp_endpoint, open_session, with_protocol

    keys = Keys(robot)
    ep = free_tcp_endpoint()
    if secure is not None:
        ep = with_protocol(ep, "tls")
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    readies = [ctx.Event() for _ in range(n_legs)]
    cond = threading.Condition()
    answered: dict[int, int] = {}
    with open_session(_conf(ep, robot, "plant", secure, n_legs, listen=True)) as s:
        def on_cmd(sample: zenoh.Sample) -> None:
            tag = int(sample.payload.to_bytes()[:8])
            with cond:
                answered[tag] = answered.get(tag, 0) + 1
                cond.notify_all()

        subs = [s.declare_subscriber(keys.leg_cmd(i), on_cmd) for i in range(n_legs)]
        pubs = [s.declare_publisher(keys.leg_sensors(i), priority=zenoh.Priority.REAL_TIME, express=True)
                for i in range(n_legs)]
        procs = [ctx.Process(target=_echo, args=(ep, robot, i, secure, n_legs, readies[i], stop), daemon=True)
                 for i in range(n_legs)]
        for p in procs:
            p.start()
        try:
            for i, ev in enumerate(readies):
                if not ev.wait(120.0):
                    raise RuntimeError(f"leg process {i} did not start within 120 s")
            deadline = time.monotonic() + 60.0
            while not all(p.matching_status.matching for p in pubs):
                if time.monotonic() > deadline:
                    raise RuntimeError("the leg processes' subscribers did not reach the plant within 60 s")
                time.sleep(0.01)
            pad = b" " * SENSORS_BYTES
            out: list[float] = []
            for k in range(WARMUP_TICKS + ticks):
                tag = f"{k:08d}".encode()
                t0 = time.perf_counter()
                for p in pubs:
                    p.put(tag + pad)
                with cond:
                    if not cond.wait_for(lambda k=k: answered.get(k, 0) >= n_legs, 10.0):
                        raise RuntimeError(f"tick {k}: {answered.get(k, 0)} of {n_legs} answers within 10 s")
                    answered.pop(k)
                if k >= WARMUP_TICKS:
                    out.append(time.perf_counter() - t0)
        finally:
            stop.set()
            for p in procs:
                p.join(10.0)
                if p.is_alive():
                    p.terminate()
                    p.join(5.0)
            for e in (*subs, *pubs):
                e.undeclare()
    return out


def make_pki(directory: Path, n_legs: int, groups: list[list[int]]) -> Path:
    """A CA with the plant, the host, every leg and every leg group of ``groups``."""
    from comms import certs

    certs.init_ca(directory)
    names = {"plant": "plant", "host": "host", **{f"leg{i}": "leg" for i in range(n_legs)},
             **{certs.leg_cert_name(g): "leg" for g in groups}}
    for name, role in names.items():
        certs.issue(directory, name, role)
    return directory


def _summary(samples: list[float]) -> dict[str, float]:
    us = sorted(s * 1e6 for s in samples)
    return {"n": len(us), "median_us": statistics.median(us), "p99_us": us[min(len(us) - 1, int(0.99 * len(us)))],
            "mean_us": statistics.fmean(us)}


def bench_robot(seconds: float, legs_per_process: int, pki: Path) -> dict[str, Any]:
    """The distributed robot plain and secured (one run each): barrier median / p99 (us) and RTF."""
    from comms.distributed import default_spec, run_distributed

    spec = default_spec(duration_s=seconds)
    out: dict[str, Any] = {}
    for mode, secure in (("plain", None), ("tls", pki)):
        st = run_distributed(spec, legs_per_process=legs_per_process, robot=f"bench{mode}", secure=secure).stats
        out[mode] = {"barrier_median_us": st["barrier_median_us"], "barrier_p99_us": st["barrier_p99_us"],
                     "rtf": st["rtf"], "ticks": st["ticks"]}
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print the table (or JSON)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=2000, help="barriers per round (after 100 warm-up ones)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds per mode, alternating plain and TLS")
    ap.add_argument("--legs", type=int, default=6, help="leg processes answering each barrier")
    ap.add_argument("--robot-s", type=float, default=0.0,
                    help="also run the distributed robot for this many simulated seconds, plain and --secure")
    ap.add_argument("--legs-per-process", type=int, default=3, help="with --robot-s: legs per leg process")
    ap.add_argument("--json", action="store_true", help="print JSON only")
    args = ap.parse_args(argv)
    if args.ticks < 1 or args.rounds < 1 or args.legs < 1:
        raise SystemExit(f"--ticks, --rounds and --legs must be >= 1, got {args.ticks}, {args.rounds}, {args.legs}")
    from comms.processes import leg_groups

    with tempfile.TemporaryDirectory(prefix="naza-tls-bench-") as tmp:
        groups = leg_groups(args.legs, min(args.legs_per_process, args.legs))
        pki = make_pki(Path(tmp) / "pki", args.legs, groups)
        samples: dict[str, list[float]] = {"plain": [], "tls": []}
        round_medians: dict[str, list[float]] = {"plain": [], "tls": []}
        for r in range(args.rounds):
            for mode in ("plain", "tls") if r % 2 == 0 else ("tls", "plain"):
                if not args.json:
                    print(f"round {r + 1}/{args.rounds}: {mode} ...", file=sys.stderr, flush=True)
                got = barrier_round(str(pki) if mode == "tls" else None, args.ticks, args.legs, f"tlsbench{r}")
                samples[mode] += got
                round_medians[mode].append(statistics.median(got) * 1e6)
        result: dict[str, Any] = {"zenoh": version("eclipse-zenoh"), "load_average": os.getloadavg(),
                                  "legs": args.legs, "ticks_per_round": args.ticks, "rounds": args.rounds,
                                  "plain": _summary(samples["plain"]), "tls": _summary(samples["tls"]),
                                  "round_medians_us": round_medians}
        result["ratio_median"] = result["tls"]["median_us"] / result["plain"]["median_us"]
        result["added_median_us"] = result["tls"]["median_us"] - result["plain"]["median_us"]
        if args.robot_s > 0:
            if not args.json:
                print(f"distributed robot, {args.robot_s:g} s, plain then --secure ...", file=sys.stderr, flush=True)
            result["robot"] = bench_robot(args.robot_s, args.legs_per_process, pki)
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    p, t = result["plain"], result["tls"]
    print(f"barrier: plant -> {args.legs} leg processes -> plant, {args.rounds} x {args.ticks} ticks per mode")
    print(f"{'':10s} {'median (us)':>12s} {'p99 (us)':>10s} {'mean (us)':>10s}")
    print(f"{'plain tcp':10s} {p['median_us']:12.0f} {p['p99_us']:10.0f} {p['mean_us']:10.0f}")
    print(f"{'tls + acl':10s} {t['median_us']:12.0f} {t['p99_us']:10.0f} {t['mean_us']:10.0f}")
    print(f"TLS adds {result['added_median_us']:.0f} us to the median barrier (x{result['ratio_median']:.2f})")
    for mode, meds in round_medians.items():
        print(f"  {mode} median per round (us): {' '.join(f'{m:.0f}' for m in meds)}")
    load = result["load_average"]
    print(f"zenoh {result['zenoh']}, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} at the end")
    if "robot" in result:
        print(f"distributed robot ({args.robot_s:g} s, {args.legs_per_process} legs per process):")
        for mode, r in result["robot"].items():
            print(f"  {mode:6s} barrier median {r['barrier_median_us']:.0f} us, p99 {r['barrier_p99_us']:.0f} us, "
                  f"RTF {r['rtf']:.3f} ({r['ticks']} ticks)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
