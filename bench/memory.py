"""Memory of a long `naza walk`: resident set size against simulated time, and its peak.

    python bench/memory.py --duration 60                       # this checkout's naza walk
    python bench/memory.py --duration 20 --repo /path/to/other  # another checkout, side by side
    python bench/memory.py --trace-cost                         # memory of a trace held whole, per minute
    python bench/memory.py --overhead 1                         # wall time of the recording, share of the run
    python bench/memory.py --recorder-minutes 10                # the recorder alone over 10 simulated minutes

Runs ``naza walk SCENARIO --duration S --out DIR --no-zenoh --udp off --no-progress`` as a child
process (the real command, with its CSV, MCAP and plots), samples the child's VmRSS from
``/proc/<pid>/status`` every ``--every`` wall seconds together with the simulated time reached
(the last row of ``walk.csv``, which a streaming run appends as it goes; a run that writes at the
end shows none), and prints a table: samples, the peak (VmHWM), and the slope of RSS over the
second half of the run in MB per simulated minute (flat memory: about 0). Linux only.

``--recorder-minutes M`` feeds the recorder of ``naza walk`` (the CSV, the figures, the plot copy,
the MCAP log; no physics) with M minutes of simulated time: the ticks of a real 0.5 s run repeated,
time and tick shifted, and samples RSS each simulated minute (the physics' memory is fixed: the
first mode shows it flat).

``--trace-cost`` measures what a run that holds its whole trace in memory (``keep_trace=True``,
and every run before the trace was streamed) costs per simulated minute: one real tick of the
robot, then its record appended again with fresh arrays (as every tick brings) 20 000 times,
RSS before and after.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time


def _status_kb(pid: int, key: str) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _last_t(csv_path: str) -> float | None:
    try:
        with open(csv_path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 65536))
            lines = fh.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            return float(line.split(",", 1)[0])
        except ValueError:
            continue
    return None


def trace_cost(ticks: int = 20_000) -> int:
    """Print the RSS growth per tick of a :class:`robot.trace.RobotTrace` held whole, and per simulated minute."""
    import dataclasses
    import gc

    import numpy as np

    from sim.scenario import load_scenario
    from sim.walk import WalkRun

    walk = WalkRun(load_scenario("tripod"))
    try:
        rec = walk.run.step()
        trace = walk.run.trace
        dt = walk.run.sample_time_s

        def fresh(obj: object) -> object:          # the same record with its own arrays, as a new tick has
            if isinstance(obj, np.ndarray):
                return obj.copy()
            if isinstance(obj, tuple):
                return tuple(fresh(v) for v in obj)
            if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
                return dataclasses.replace(obj, **{f.name: fresh(getattr(obj, f.name))
                                                   for f in dataclasses.fields(obj) if f.init})
            return obj

        gc.collect()
        before = _status_kb(os.getpid(), "VmRSS") or 0
        for _ in range(ticks):
            trace.append(fresh(rec))  # type: ignore[arg-type]
        gc.collect()
        after = _status_kb(os.getpid(), "VmRSS") or 0
    finally:
        walk.close()
    per_tick = (after - before) * 1024 / ticks
    per_min = per_tick * 60.0 / dt / 2**20
    print(f"a trace held whole: {per_tick:.0f} bytes per tick, {per_min:.0f} MB per simulated minute "
          f"({ticks} ticks appended, RSS {before / 1024:.0f} -> {after / 1024:.0f} MB); "
          f"10 min of simulated time: {10 * per_min / 1024:.2f} GB")
    return 0


def overhead(duration_s: float) -> int:
    """Run ``tripod`` for ``duration_s`` in process as ``naza walk`` does; time the recording's parts."""
    import shutil

    from naza.record import WALK_MCAP, WalkMcap
    from sim.scenario import load_scenario
    from sim.walk import WalkOutputs, WalkRun, run_walk

    sc = load_scenario("tripod").with_overrides(duration_s)
    out = tempfile.mkdtemp(prefix="naza-overhead-")
    spent = {"MCAP (WalkMcap.on_tick, close)": 0.0, "CSV + plot copy (WalkOutputs.add)": 0.0,
             "figures (WalkMetrics.add) + drain": 0.0, "end: plots, summary (WalkOutputs.finish)": 0.0}

    def timed(fn, key):  # noqa: ANN001, ANN202
        def wrapper(*a, **k):  # noqa: ANN002, ANN003, ANN202
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] += time.perf_counter() - t0
        return wrapper

    mcap = WalkMcap(os.path.join(out, WALK_MCAP), sc.robot, sc.record.csv_every)
    mcap.on_tick = timed(mcap.on_tick, "MCAP (WalkMcap.on_tick, close)")  # type: ignore[method-assign]
    mcap.close = timed(mcap.close, "MCAP (WalkMcap.close)")  # type: ignore[method-assign]
    spent["MCAP (WalkMcap.close)"] = 0.0
    add, finish, flush = WalkOutputs.add, WalkOutputs.finish, WalkRun.flush
    WalkOutputs.add = timed(add, "CSV + plot copy (WalkOutputs.add)")  # type: ignore[method-assign]
    WalkOutputs.finish = timed(finish, "end: plots, summary (WalkOutputs.finish)")  # type: ignore[method-assign]
    WalkRun.flush = timed(flush, "figures (WalkMetrics.add) + drain")  # type: ignore[method-assign]
    t0 = time.perf_counter()
    try:
        _, walk = run_walk(sc, out_dir=out, sinks=[mcap], keep_trace=False)
    finally:
        WalkOutputs.add, WalkOutputs.finish, WalkRun.flush = add, finish, flush  # type: ignore[method-assign]
    total = time.perf_counter() - t0
    spent["figures (WalkMetrics.add) + drain"] -= spent["CSV + plot copy (WalkOutputs.add)"]   # flush calls add
    run_wall = walk.run.wall_s
    print(f"tripod {duration_s:g} s in process: {total:.1f} s wall, the loop {run_wall:.1f} s "
          f"(RTF {duration_s / run_wall:.3f})")
    print(f"{'part':45s} {'wall (s)':>9} {'of the loop':>12}")
    for k, v in spent.items():
        share = f"{100 * v / run_wall:.1f} %" if not k.startswith("end") else "(after it)"
        print(f"{k:45s} {v:9.2f} {share:>12}")
    shutil.rmtree(out, ignore_errors=True)
    return 0


