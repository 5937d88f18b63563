"""Running a sweep's cases: each a full ``naza walk`` in its own process, on a local pool or on Ray.

A case is one ``naza walk <case>/scenario.toml --out <case>`` process (no Zenoh peer and no
UDP status: cases run side by side; its summary in ``walk.out``, its progress bar in
``walk.log``, from which :func:`case_fraction` reads how far it is), with its numeric libraries
held to one thread each so a case computes the same bits whichever executor, machine load or
neighbour it runs beside.

- :class:`LocalPool`: ``--workers N`` cases at a time on this machine (threads that each wait
  on one ``naza walk`` process).
- :class:`RayPool`: the cases as Ray tasks (one CPU each) on a cluster (``--ray auto`` or
  ``--ray ADDRESS``) or on a runtime started here (``--ray local``). A task runs its case in a
  temporary directory on whichever node it lands and sends the case's files back, so the
  sweep's directory is complete on the machine that runs ``naza sweep`` without a shared disk.

A case's outcome (:class:`CaseRecord`): ``ok``; ``fell`` (the walk ran and the robot fell: its
figures are kept, with the time of the fall); ``failed`` (the process ended without a complete
``summary.json``: its exit code and the last line it printed, a signal, or the wall-time limit).
A case is finished when its directory holds a complete ``summary.json`` written for the same
scenario text (``scenario.toml``): ``--resume`` keeps those and runs the rest.
"""

from __future__ import annotations

import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from naza.sweep.spec import Case, SweepError, scenario_digest

SUMMARY_KEYS = ("scenario", "duration_s", "force_max_n", "force_limit_n", "fell", "final_mode")
"""Keys a ``summary.json`` holds when its walk ran to the end (or to a fall) and wrote it whole."""

ONE_THREAD = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")}
"""Each case's numeric libraries on one thread: no oversubscription, and one summation order."""


@dataclass
class CaseRecord:
    """What became of one case (``case.json`` in its directory)."""

    id: str
    params: dict[str, Any]
    digest: str
    status: str
    """``ok``, ``fell`` or ``failed``."""
    reason: str = ""
    """Why it fell or failed (empty when ok)."""
    wall_s: float = 0.0
    """Wall time of the ``naza walk`` process (s)."""
    returncode: int | None = None
    host: str = ""
    """Machine that ran it."""
    metrics: dict[str, Any] = field(default_factory=dict)
    """The walk's ``summary.json`` (empty when failed)."""

    def to_json(self) -> dict[str, Any]:
        """The record without its metrics (those are in ``summary.json`` beside it)."""
        out = asdict(self)
        out.pop("metrics")
        return out


def read_summary(case_dir: Path) -> dict[str, Any] | None:
    """The case's ``summary.json`` if it is complete, else None.

    Complete: it parses, holds :data:`SUMMARY_KEYS`, and its ``complete`` is true (``naza walk``
    writes the summary of an interrupted or failed run too, with ``complete`` false and the reason).
    """
    path = case_dir / "summary.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or any(k not in data for k in SUMMARY_KEYS) or data.get("complete", True) is not True:
        return None
    return data


def finished_record(case: Case, case_dir: Path) -> CaseRecord | None:
    """The record of a case already run for this very scenario, or None (``--resume``)."""
    try:
        if (case_dir / "scenario.toml").read_text() != case.scenario_toml:
            return None
    except OSError:
        return None
    metrics = read_summary(case_dir)
    if metrics is None:
        return None
    try:
        old = json.loads((case_dir / "case.json").read_text())
    except (OSError, ValueError):
        old = {}
    status, reason = _outcome(metrics)
    return CaseRecord(id=case.id, params=case.params, digest=case.digest, status=status, reason=reason,
                      wall_s=float(old.get("wall_s", 0.0)), returncode=old.get("returncode"),
                      host=str(old.get("host", "")), metrics=metrics)


def _outcome(metrics: dict[str, Any]) -> tuple[str, str]:
    if metrics.get("fell"):
        at = metrics.get("fell_at_s")
        return "fell", f"fell at t = {at:.3f} s" if isinstance(at, (int, float)) else "fell"
    return "ok", ""


def walk_command(scenario_file: Path, out_dir: Path) -> list[str]:
    """The ``naza walk`` command line of one case."""
    return [sys.executable, "-m", "naza.cli", "walk", str(scenario_file), "--out", str(out_dir), "--no-zenoh",
            "--udp", "off"]


_PROGRESS = re.compile(rb"(\d+(?:\.\d+)?)/(\d+(?:\.\d+)?) (?:s simulated|\[)")
"""A progress update of ``naza walk`` (``1.25/60.00 s simulated, ...``) or a tqdm counter (``n/total [``)."""


