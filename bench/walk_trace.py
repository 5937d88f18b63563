"""Capture a walk's whole trace and compare two captures: the before/after check of a change.

    python bench/walk_trace.py capture tripod --duration 60 --out runs/trace/new [--physics reference]
    python bench/walk_trace.py compare runs/trace/old runs/trace/new

``capture`` runs a scenario in process (``sim.walk.WalkRun``, the same run as ``naza walk``)
and writes ``PREFIX.npz`` (every trace field, one row per tick) and ``PREFIX.json`` (the walking
metrics). ``compare`` prints, per trace field, the largest absolute difference and whether the
two are bit-identical, then every numeric metric that differs with its relative change. Run
``capture`` on a worktree of the commit before a change (``PYTHONPATH=<worktree>``) and on the
change, then ``compare``: the README's "bit-identical" and "within 3e-9" figures come from this.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

WALL_TIME_FIELDS = ("step_us",)
"""Trace fields that are wall time (never compared)."""
WALL_TIME_METRICS = ("rtf", "step_us_median", "deadline_misses")
"""Metrics that are wall time (never compared)."""


def capture(scenario: str, duration_s: float | None, prefix: str, physics: str | None = None) -> None:
    """Run ``scenario`` (physics profile ``physics``, the scenario's when None); write ``prefix.npz`` and ``.json``."""
    from sim.scenario import load_scenario
    from sim.summary import write_json
    from sim.walk import WalkRun, walk_metrics

    sc = load_scenario(scenario).with_overrides(physics=physics)
    if duration_s is not None:
        sc = dataclasses.replace(sc, duration_s=duration_s)
    Path(prefix).parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    walk = WalkRun(sc)
    try:
        walk.execute(progress=True)
        arrays = walk.run.trace.arrays()
        np.savez_compressed(prefix + ".npz", **arrays, status=np.asarray(walk.run.trace.status, dtype=str))
        write_json(walk_metrics(walk), prefix + ".json")
    finally:
        walk.close()
    print(f"{prefix}.npz, {prefix}.json: {sc.duration_s:g} s of {sc.name} in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)


def compare(a_prefix: str, b_prefix: str) -> int:
    """Print the differences of two captures; 0 when every compared field is bit-identical."""
    with np.load(a_prefix + ".npz") as fa, np.load(b_prefix + ".npz") as fb:
        a, b = {k: fa[k] for k in fa.files}, {k: fb[k] for k in fb.files}
    different = 0
    print(f"{'field':12s} {'max |difference|':>18s}  bit-identical")
    for name in sorted(set(a) & set(b) - set(WALL_TIME_FIELDS)):
        x, y = a[name], b[name]
        if x.shape != y.shape:
            print(f"{name:12s} shapes differ: {x.shape} vs {y.shape}")
            different += 1
            continue
        same = bool(np.array_equal(x, y))
        different += not same
        d = f"{float(np.max(np.abs(x.astype(float) - y.astype(float)))):.3g}" if x.dtype.kind in "fb" else "-"
        print(f"{name:12s} {d:>18s}  {same}")
    for name in sorted(set(a) ^ set(b)):
        print(f"{name:12s} only in {'the first' if name in a else 'the second'}")
    ma = json.loads(Path(a_prefix + ".json").read_text())
    mb = json.loads(Path(b_prefix + ".json").read_text())
    for key in ma:
        va, vb = ma[key], mb.get(key)
        if key in WALL_TIME_METRICS or va == vb:
            continue
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and not isinstance(va, bool):
            print(f"metric {key}: {va:.9g} -> {vb:.9g} (relative {abs(vb - va) / max(abs(va), 1e-300):.2e})")
        else:
            print(f"metric {key}: {va!r} -> {vb!r}")
    return 0 if different == 0 else 1


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    cap = sub.add_parser("capture", help="run a scenario and write PREFIX.npz and PREFIX.json")
    cap.add_argument("scenario", help="shipped scenario name or TOML path")
    cap.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default: the "
                     "scenario's)")
    cap.add_argument("--physics", default=None, metavar="NAME", help="physics profile (default: the scenario's)")
    cap.add_argument("--out", required=True, metavar="PREFIX", help="output path without extension")
    cmp = sub.add_parser("compare", help="compare two captures (exit 1 when a trace field differs)")
    cmp.add_argument("first", metavar="PREFIX_A")
    cmp.add_argument("second", metavar="PREFIX_B")
    args = parser.parse_args(argv)
    if args.command == "capture":
        if args.duration is not None and not args.duration > 0:
            parser.error(f"--duration must be > 0 s, got {args.duration}")
        capture(args.scenario, args.duration, args.out, args.physics)
        return 0
    return compare(args.first, args.second)


if __name__ == "__main__":
    raise SystemExit(main())
