"""A recorded run as the replay needs it: :func:`load_run` reads a run directory.

A run directory (``naza walk --out DIR``) holds ``walk.csv`` (every ``record.csv_every``-th tick:
time, body pose and reference, every foot's reference and measured pose in its leg frame, thrusts,
wheel contacts; ``robot.trace.write_trace_csv``) and ``summary.json`` (the scenario's name, the
payload, the thrust limit). The CSV carries no stance weights: the replay's gait phase is the
wheels' ground contact there.
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robot.trace import BODY_COLUMNS

RUN_FILES: tuple[str, ...] = ("walk.csv", "summary.json")
"""The files a run directory must hold for the replay."""

_AXES = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")


class RunDirError(ValueError):
    """A run directory the replay cannot read (a missing file, a column missing from the CSV)."""


@dataclass(frozen=True)
class RunRecord:
    """A recorded run, rows are samples (see docs/conventions.md for the layouts).

    Attributes:
        run_dir: where it was read from.
        t_s: plant time ``(n,)`` (s).
        body_pose: body pose ``(n, 6)`` (world).
        body_ref: body pose reference ``(n, 6)``.
        foot_ref: foot references in leg frames ``(n, n_legs, 6)``.
        foot_act: measured feet in leg frames ``(n, n_legs, 6)``.
        thrust_n: thrusts ``(n, n_legs, n_actuators)`` (N).
        stance: per leg, 1 carrying, 0 swinging ``(n, n_legs)`` (the wheel contact where the record
            has no stance weights).
        stance_source: ``stance_w`` or ``contact``: what :attr:`stance` is.
        mode: the robot mode per sample (empty strings where not recorded).
        summary: the run's ``summary.json``.
    """

    run_dir: str
    t_s: np.ndarray
    body_pose: np.ndarray
    body_ref: np.ndarray
    foot_ref: np.ndarray
    foot_act: np.ndarray
    thrust_n: np.ndarray
    stance: np.ndarray
    stance_source: str
    mode: tuple[str, ...]
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def n_legs(self) -> int:
        """Number of legs."""
        return int(self.foot_act.shape[1])

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def index_at(self, t_s: float) -> int:
        """Index of the last sample at or before ``t_s`` (the first one before the start)."""
        return int(np.clip(np.searchsorted(self.t_s, t_s, side="right") - 1, 0, len(self) - 1))


def check_run_dir(run_dir: str) -> None:
    """Refuse a path that is not a run directory, naming what is missing.

    Raises:
        RunDirError: not a directory, or a file of :data:`RUN_FILES` missing.
    """
    if not os.path.isdir(run_dir):
        raise RunDirError(f"{run_dir}: no such run directory (naza walk --out DIR writes one)")
    for name in RUN_FILES:
        path = os.path.join(run_dir, name)
        if not os.path.isfile(path):
            raise RunDirError(f"{run_dir}: missing {name} (a run directory holds {', '.join(RUN_FILES)}; "
                              "naza walk --out DIR writes them)")


def load_run(run_dir: str) -> RunRecord:
    """Read a run directory (see the module docstring).

    Raises:
        RunDirError: a missing file, an empty or malformed CSV (naming the file and the column).
    """
    check_run_dir(run_dir)
    csv_path = os.path.join(run_dir, "walk.csv")
    with open(os.path.join(run_dir, "summary.json")) as fh:
        try:
            summary = json.load(fh)
        except json.JSONDecodeError as exc:
            raise RunDirError(f"{run_dir}/summary.json: not valid JSON: {exc}") from None
    with open(csv_path, newline="") as fh:
        reader = csv.reader(fh)
        head = next(reader, None)
        rows = list(reader)
    if not head or not rows:
        raise RunDirError(f"{csv_path}: no samples (an empty trace)")
    col = {name: k for k, name in enumerate(head)}
    n_legs = sum(1 for name in head if name.endswith("_contact") and name.startswith("leg"))
    n_act = sum(1 for name in head if name.startswith("leg0_thrust_"))
    if n_legs == 0 or n_act == 0:
        raise RunDirError(f"{csv_path}: no leg columns (leg<i>_contact, leg0_thrust_<j>_n)")

    def take(names: list[str]) -> np.ndarray:
        missing = [n for n in names if n not in col]
        if missing:
            raise RunDirError(f"{csv_path}: missing column {missing[0]}")
        idx = [col[n] for n in names]
        try:
            return np.array([[float(r[k]) if r[k] != "" else np.nan for k in idx] for r in rows], dtype=float)
        except (ValueError, IndexError) as exc:
            raise RunDirError(f"{csv_path}: a row that is not numbers in {names[0]}..: {exc}") from None

    n = len(rows)
    t = take(["t_s"])[:, 0]
    body = take(list(BODY_COLUMNS))
    body_ref = take([f"body_{c}_ref" for c in _AXES])
    foot_ref = take([f"leg{i}_ref_{c}" for i in range(n_legs) for c in _AXES]).reshape(n, n_legs, 6)
    foot_act = take([f"leg{i}_act_{c}" for i in range(n_legs) for c in _AXES]).reshape(n, n_legs, 6)
    thrust = take([f"leg{i}_thrust_{j}_n" for i in range(n_legs) for j in range(n_act)]).reshape(n, n_legs, n_act)
    if "leg0_stance_w" in col:
        stance, source = take([f"leg{i}_stance_w" for i in range(n_legs)]), "stance_w"
    else:
        stance, source = take([f"leg{i}_contact" for i in range(n_legs)]), "contact"
    mode = tuple(r[col["mode"]] for r in rows) if "mode" in col else ("",) * n
    if np.any(np.diff(t) <= 0):
        raise RunDirError(f"{csv_path}: t_s does not increase")
    return RunRecord(run_dir, t, body, body_ref, foot_ref, foot_act, thrust, stance, source, mode, summary)