def case_fraction(case_dir: Path) -> float | None:
    """How far a running case is (0..1), from the last progress update in its ``walk.log``, or None."""
    try:
        with open(case_dir / "walk.log", "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 400))
            tail = fh.read()
    except OSError:
        return None
    hits = _PROGRESS.findall(tail)
    if not hits or float(hits[-1][1]) <= 0:
        return None
    return min(1.0, float(hits[-1][0]) / float(hits[-1][1]))


def run_case(case_id: str, params: dict[str, Any], scenario_toml: str, out_dir: str, timeout_s: float | None,
             started: Callable[[subprocess.Popen], None] | None = None) -> CaseRecord:
    """Run one case's ``naza walk`` into ``out_dir``; never raises for the case's own failure.

    Args:
        case_id: the case's id.
        params: its parameters (recorded).
        scenario_toml: the complete scenario it runs (written to ``out_dir/scenario.toml``).
        out_dir: its directory (created; a previous ``summary.json`` there is removed first).
        timeout_s: wall seconds after which the process is killed and the case failed (None: no limit).
        started: called with the process once it runs (the local pool keeps it to stop it on Ctrl-C).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").unlink(missing_ok=True)
    scenario_file = out / "scenario.toml"
    scenario_file.write_text(scenario_toml)
    digest = scenario_digest(scenario_toml)
    env = {**os.environ, **ONE_THREAD}
    t0 = time.monotonic()
    with open(out / "walk.out", "w") as stdout, open(out / "walk.log", "w") as stderr:
        proc = subprocess.Popen(walk_command(scenario_file, out), stdout=stdout, stderr=stderr, env=env,
                                start_new_session=True)
        if started is not None:
            started(proc)
        timed_out = False
        try:
            rc = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            timed_out = True
            _kill(proc)
            rc = proc.wait()
        except BaseException:                # Ctrl-C, a cancelled Ray task: the walk goes with it
            _kill(proc)
            proc.wait()
            raise
    wall = time.monotonic() - t0
    record = CaseRecord(id=case_id, params=params, digest=digest, status="failed", wall_s=wall, returncode=rc,
                        host=socket.gethostname())
    metrics = None if timed_out else read_summary(out)
    if metrics is not None:
        record.metrics = metrics
        record.status, record.reason = _outcome(metrics)
    elif timed_out:
        record.reason = f"timed out after {timeout_s:g} s of wall time (killed)"
    elif rc is not None and rc < 0:
        record.reason = f"killed by signal {signal.Signals(-rc).name}"
    else:
        record.reason = f"exit code {rc}: {_last_line(out / 'walk.log') or 'no message'}"
    _write_json_atomic(out / "case.json", record.to_json())
    return record


def _kill(proc: subprocess.Popen) -> None:
    """Stop a case's process (its own session: nothing else is signalled)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _last_line(path: Path) -> str:
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:400] if lines else ""


def _write_json_atomic(path: Path, obj: Any) -> None:
    from sim.summary import dumps

    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(dumps(obj) + "\n")
    os.replace(tmp, path)


