"""A sweep from start to table: its directory, resuming, progress, the cases on an executor, the results.

The sweep's directory (``--out``, default ``runs/sweeps/<name>``)::

    sweep.json                 the sweep as run: its cases, their parameters and scenario hashes
    cases/<id>_<params>/       one case: scenario.toml (what ran), walk.csv, per_leg.csv, the walk's
                               plots, summary.json, walk.out (its printed summary), walk.log (its
                               progress and messages), case.json (its outcome)
    results.csv, results.json  the table (naza.sweep.results), limits.csv, plots/*.png

A directory that already holds a sweep is refused unless ``--resume`` is given; ``--resume``
keeps every case whose ``summary.json`` is complete and was written for the same scenario
text (a case whose parameters or base scenario changed is run again) and runs the rest.
"""

from __future__ import annotations

import json
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable

from naza.sweep.results import format_summary, write_results
from naza.sweep.run import CaseRecord, case_fraction, finished_record
from naza.sweep.spec import Case, SweepError, SweepSpec


def case_dir_name(case: Case) -> str:
    """``<id>_<last key part>-<value>_...`` (file-name safe, at most 80 characters)."""
    parts = [case.id] + [f"{k.rsplit('.', 1)[-1]}-{v:g}" if isinstance(v, float) else f"{k.rsplit('.', 1)[-1]}-{v}"
                         for k, v in case.params.items()]
    return re.sub(r"[^A-Za-z0-9._-]+", "_", "_".join(parts))[:80]


@dataclass
class Progress:
    """Cases done, running and failed, and the time left, on stderr (one line per event)."""

    total: int
    workers: int
    stream: IO[str] | None = sys.stderr
    done: int = 0
    failed: int = 0
    fell: int = 0
    running: dict[str, tuple[Case, float]] = field(default_factory=dict)
    fraction: Callable[[Case], float | None] = lambda case: None
    """How far a running case is (0..1), when known."""
    queued_s: float = 0.0
    """Simulated seconds of the cases not started yet."""
    _wall_s: float = 0.0
    _sim_s: float = 0.0

    def say(self, text: str) -> None:
        """One line, if progress is on."""
        if self.stream is not None:
            print(text, file=self.stream, flush=True)

    def started(self, case: Case) -> None:
        """A case's process started."""
        self.running[case.id] = (case, time.monotonic())
        self.queued_s -= case.duration_s

    def finished(self, record: CaseRecord) -> None:
        """A case ended (any outcome)."""
        case, _ = self.running.pop(record.id, (None, 0.0))
        self.done += 1
        self.failed += record.status == "failed"
        self.fell += record.status == "fell"
        if case is not None and record.status != "failed" and record.wall_s > 0:
            self._wall_s += record.wall_s
            self._sim_s += case.duration_s
        what = f"{record.status} in {record.wall_s:.0f} s"
        if record.reason:
            what += f" ({record.reason})"
        elif "force_max_n" in record.metrics:
            what += f" (force max {record.metrics['force_max_n']:.0f} N)"
        label = case.label if case is not None else ""
        self.say(f"{self.status()} case {record.id} {label}: {what}")

    def status(self) -> str:
        """``[done/total done, n running, n failed, time left]``."""
        extra = f", {self.fell} fell" if self.fell else ""
        return (f"[{self.done}/{self.total} done, {len(self.running)} running, {self.failed} failed{extra}, "
                f"{self.time_left()}]")

    def time_left(self) -> str:
        """Estimate from the wall time per simulated second of the cases done so far (or under way)."""
        now = time.monotonic()
        if self._sim_s > 0:
            rate = self._wall_s / self._sim_s
        else:                                    # nothing done yet: how fast the running cases go
            seen = [(now - t0) / (f * c.duration_s) for c, t0 in self.running.values()
                    if (f := self.fraction(c)) is not None and f >= 0.05]
            if not seen:
                return "time left: after the first case"
            rate = sum(seen) / len(seen)
        running = 0.0
        for case, t0 in self.running.values():
            f, elapsed = self.fraction(case), now - t0
            # a case's own progress once it is under way (its start-up is in the rate, not in its ticks)
            if f is not None and f >= 0.05:
                running += elapsed * (1 - f) / f
            else:
                running += max(0.0, case.duration_s * rate - elapsed)
        left = (self.queued_s * rate + running) / max(1, self.workers)
        return f"~{_hms(left)} left"


