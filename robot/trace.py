"""The record of a robot run: one row per tick, from :class:`robot.tick.TickRecord` s, and its CSV.

The same trace comes out of every runner: ``sim.robot_run.RobotRun`` in process, and the plant
node of a distributed run (the host's decisions reach the plant in ``host_cmd``, the legs' solver
figures in ``leg_cmd``), so a distributed run needs no replay to be measured.

A long run need not hold its trace: :meth:`RobotTrace.drain` hands over the ticks recorded so far
as arrays (a chunk) and forgets them, :class:`TraceCsvWriter` appends chunks to the CSV as the run
goes, and :func:`read_trace_csv` reads the CSV back (``load_run`` of a run directory uses it).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from legs.mpc import qp_path
from robot.tick import TickRecord

BODY_COLUMNS = ("body_x_m", "body_y_m", "body_z_m", "body_roll_rad", "body_pitch_rad", "body_yaw_rad")
"""CSV names of the body pose columns."""


@dataclass
class RobotTrace:
    """Per-tick records of a run (rows are ticks), appended from :class:`robot.tick.TickRecord` s.

    ``body_pose``, ``body_twist``, ``contact`` and ``contact_n`` are the plant's state after the
    tick's advance; ``foot_act`` the feet's true poses (leg frames) the tick read; ``body_ref``,
    ``foot_ref``, ``stance_w`` and ``mode`` the host's decisions; ``thrust_n``, ``step_us``, ``ok``,
    ``status`` and ``missed`` the legs' commands, ``qp_path`` which solver answered each leg
    (:func:`legs.mpc.qp_path` of its status: 1 the dense path, 2 OSQP, 0 no QP).
    """

    t_s: list[float] = field(default_factory=list)
    body_pose: list[np.ndarray] = field(default_factory=list)
    body_twist: list[np.ndarray] = field(default_factory=list)
    body_ref: list[np.ndarray] = field(default_factory=list)
    foot_ref: list[np.ndarray] = field(default_factory=list)
    foot_act: list[np.ndarray] = field(default_factory=list)
    thrust_n: list[np.ndarray] = field(default_factory=list)
    step_us: list[np.ndarray] = field(default_factory=list)
    ok: list[np.ndarray] = field(default_factory=list)
    missed: list[np.ndarray] = field(default_factory=list)
    contact: list[np.ndarray] = field(default_factory=list)
    contact_n: list[np.ndarray] = field(default_factory=list)
    stance_w: list[np.ndarray] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    closure_m: list[float] = field(default_factory=list)
    status: list[tuple[str, ...]] = field(default_factory=list)
    qp_path: list[np.ndarray] = field(default_factory=list)

    def append(self, rec: TickRecord) -> None:
        """Record one tick of a robot with a host and a body."""
        out, after, host = rec.out, rec.after, rec.out.host
        if after is None or host is None:
            raise ValueError(f"tick {rec.tick}: a robot trace needs a plant with a body and a host")
        self.t_s.append(rec.t_s)
        self.body_pose.append(after.body_pose)
        self.body_twist.append(after.body_twist)
        self.body_ref.append(host.body_ref)
        self.foot_ref.append(np.array([r.pose for r in host.targets]))
        self.foot_act.append(np.array([s.true_pose for s in rec.sensors]))
        self.thrust_n.append(out.thrust_n)
        self.step_us.append(out.solve_us)
        self.ok.append(out.ok)
        self.missed.append(out.missed)
        self.status.append(out.status)
        self.qp_path.append(_qp_paths(out.status))
        self.contact.append(after.contacts)
        self.contact_n.append(after.wheel_loads_n)
        self.stance_w.append(host.stance_w)
        self.mode.append(host.mode)

    def arrays(self) -> dict[str, np.ndarray]:
        """The trace as numpy arrays (``status`` stays a list of tuples)."""
        return {k: np.asarray(v) for k, v in self.__dict__.items() if k != "status"}

    def since(self, tick: int, closure: int = 0) -> dict[str, np.ndarray]:
        """Arrays of the ticks from index ``tick`` on, ``status`` included as ``(ticks, n_legs)`` str.

        ``closure_m`` (sampled, not per tick) from index ``closure`` on. Every per-tick field is cut
        to the ticks whose record is complete (an exception inside :meth:`append` can leave some
        fields one tick longer).
        """
        lists = {k: v for k, v in self.__dict__.items() if isinstance(v, list)}
        n = min(len(v) for k, v in lists.items() if k != "closure_m")
        out = {k: np.asarray(v[closure:] if k == "closure_m" else v[tick:n]) for k, v in lists.items()
               if k != "status"}
        status = self.status[tick:n]
        out["status"] = np.asarray(status, dtype=str) if status else np.empty((0, 0), dtype=str)
        return out

    def drain(self) -> dict[str, np.ndarray]:
        """The ticks recorded since the last drain (:meth:`since` 0), and forget them: the trace is empty after."""
        out = self.since(0, 0)
        for v in self.__dict__.values():
            if isinstance(v, list):
                v.clear()
        return out


_QP_PATHS: dict[tuple[str, ...], np.ndarray] = {}
"""The qp_path row of every status tuple seen so far (read-only arrays; the statuses are few)."""
_QP_PATHS_MAX = 4096
"""Entries kept at most (a run whose statuses vary more recomputes the rest)."""


def _qp_paths(status: tuple[str, ...]) -> np.ndarray:
    """Per leg, :func:`legs.mpc.qp_path` of its status ``(n_legs,)`` int8 (shared read-only rows)."""
    row = _QP_PATHS.get(status)
    if row is None:
        row = np.array([qp_path(s) for s in status], dtype=np.int8)
        row.flags.writeable = False
        if len(_QP_PATHS) < _QP_PATHS_MAX:
            _QP_PATHS[status] = row
    return row


AXIS_SUFFIXES = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
"""Column suffixes of the six pose axes."""
TWIST_COLUMNS = tuple(f"body_{c}" for c in ("vx_mps", "vy_mps", "vz_mps", "wx_radps", "wy_radps", "wz_radps"))
"""CSV names of the body twist columns."""


def trace_csv_header(n_legs: int, n_actuators: int, solver: bool = True, gait: bool = True) -> list[str]:
    """The columns of a trace CSV.

    ``t_s``, the body pose, its reference and twist, then per leg the foot reference and actual
    pose (leg frame), the thrusts, the control step time and status (``solver``) and the wheel
    contact; with ``gait``, the robot mode and every leg's stance weight at the end.
    """
    head = ["t_s", *BODY_COLUMNS, *(f"body_{c}_ref" for c in AXIS_SUFFIXES), *TWIST_COLUMNS]
    for i in range(n_legs):
        head += [f"leg{i}_ref_{c}" for c in AXIS_SUFFIXES] + [f"leg{i}_act_{c}" for c in AXIS_SUFFIXES]
        head += [f"leg{i}_thrust_{j}_n" for j in range(n_actuators)]
        head += ([f"leg{i}_step_us", f"leg{i}_status"] if solver else []) + [f"leg{i}_contact"]
    if gait:
        head += ["mode", *(f"leg{i}_stance_w" for i in range(n_legs))]
    return head


class TraceCsvWriter:
    """Appends trace chunks to a CSV as a run goes: every ``every``-th tick of the run, flushed per chunk.

    Args:
        path: the CSV file (created, or truncated).
        n_legs: legs of the robot.
        n_actuators: actuators per leg.
        every: write ticks whose run-wide index is a multiple of this.
        solver: write the step time and status columns (the chunks carry ``step_us`` and ``status``).
        gait: write the mode and stance weight columns (the chunks carry ``mode`` and ``stance_w``).
    """

    def __init__(self, path: str, n_legs: int, n_actuators: int, every: int = 10, solver: bool = True,
                 gait: bool = True) -> None:
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.path = path
        self.every = every
        self.solver = solver
        self.gait = gait
        self.n_legs = n_legs
        self.rows = 0
        """Rows written so far."""
        self.ticks = 0
        """Ticks seen so far (the run-wide index of the next chunk's first tick)."""
        self._fh: IO[str] | None = open(path, "w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow(trace_csv_header(n_legs, n_actuators, solver, gait))
        self._fh.flush()

    def write(self, a: dict[str, Any], status: Any = None) -> int:
        """Append the rows of one chunk (``a`` as :meth:`RobotTrace.drain` gives it); returns rows written.

        ``status`` per tick and leg defaults to ``a["status"]``.
        """
        if self._fh is None:
            raise ValueError(f"{self.path}: the CSV writer is closed")
        status = a.get("status") if status is None else status
        n = len(a["t_s"])
        first = (-self.ticks) % self.every
        w, n_legs = self._w, self.n_legs
        for k in range(first, n, self.every):
            row: list[Any] = [f"{a['t_s'][k]:.4f}"]
            for name in ("body_pose", "body_ref", "body_twist"):
                row += [f"{v:.6g}" for v in a[name][k]]
            for i in range(n_legs):
                row += [f"{v:.6g}" for v in a["foot_ref"][k, i]] + [f"{v:.6g}" for v in a["foot_act"][k, i]]
                row += [f"{v:.5g}" for v in a["thrust_n"][k, i]]
                if self.solver:
                    row += [f"{a['step_us'][k, i]:.0f}", status[k][i]]
                row.append(int(a["contact"][k, i]))
            if self.gait:
                row.append(str(a["mode"][k]))
                row += [f"{v:.4g}" for v in a["stance_w"][k]]
            w.writerow(row)
            self.rows += 1
        self.ticks += n
        self._fh.flush()
        return len(range(first, n, self.every))

    def close(self) -> None:
        """Flush and close the file (again: nothing)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def write_trace_csv(a: dict[str, np.ndarray], path: str, every: int = 10,
                    status: Any = None) -> str:
    """CSV of a whole trace, every ``every``-th tick (columns: :func:`trace_csv_header`).

    Time, body pose / reference / twist, and per leg the foot reference and actual pose, the
    thrusts, the control step time and status (when recorded: ``step_us`` and ``status``) and
    the wheel contact; the mode and stance weights when the trace has them.
    """
    n_legs, n_act = a["thrust_n"].shape[1:]
    solver = "step_us" in a and status is not None
    writer = TraceCsvWriter(path, n_legs, n_act, every, solver, gait="mode" in a and "stance_w" in a)
    try:
        writer.write(a, status)
    finally:
        writer.close()
    return path


class TraceFileError(FileNotFoundError):
    """A trace file is missing or not a trace CSV; the message names the file and what is wrong."""


def read_trace_csv(path: str) -> dict[str, np.ndarray]:
    """A trace CSV (:class:`TraceCsvWriter`) back as arrays: the rows that were written.

    Returns:
        ``t_s`` (rows,), ``body_pose``, ``body_ref``, ``body_twist`` (rows, 6), ``foot_ref`` and
        ``foot_act`` (rows, n_legs, 6), ``thrust_n`` (rows, n_legs, n_actuators), ``contact``
        (rows, n_legs) bool, and when written ``step_us`` (rows, n_legs), ``status`` (rows, n_legs)
        str, ``mode`` (rows,) str, ``stance_w`` (rows, n_legs). A row cut short (a run killed
        mid-write) is dropped.

    Raises:
        TraceFileError: no such file, or its header is not a trace's (names the file and the column).
    """
    if not os.path.isfile(path):
        raise TraceFileError(f"{path}: no such file")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0][:7] != ["t_s", *BODY_COLUMNS]:
        raise TraceFileError(f"{path}: not a trace CSV (its header does not start with t_s, {BODY_COLUMNS[0]}, ...)")
    head = rows[0]
    body = [r for r in rows[1:] if len(r) == len(head)]
    col = {name: j for j, name in enumerate(head)}
    n_legs = sum(1 for name in head if name.endswith("_contact"))
    n_act = sum(1 for name in head if name.startswith("leg0_thrust_"))
    if n_legs == 0 or n_act == 0:
        raise TraceFileError(f"{path}: not a trace CSV (no leg0_thrust_0_n or leg0_contact column)")
    table = np.array(body, dtype=object).reshape(len(body), len(head))

    def num(names: list[str], shape: tuple[int, ...]) -> np.ndarray:
        return table[:, [col[c] for c in names]].astype(float).reshape((len(body), *shape))

    out: dict[str, np.ndarray] = {"t_s": num(["t_s"], ()),
                                  "body_pose": num(list(BODY_COLUMNS), (6,)),
                                  "body_ref": num([f"body_{c}_ref" for c in AXIS_SUFFIXES], (6,)),
                                  "body_twist": num(list(TWIST_COLUMNS), (6,))}
    legs = range(n_legs)
    out["foot_ref"] = num([f"leg{i}_ref_{c}" for i in legs for c in AXIS_SUFFIXES], (n_legs, 6))
    out["foot_act"] = num([f"leg{i}_act_{c}" for i in legs for c in AXIS_SUFFIXES], (n_legs, 6))
    out["thrust_n"] = num([f"leg{i}_thrust_{j}_n" for i in legs for j in range(n_act)], (n_legs, n_act))
    out["contact"] = num([f"leg{i}_contact" for i in legs], (n_legs,)) > 0.5
    if "leg0_step_us" in col:
        out["step_us"] = num([f"leg{i}_step_us" for i in legs], (n_legs,))
        out["status"] = table[:, [col[f"leg{i}_status"] for i in legs]].astype(str)
    if "mode" in col:
        out["mode"] = table[:, col["mode"]].astype(str)
        out["stance_w"] = num([f"leg{i}_stance_w" for i in legs], (n_legs,))
    return out


DETERMINISTIC_FIELDS: tuple[str, ...] = ("t_s", "body_pose", "body_twist", "body_ref", "foot_ref", "foot_act",
                                         "thrust_n", "ok", "missed", "contact", "contact_n", "stance_w",
                                         "qp_path")
"""The numeric :class:`RobotTrace` fields that two runs of the same scenario must share bit for bit
(``step_us`` is wall time; ``closure_m`` is sampled by the in-process runner only)."""


def trace_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray],
                     fields: tuple[str, ...] = DETERMINISTIC_FIELDS) -> dict[str, float]:
    """Largest absolute difference per field over two traces' ticks (booleans count as 0/1; NaN equal to NaN).

    Raises:
        ValueError: the traces hold different numbers of ticks.
    """
    na, nb = len(a["t_s"]), len(b["t_s"])
    if na != nb:
        raise ValueError(f"traces differ in length: {na} vs {nb} ticks")
    out = {}
    for name in fields:
        x, y = np.asarray(a[name], dtype=float), np.asarray(b[name], dtype=float)
        d = np.abs(x - y)
        d[np.isnan(x) & np.isnan(y)] = 0.0  # both unknown (e.g. a reference before the host's first answer)
        d[np.isnan(d)] = np.inf  # one unknown, the other not
        out[name] = float(d.max()) if d.size else 0.0
    return out
