"""A recorded run as the replay needs it: :func:`load_run` reads a run directory.

The run directory (``naza walk --out DIR``) is read by :func:`naza.record.load_run` (``walk.csv``
through ``robot.trace.read_trace_csv``, ``summary.json``); this module adds what the replay needs
beyond the trace: at least one sample, increasing times, the stance per leg (the recorded stance
weights, else the wheels' ground contact) and the mode per sample, and an error the command line
reports as a user error (a :class:`ValueError`).

:mod:`naza.record` (which reads the message schemas of ``comms``, no Zenoh) is imported when a run
is loaded, so that importing the view (``naza walk --view``) imports ``robot`` and ``legs`` only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from naza import record


class RunDirError(ValueError):
    """A run directory the replay cannot read (a missing file or column, no samples); the message names it."""


@dataclass(frozen=True)
class RunRecord:
    """A recorded run as the replay draws it; rows are samples (see docs/conventions.md for the layouts).

    The arrays are those of :attr:`run`'s trace (:func:`robot.trace.read_trace_csv`).
    """

    run: record.RunRecord
    """The run directory as :func:`naza.record.load_run` read it."""
    stance: np.ndarray
    """Per leg, 1 carrying, 0 swinging ``(n, n_legs)``: the stance weights, or the wheel contact where
    the record has none."""
    stance_source: str
    """``stance_w`` or ``contact``: what :attr:`stance` is."""
    mode: tuple[str, ...]
    """The robot mode per sample (empty strings where not recorded)."""

    @property
    def run_dir(self) -> str:
        """Where it was read from."""
        return self.run.run_dir

    @property
    def summary(self) -> dict[str, Any]:
        """The run's ``summary.json``."""
        return self.run.summary

    @property
    def t_s(self) -> np.ndarray:
        """Plant time ``(n,)`` (s)."""
        return self.run.trace["t_s"]

    @property
    def body_pose(self) -> np.ndarray:
        """Body pose ``(n, 6)`` (world)."""
        return self.run.trace["body_pose"]

    @property
    def body_ref(self) -> np.ndarray:
        """Body pose reference ``(n, 6)``."""
        return self.run.trace["body_ref"]

    @property
    def foot_ref(self) -> np.ndarray:
        """Foot references in leg frames ``(n, n_legs, 6)``."""
        return self.run.trace["foot_ref"]

    @property
    def foot_act(self) -> np.ndarray:
        """Measured feet in leg frames ``(n, n_legs, 6)``."""
        return self.run.trace["foot_act"]

    @property
    def thrust_n(self) -> np.ndarray:
        """Thrusts ``(n, n_legs, n_actuators)`` (N)."""
        return self.run.trace["thrust_n"]

    @property
    def n_legs(self) -> int:
        """Number of legs."""
        return int(self.foot_act.shape[1])

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def index_at(self, t_s: float) -> int:
        """Index of the last sample at or before ``t_s`` (the first one before the start)."""
        return int(np.clip(np.searchsorted(self.t_s, t_s, side="right") - 1, 0, len(self) - 1))


def load_run(run_dir: str) -> RunRecord:
    """Read a run directory for the replay (see the module docstring).

    Raises:
        RunDirError: what :func:`naza.record.load_run` refuses (no such directory, a missing file,
            a CSV that is not a trace, naming the file and the column), an empty trace, times that
            do not increase.
    """
    from naza import record

    try:
        run = record.load_run(run_dir)
    except record.RunDirError as exc:
        raise RunDirError(str(exc)) from None
    trace = run.trace
    csv_path = f"{run_dir}/walk.csv"
    n = len(trace["t_s"])
    if n == 0:
        raise RunDirError(f"{csv_path}: no samples (an empty trace)")
    if np.any(np.diff(trace["t_s"]) <= 0):
        raise RunDirError(f"{csv_path}: t_s does not increase")
    if "stance_w" in trace:
        stance, source = trace["stance_w"], "stance_w"
    else:
        stance, source = trace["contact"].astype(float), "contact"
    mode = tuple(trace["mode"].tolist()) if "mode" in trace else ("",) * n
    return RunRecord(run, stance, source, mode)