# Executors -------------------------------------------------------------------------
class LocalPool:
    """``workers`` cases at a time on this machine."""

    def __init__(self, workers: int, timeout_s: float | None = None) -> None:
        if workers < 1:
            raise SweepError(f"--workers must be >= 1, got {workers}")
        self.workers = workers
        self.timeout_s = timeout_s
        self.name = f"local pool, {workers} worker(s)"
        self._procs: set[subprocess.Popen] = set()
        self._lock = threading.Lock()

    def run(self, cases: Iterable[Case], case_dir: Callable[[Case], Path]) -> Iterator[tuple[str, Any]]:
        """Run the cases; yields ``("started", case)`` and ``("done", CaseRecord)`` events."""
        pending = list(cases)
        futures: dict[Future, Case] = {}
        pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="sweep-case")
        try:
            while pending or futures:
                while pending and len(futures) < self.workers:
                    case = pending.pop(0)
                    futures[pool.submit(run_case, case.id, case.params, case.scenario_toml, str(case_dir(case)),
                                        self.timeout_s, self._started)] = case
                    yield "started", case
                done, _ = wait(futures, timeout=30.0, return_when=FIRST_COMPLETED)
                if not done:
                    yield "tick", None
                for fut in done:
                    case = futures.pop(fut)
                    yield "done", _record_of(fut, case)
        finally:
            self.stop()
            pool.shutdown(wait=True, cancel_futures=True)

    def _started(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs = {p for p in self._procs if p.poll() is None} | {proc}

    def stop(self) -> None:
        """Kill the cases still running (Ctrl-C, an error in the sweep itself)."""
        with self._lock:
            for proc in self._procs:
                if proc.poll() is None:
                    _kill(proc)
            self._procs.clear()

    def close(self) -> None:
        """Nothing to release."""


def _record_of(fut: Future, case: Case) -> CaseRecord:
    exc = fut.exception()
    if exc is None:
        return fut.result()
    return CaseRecord(id=case.id, params=case.params, digest=case.digest, status="failed",
                      reason=f"{type(exc).__name__}: {exc}", host=socket.gethostname())


RAY_MISSING = ("--ray needs Ray, an optional extra that is not installed: pip install -e \".[cluster]\" "
               "(or pip install \"ray>=2.9,<3\") on every machine of the cluster")


def import_ray() -> Any:
    """Ray, or :class:`SweepError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise SweepError(RAY_MISSING) from None
    return ray


def _ray_case(case_id: str, params: dict[str, Any], scenario_toml: str, timeout_s: float | None,
              ) -> tuple[CaseRecord, bytes]:
    """A Ray task: the case in a temporary directory on its node; the record and the files (tar.gz)."""
    with tempfile.TemporaryDirectory(prefix=f"naza-sweep-{case_id}-") as tmp:
        record = run_case(case_id, params, scenario_toml, tmp, timeout_s)
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tar:
            for p in sorted(Path(tmp).iterdir()):
                tar.add(p, arcname=p.name)
        return record, buf.getvalue()


class RayPool:
    """The cases as Ray tasks, one CPU each, as many in flight as the cluster has CPUs.

    Args:
        address: ``auto`` (the cluster ``ray start`` made on this machine), ``local`` (start a
            runtime here with ``workers`` CPUs, loopback only, and stop it at the end) or a
            cluster's address (``HOST:6379``, or ``ray://HOST:10001`` for Ray Client).
        workers: CPUs of a ``local`` runtime.
        timeout_s: per-case wall-time limit.
    """

    def __init__(self, address: str, workers: int, timeout_s: float | None = None) -> None:
        if address == "local":
            # loopback only, and no usage report: Ray reads these when it is imported (on Linux it
            # otherwise advertises the machine's routable address)
            os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        ray = import_ray()
        self._ray = ray
        self._owns = False
        self.timeout_s = timeout_s
        if ray.is_initialized():
            pass                                       # a runtime the caller started
        elif address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
            self._owns = True
        else:
            try:
                ray.init(address=address, log_to_driver=False)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise SweepError(f"--ray {address}: cannot connect to a Ray cluster: {exc}") from None
            self._owns = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        self.name = f"Ray, {len(nodes)} node(s), {self.workers} CPU(s)"
        self._task = ray.remote(num_cpus=1, max_retries=0)(_ray_case)

    def run(self, cases: Iterable[Case], case_dir: Callable[[Case], Path]) -> Iterator[tuple[str, Any]]:
        """Run the cases; yields ``("started", case)`` and ``("done", CaseRecord)`` events."""
        ray = self._ray
        pending = list(cases)
        refs: dict[Any, Case] = {}
        try:
            while pending or refs:
                while pending and len(refs) < self.workers:
                    case = pending.pop(0)
                    refs[self._task.remote(case.id, case.params, case.scenario_toml, self.timeout_s)] = case
                    yield "started", case
                done, _ = ray.wait(list(refs), num_returns=1, timeout=30.0)
                if not done:
                    yield "tick", None
                for ref in done:
                    case = refs.pop(ref)
                    yield "done", self._collect(ref, case, case_dir(case))
        finally:
            for ref in refs:
                ray.cancel(ref)                  # interrupts the task, which stops its walk

    def _collect(self, ref: Any, case: Case, out: Path) -> CaseRecord:
        try:
            record, blob = self._ray.get(ref)
        except Exception as exc:                     # a task or node that died: the case failed
            return CaseRecord(id=case.id, params=case.params, digest=case.digest, status="failed",
                              reason=f"Ray: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").unlink(missing_ok=True)
        with tarfile.open(fileobj=io.BytesIO(blob), mode="r:gz") as tar:
            if hasattr(tarfile, "data_filter"):          # Python >= 3.11.4: no path outside ``out``
                tar.extractall(out, filter="data")
            else:
                tar.extractall(out)
        return record

    def stop(self) -> None:
        """Nothing to do: outstanding tasks are cancelled when :meth:`run` ends."""

    def close(self) -> None:
        """Disconnect (and stop a runtime this pool started)."""
        if self._owns:
            self._ray.shutdown()