def recorder_minutes(minutes: float) -> int:
    """The recorder's RSS over ``minutes`` of simulated time (a real 0.5 s run's ticks repeated)."""
    import dataclasses
    import resource
    import shutil

    import numpy as np

    from naza.record import WALK_MCAP, WalkMcap
    from sim.scenario import load_scenario
    from sim.walk import CHUNK_TICKS, WalkOutputs, WalkRun

    sc = load_scenario("tripod").with_overrides(minutes * 60.0)
    out = tempfile.mkdtemp(prefix="naza-recorder-")
    walk = WalkRun(sc, keep_trace=True)
    recs = []
    try:
        for _ in range(2 * CHUNK_TICKS):         # 0.5 s of a real run: two chunks, records kept
            recs.append(walk.run.step())
        base = walk.run.trace.since(0, 0)
        mcap = WalkMcap(os.path.join(out, WALK_MCAP), sc.robot, sc.record.csv_every)
        outputs = WalkOutputs(sc, out)
        metrics = walk.metrics.__class__(sc, walk.run.sample_time_s)
        dt = walk.run.sample_time_s
        n_base = len(recs)
        total = int(round(minutes * 60.0 / dt))
        rows = []
        t0 = time.perf_counter()
        for start in range(0, total, n_base):
            shift = start * dt
            chunk = {k: (v + shift if k == "t_s" else v) for k, v in base.items()}
            for j in range(0, n_base, CHUNK_TICKS):
                part = {k: (v[j:j + CHUNK_TICKS] if k != "closure_m" else v[:0]) for k, v in chunk.items()}
                metrics.add(part)
                outputs.add(part)
            for k, rec in enumerate(recs):
                walk.run.last = dataclasses.replace(rec, tick=start + k, t_s=rec.t_s + shift)
                mcap.on_tick(walk.run)
            if (start // n_base) % int(round(60.0 / (n_base * dt))) == 0:
                rows.append((start * dt, _status_kb(os.getpid(), "VmRSS") or 0, time.perf_counter() - t0))
        rows.append((total * dt, _status_kb(os.getpid(), "VmRSS") or 0, time.perf_counter() - t0))
        during = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        mcap.close()
        outputs.finish(metrics.result(None, 1.0), True, "finished", total * dt)
        end_rss = (_status_kb(os.getpid(), "VmRSS") or 0) / 1024
        sizes = {f: os.path.getsize(os.path.join(out, f)) for f in ("walk.csv", WALK_MCAP)}
    finally:
        walk.close()
    print(f"the recorder over {minutes:g} simulated minutes ({total} ticks; walk.csv "
          f"{sizes['walk.csv'] / 2**20:.0f} MB, walk.mcap {sizes[WALK_MCAP] / 2**20:.0f} MB)")
    print(f"{'sim (s)':>9} {'RSS (MB)':>9} {'wall (s)':>9}")
    for t, rss, wall in rows:
        print(f"{t:9.0f} {rss / 1024:9.1f} {wall:9.0f}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS while recording {during:.1f} MB; after the plots and summary (matplotlib loaded) "
          f"{end_rss:.1f} MB, peak {peak:.1f} MB")
    later = [r for r in rows if r[0] >= 120.0]
    if len(later) >= 2:
        tt, rr = np.array([(t, rss) for t, rss, _ in later], dtype=float).T
        print(f"RSS slope from the second minute on: {np.polyfit(tt / 60.0, rr / 1024.0, 1)[0]:+.2f} MB per "
              "simulated minute")
    shutil.rmtree(out, ignore_errors=True)
    return 0


def main() -> int:
    """Run the command, sample, print the table."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="tripod")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    p.add_argument("--every", type=float, default=5.0, help="wall seconds between samples")
    p.add_argument("--repo", default=None, help="run the naza of this checkout (default: this one)")
    p.add_argument("--out", default=None, help="run directory (default: a temporary one)")
    p.add_argument("--trace-cost", action="store_true", help="measure a trace held whole instead (in process)")
    p.add_argument("--overhead", type=float, default=None, metavar="S",
                   help="time the recording's parts over S simulated seconds instead (in process)")
    p.add_argument("--recorder-minutes", type=float, default=None, metavar="M",
                   help="feed the recorder M simulated minutes (no physics) instead (in process)")
    args = p.parse_args()
    if args.recorder_minutes is not None:
        return recorder_minutes(args.recorder_minutes)
    if args.trace_cost:
        return trace_cost()
    if args.overhead is not None:
        return overhead(args.overhead)
    repo = os.path.abspath(args.repo or os.path.join(os.path.dirname(__file__), ".."))
    out = args.out or tempfile.mkdtemp(prefix="naza-memory-")
    cmd = [sys.executable, "-m", "naza.cli", "walk", args.scenario, "--duration", str(args.duration), "--out", out,
           "--no-zenoh", "--udp", "off", "--no-progress", "--json"]
    env = {**os.environ, "PYTHONPATH": repo}
    t0 = time.monotonic()
    child = subprocess.Popen(cmd, cwd=repo, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    samples: list[tuple[float, float | None, int]] = []
    peak = 0
    try:
        while child.poll() is None:
            rss = _status_kb(child.pid, "VmRSS")
            peak = max(peak, _status_kb(child.pid, "VmHWM") or 0)
            if rss is not None:
                samples.append((time.monotonic() - t0, _last_t(os.path.join(out, "walk.csv")), rss))
            try:
                child.wait(timeout=args.every)
            except subprocess.TimeoutExpired:
                pass
    finally:
        if child.poll() is None:
            child.terminate()
            child.wait(timeout=60)
    err = child.stderr.read().decode(errors="replace") if child.stderr else ""
    print(f"naza walk {args.scenario} --duration {args.duration:g} from {repo}: exit {child.returncode}, "
          f"{time.monotonic() - t0:.0f} s wall, out {out}")
    if child.returncode != 0:
        print(err[-2000:])
    print(f"{'wall (s)':>9} {'sim (s)':>9} {'RSS (MB)':>9}")
    step = max(1, len(samples) // 24)
    for wall, t, rss in samples[::step] + samples[-1:]:
        print(f"{wall:9.0f} {t if t is not None else float('nan'):9.2f} {rss / 1024:9.1f}")
    print(f"peak RSS (VmHWM): {peak / 1024:.1f} MB")
    timed = [(t, rss) for _, t, rss in samples if t is not None]
    half = [(t, rss) for t, rss in timed if t >= args.duration / 2]
    if len(half) >= 3:
        import numpy as np

        tt, rr = np.array(half).T
        slope = np.polyfit(tt / 60.0, rr / 1024.0, 1)[0]
        print(f"RSS slope over the second half: {slope:+.2f} MB per simulated minute "
              f"({len(half)} samples, {tt[0]:.1f}..{tt[-1]:.1f} s)")
    return child.returncode


if __name__ == "__main__":
    raise SystemExit(main())
