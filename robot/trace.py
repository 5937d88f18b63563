"""The record of a robot run: one row per tick, from :class:`robot.tick.TickRecord` s, and its CSV.

The same trace comes out of every runner: ``sim.robot_run.RobotRun`` in process, and the plant
node of a distributed run (the host's decisions reach the plant in ``host_cmd``, the legs' solver
figures in ``leg_cmd``), so a distributed run needs no replay to be measured.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from typing import Any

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
        self.qp_path.append(np.array([qp_path(s) for s in out.status], dtype=np.int8))
        self.contact.append(after.contacts)
        self.contact_n.append(after.wheel_loads_n)
        self.stance_w.append(host.stance_w)
        self.mode.append(host.mode)

    def arrays(self) -> dict[str, np.ndarray]:
        """The trace as numpy arrays (``status`` stays a list of tuples)."""
        return {k: np.asarray(v) for k, v in self.__dict__.items() if k != "status"}


def write_trace_csv(a: dict[str, np.ndarray], path: str, every: int = 10,
                    status: Any = None) -> str:
    """CSV of a trace, every ``every``-th tick.

    Time, body pose / reference / twist, and per leg the foot reference and actual pose, the
    thrusts, the control step time and status (when recorded: ``step_us`` and ``status``) and
    the wheel contact.
    """
    n_legs, n_act = a["thrust_n"].shape[1:]
    solver = "step_us" in a and status is not None
    axes = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
    head = ["t_s", *BODY_COLUMNS, *(f"body_{c}_ref" for c in axes)]
    head += [f"body_{c}" for c in ("vx_mps", "vy_mps", "vz_mps", "wx_radps", "wy_radps", "wz_radps")]
    for i in range(n_legs):
        head += [f"leg{i}_ref_{c}" for c in axes] + [f"leg{i}_act_{c}" for c in axes]
        head += [f"leg{i}_thrust_{j}_n" for j in range(n_act)]
        head += ([f"leg{i}_step_us", f"leg{i}_status"] if solver else []) + [f"leg{i}_contact"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        for k in range(0, len(a["t_s"]), every):
            row: list[Any] = [f"{a['t_s'][k]:.4f}"]
            for name in ("body_pose", "body_ref", "body_twist"):
                row += [f"{v:.6g}" for v in a[name][k]]
            for i in range(n_legs):
                row += [f"{v:.6g}" for v in a["foot_ref"][k, i]] + [f"{v:.6g}" for v in a["foot_act"][k, i]]
                row += [f"{v:.5g}" for v in a["thrust_n"][k, i]]
                if solver:
                    row += [f"{a['step_us'][k, i]:.0f}", status[k][i]]  # type: ignore[index]
                row.append(int(a["contact"][k, i]))
            w.writerow(row)
    return path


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
