"""The ``naza sweep`` command (docs/sweep.md)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
from typing import Any

from comms.args import HelpFormatter, positive_float


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:                      # not on Linux
        return os.cpu_count() or 1


def add_sweep_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``naza sweep``."""
    p = sub.add_parser(
        "sweep", help="run a grid of walking scenarios in parallel (local processes or a Ray cluster) and table "
        "the results",
        description="Run every case of a sweep file (a base scenario and the scenario keys to vary; --list shows "
        "the shipped sweeps) as its own `naza walk` process, on a local pool or on Ray. Every case is validated "
        "before anything runs. Writes cases/<id>/ (each walk's outputs), results.csv, results.json, limits.csv "
        "and plots/ to --out. Units: SI (m, rad, s, N, kg).",
        formatter_class=HelpFormatter)
    p.add_argument("sweep", nargs="?", default=None, help="shipped sweep name or TOML path")
    p.add_argument("--list", action="store_true", help="list the shipped sweeps and exit")
    p.add_argument("--out", metavar="DIR", default=None, help="sweep directory (default: runs/sweeps/<name>)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help=f"cases at a time on the local pool (default: the cores, {default_workers()} here; "
                   "with --ray local: the runtime's CPUs)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the cases as Ray tasks: auto (the cluster `ray start` made on this machine), local "
                   "(start a runtime here, loopback only) or a cluster's HOST:PORT; needs the [cluster] extra")
    p.add_argument("--resume", action="store_true",
                   help="go on with the sweep in --out: keep the cases already finished, run the rest")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="simulated seconds of every case (default: the sweep file's)")
    p.add_argument("--timeout", type=positive_float, default=None, metavar="S",
                   help="wall seconds after which a case is stopped and recorded as failed (default: no limit)")
    p.add_argument("--dry-run", action="store_true", help="validate every case, list them, run nothing")
    p.add_argument("--no-plots", action="store_true", help="no plots of the sweep (each walk still plots)")
    p.add_argument("--json", action="store_true", help="print results.json on stdout (no progress)")
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=main_sweep)


def main_sweep(args: argparse.Namespace) -> int:
    """Run ``naza sweep``; 0 when every case ran (ok or fell), 1 when a case failed."""
    from naza.sweep.spec import SweepError, list_sweeps, load_sweep

    if args.list:
        for name in list_sweeps():
            spec = load_sweep(name)
            print(f"{name:20s} {len(spec.cases):3d} cases  {spec.total_duration_s:6g} s  {spec.description}")
        return 0
    if args.sweep is None:
        raise SweepError("name a sweep (a shipped name or a TOML path); --list shows the shipped ones")
    spec = load_sweep(args.sweep, duration_s=args.duration)
    if args.dry_run:
        return _dry_run(args, spec)
    if args.workers is not None and args.workers < 1:
        raise SweepError(f"--workers must be >= 1, got {args.workers}")
    pool = _pool(args)
    from naza.sweep.driver import run_sweep
    from sim.summary import dumps

    out = args.out or os.path.join("runs", "sweeps", spec.name)
    # a SIGTERM stops the sweep as Ctrl-C does: the running cases are stopped, the finished ones tabled
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        records, doc = run_sweep(spec, out, pool, resume=args.resume,
                                 progress=not (args.no_progress or args.json), plots=not args.no_plots)
    finally:
        signal.signal(signal.SIGTERM, previous)
        pool.close()
    if args.json:
        print(dumps(doc))
    return 1 if any(r.status == "failed" for r in records) else 0


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _pool(args: argparse.Namespace) -> Any:
    from naza.sweep.run import LocalPool, RayPool

    workers = args.workers or default_workers()
    if args.ray is None:
        return LocalPool(workers, timeout_s=args.timeout)
    if args.workers is not None and args.ray != "local":
        raise ValueError("--workers sets the local pool (or a --ray local runtime); a Ray cluster runs as many "
                         "cases at a time as it has CPUs")
    return RayPool(args.ray, workers, timeout_s=args.timeout)


def _dry_run(args: argparse.Namespace, spec: Any) -> int:
    from naza.sweep.driver import case_dir_name
    from sim.summary import dumps

    if args.json:
        print(dumps({"sweep": spec.name, "parameters": list(spec.parameters),
                     "cases": [{"case": c.id, "dir": case_dir_name(c), **c.params, "duration_s": c.duration_s}
                               for c in spec.cases]}))
        return 0
    print(f"{spec.name}: {len(spec.cases)} cases, all valid, {spec.total_duration_s:g} s simulated in all "
          f"({spec.source})")
    for c in spec.cases:
        print(f"  {c.id}  {c.label}  [{c.duration_s:g} s]")
    print("(dry run: nothing ran)", file=sys.stderr)
    return 0
