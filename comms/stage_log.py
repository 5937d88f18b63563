"""Where a lockstep tick's wall time goes: per-tick timestamps of every node's stages.

A :class:`StageLog` records, per tick, the ``time.perf_counter()`` of named marks (the first
time each mark is reached for a tick: a resent tick does not move it). On Linux
``perf_counter`` is ``CLOCK_MONOTONIC``, one clock for every process of the machine, so the
marks of the plant, the host and the leg processes of one run can be subtracted from each
other: that is how ``bench/distributed.py`` splits the barrier into serialisation, transit,
Python wake-ups and the controllers' own work.

Marks are named ``<node>.<stage>``; the nodes of :mod:`comms.plant_node`, :mod:`comms.host_node`
and :mod:`comms.leg_node` mark these stages (``rx``: the subscriber callback was entered, before
decoding; ``in``: the message was decoded and validated)::

    plant.tick      the plant's tick starts (before the plant is read)
    plant.begin     the tick's exchange starts (plant state to encode)
    plant.state_sent                      the plant state put (the barrier's wait starts)
    plant.sent      every leg's readings encoded and put
    plant.host_rx / plant.host_in         the host's command arrived / was decoded
    plant.leg<i>_rx / plant.leg<i>_in     leg i's command arrived / was decoded
    plant.wake      the stepping thread has every answer (the barrier's wait ends)
    plant.out       the answers checked and counted (the tick's control output ready)
    plant.advanced  the thrusts applied, the plant advanced, the tick's record made
    plant.recorded  the record in the traces (the tick is over)
    host.rx / host.in / host.stepped      the plant state arrived / was decoded / the host stepped
    host.first_sent / host.sent           leg 0's target / every target and host_cmd encoded and put
    leg<i>.sensors_rx / leg<i>.target_rx  the readings / the target arrived
    leg<i>.start / leg<i>.stepped / leg<i>.encoded / leg<i>.sent

A disabled log (the default everywhere) costs one attribute test per mark. Nodes of a run are
told to keep one by the environment variable :data:`STAGE_LOG_ENV` (a directory; each node
process writes ``<dir>/<node>.json`` when it closes), which :func:`comms.distributed.run_distributed`
sets for its children when asked (``stage_log_dir``).
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

STAGE_LOG_ENV = "NAZA_STAGE_LOG"
"""Environment variable: a directory where node processes write their stage logs."""


CPU_SUFFIX = "@cpu"
"""Suffix of a mark's CPU-clock twin: ``time.thread_time()`` of the marking thread (s). Between two
marks of the same thread (a callback's decode, step and encode; the plant's stepping thread) the
difference is the CPU time the thread spent, whatever the load; across threads it means nothing."""


class StageLog:
    """Per-tick timestamps of named marks (s, ``time.perf_counter``); thread-safe under the GIL.

    Every mark is kept twice: on the wall clock (``time.perf_counter``, one ``CLOCK_MONOTONIC`` for
    every process of the machine) and on the marking thread's CPU clock (``<name>@cpu``).

    Args:
        enabled: False makes every method return at once (nothing is kept).
    """

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = bool(enabled)
        self._marks: dict[str, dict[int, float]] = {}
        self._local = threading.local()

    def wrap(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """A subscriber callback that notes its entry time (for :meth:`mark` with ``rx=True``) first."""
        if not self.enabled:
            return callback
        local = self._local

        def timed(sample: Any) -> None:
            local.t = time.perf_counter()
            local.cpu = time.thread_time()
            callback(sample)

        return timed

    def mark(self, name: str, tick: int, rx: bool = False) -> None:
        """Record mark ``name`` of ``tick`` now, or (``rx``) at the entry of the current callback.

        Only the first time a mark is reached for a tick is kept.
        """
        if not self.enabled:
            return
        t = getattr(self._local, "t", None) if rx else None
        cpu = getattr(self._local, "cpu", None) if rx else None
        self._marks.setdefault(name, {}).setdefault(int(tick), time.perf_counter() if t is None else t)
        self._marks.setdefault(name + CPU_SUFFIX, {}).setdefault(int(tick), time.thread_time() if cpu is None else cpu)

    def marks(self) -> dict[str, dict[int, float]]:
        """A copy: ``{mark: {tick: s}}`` (``perf_counter``; ``thread_time`` for the ``CPU_SUFFIX`` marks)."""
        return {k: dict(v) for k, v in list(self._marks.items())}

    def save(self, path: str | Path) -> None:
        """Write the marks as JSON (``{mark: [[tick, t_s], ...]}``)."""
        if not self.enabled:
            return
        data = {k: sorted(v.items()) for k, v in self.marks().items()}
        Path(path).write_text(json.dumps(data))


def stage_log_from_env(env: Mapping[str, str] | None = None) -> tuple[StageLog, Path | None]:
    """The stage log a node process keeps: enabled with its directory when :data:`STAGE_LOG_ENV` is set."""
    env = os.environ if env is None else env
    where = env.get(STAGE_LOG_ENV)
    if not where:
        return StageLog(enabled=False), None
    return StageLog(), Path(where)


def load_stage_logs(directory: str | Path) -> dict[str, dict[int, float]]:
    """Every ``*.json`` stage log of a run's directory merged: ``{mark: {tick: s}}`` (as :meth:`StageLog.marks`)."""
    out: dict[str, dict[int, float]] = {}
    for path in sorted(Path(directory).glob("*.json")):
        for name, rows in json.loads(path.read_text()).items():
            out.setdefault(name, {}).update({int(k): float(t) for k, t in rows})
    return out


def mark_array(marks: Mapping[str, Mapping[int, float]], name: str, ticks: np.ndarray) -> np.ndarray:
    """The mark ``name`` for each of ``ticks`` (s), NaN where it is missing."""
    d = marks.get(name, {})
    return np.array([d.get(int(k), np.nan) for k in ticks], dtype=float)