def _hms(s: float) -> str:
    s = int(round(s))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def run_sweep(spec: SweepSpec, out_dir: str | Path, pool: Any, resume: bool = False, progress: bool = True,
              plots: bool = True) -> tuple[list[CaseRecord], dict[str, Any]]:
    """Run a validated sweep on ``pool`` (:class:`~naza.sweep.run.LocalPool` or ``RayPool``).

    Returns the records in case order and the results document (also written to ``out_dir``).
    A case that fails or falls is recorded and the sweep goes on; on Ctrl-C the running cases are
    stopped, the results of those finished are written, and ``KeyboardInterrupt`` is raised again.
    """
    out = Path(out_dir)
    marker = out / "sweep.json"
    if marker.exists() and not resume:
        raise SweepError(f"{out} already holds a sweep ({_count_finished(spec, out)} of {len(spec.cases)} cases "
                         "finished): --resume to run the rest, or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    dirs = {c.id: out / "cases" / case_dir_name(c) for c in spec.cases}
    records: dict[str, CaseRecord] = {}
    if resume:
        for c in spec.cases:
            rec = finished_record(c, dirs[c.id])
            if rec is not None:
                records[c.id] = rec
    # longest first: the last cases to finish are short ones, so the workers end together
    todo = sorted((c for c in spec.cases if c.id not in records), key=lambda c: -c.duration_s)
    _write_marker(marker, spec, dirs)
    bar = Progress(total=len(spec.cases), workers=pool.workers, stream=sys.stderr if progress else None,
                   fraction=lambda c: case_fraction(dirs[c.id]))
    bar.done = len(records)
    bar.fell = sum(r.status == "fell" for r in records.values())
    bar.queued_s = sum(c.duration_s for c in todo)
    kept = f"; {len(records)} finished before (kept), {len(todo)} to run" if resume else ""
    bar.say(f"naza sweep {spec.name}: {len(spec.cases)} cases, {spec.total_duration_s:g} s simulated in all, "
            f"on {pool.name}{kept}; writing {out}")
    try:
        for event, item in pool.run(todo, lambda c: dirs[c.id]):
            if event == "started":
                bar.started(item)
            elif event == "done":
                records[item.id] = item
                bar.finished(item)
            else:
                running = ", ".join(_percent(c, bar.fraction(c)) for c, _ in sorted(bar.running.values(),
                                                                                       key=lambda v: v[0].id))
                bar.say(f"{bar.status()} running: {running}")
    except KeyboardInterrupt:
        done = [records[c.id] for c in spec.cases if c.id in records]
        if done:
            write_results(spec, done, out, pool.name, plots=plots)
        bar.say(f"interrupted: {len(done)} of {len(spec.cases)} cases finished; `naza sweep ... --resume` "
                "runs the rest")
        raise
    ordered = [records[c.id] for c in spec.cases]
    doc = write_results(spec, ordered, out, pool.name, plots=plots)
    bar.say(format_summary(spec, doc))
    bar.say(f"wrote {out}/results.csv, results.json" + (", limits.csv" if doc["limits"] else "")
            + (f" and {len(doc['plots'])} plot(s) in {out}/plots" if doc["plots"] else ""))
    return ordered, doc


def _percent(case: Case, fraction: float | None) -> str:
    return case.id if fraction is None else f"{case.id} ({100 * fraction:.0f} %)"


def _count_finished(spec: SweepSpec, out: Path) -> int:
    return sum(finished_record(c, out / "cases" / case_dir_name(c)) is not None for c in spec.cases)


def _write_marker(path: Path, spec: SweepSpec, dirs: dict[str, Path]) -> None:
    doc = {"sweep": spec.name, "source": spec.source, "parameters": list(spec.parameters),
           "cases": [{"id": c.id, "dir": str(dirs[c.id].relative_to(path.parent)), "params": c.params,
                      "digest": c.digest, "duration_s": c.duration_s} for c in spec.cases]}
    path.write_text(json.dumps(doc, indent=2) + "\n")
