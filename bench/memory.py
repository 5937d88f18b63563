"""Memory of a long `naza walk`: resident set size against simulated time, and its peak.

    python bench/memory.py --duration 60                       # this checkout's naza walk
    python bench/memory.py --duration 20 --repo /path/to/other  # another checkout, side by side

Runs ``naza walk SCENARIO --duration S --out DIR --no-zenoh --udp off --no-progress`` as a child
process (the real command, with its CSV, MCAP and plots), samples the child's VmRSS from
``/proc/<pid>/status`` every ``--every`` wall seconds together with the simulated time reached
(the last row of ``walk.csv``, which a streaming run appends as it goes; a run that writes at the
end shows none), and prints a table: samples, the peak (VmHWM), and the slope of RSS over the
second half of the run in MB per simulated minute (flat memory: about 0). Linux only.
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


def main() -> int:
    """Run the command, sample, print the table."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="tripod")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    p.add_argument("--every", type=float, default=5.0, help="wall seconds between samples")
    p.add_argument("--repo", default=None, help="run the naza of this checkout (default: this one)")
    p.add_argument("--out", default=None, help="run directory (default: a temporary one)")
    args = p.parse_args()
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
