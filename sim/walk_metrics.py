"""The figures of a walk, computed from its trace chunk by chunk as the run goes.

:class:`WalkMetrics` takes the trace in chunks (:meth:`robot.trace.RobotTrace.drain`, or a whole
trace as one chunk) and keeps only running sums, maxima and the state a figure needs across a
chunk boundary (the open stance periods, the last sampled body position, the unwrapped yaw), so
a run of any length is measured in constant memory. :func:`trace_metrics` is the one-chunk
case, used by ``naza walk --distributed`` (its plant records the complete trace: the host's
references in ``host_cmd``, the legs' solver figures in ``leg_cmd``). The figures, and the trace
fields they read:

- ``distance_m`` (net horizontal displacement of ``body_pose``), ``path_length_m`` (sampled
  every 0.5 s), ``mean_speed_mps`` (path length over time in the steady part of the last motion
  command: after its ramp, the planner's ``twist_ramp_s`` or, on wheels, the speed and
  curvature ramps of the scenario's ``[host]`` table), ``expected_speed_mps`` (the command) and
  ``speed_error_pct``; the same for the yaw rate (``mean_yaw_rate_radps``,
  ``expected_yaw_rate_radps``);
- ``lateral_drift_m`` (offset of ``body_pose`` from ``body_ref`` across the planned heading, at
  the last tick whose ``mode`` is walking or wheel), ``heading_error_deg`` (largest yaw error
  against ``body_ref``);
- ``roll_max_deg``, ``pitch_max_deg`` and their RMS; ``roll_error_deg_max`` and
  ``pitch_error_deg_max`` (against ``body_ref``: what the host intends, which follows the
  ground where the gait adapts to it); ``height_error_mm_max`` (against
  ``body_ref``);
- ``swing_rms_mm`` / ``stance_rms_mm`` / ``swing_max_mm``: foot position tracking error
  (``foot_ref`` vs ``foot_act``, leg frames) over the ticks where ``stance_w`` is 0 (swing) or 1
  (full-load stance), all legs, plus per leg;
- ``stance_slip_mm_max``: over every full-load stance period of every foot outside wheel mode
  (wheels locked), the largest horizontal travel of the foot in the world (``body_pose`` and
  ``foot_act``) from where the period started;
- ``force_max_n`` (``thrust_n``) against ``force_limit_n``; ``qp_failures`` (leg control steps
  whose ``ok`` is false: a fallback); ``qp_dense_steps`` / ``qp_osqp_steps`` (leg MPC cycles
  answered by the QP's unconstrained minimiser, which met every bound, and those OSQP solved:
  ``qp_path``); ``deadline_misses``: leg control steps whose wall time
  ``step_us`` exceeded the control period (0.5 ms; wall time on this machine), of
  ``control_steps``; ``step_us_median`` (to :data:`STEP_US_BIN` us: a histogram, not the
  samples, is kept); ``closure_mm_max`` when the run sampled ``closure_m`` (in process);
- behind the robot's sensors (``[sensors]`` not ideal), added by :meth:`sim.walk.WalkRun.result`:
  ``sensors`` (the profile) and ``estimation`` (the state estimator's errors against the truth,
  RMS and max: :meth:`robot.estimation.EstimationLog.errors`); with the gait adaptation,
  ``touchdowns`` (early, late and missed: :meth:`robot.terrain_gait.TerrainAdaptiveHost.figures`);
- ``fell`` and ``fell_at_s`` (given by the runner: :class:`sim.walk.WalkRun` checks the body
  contact, or :func:`fell_from_trace`); ``rtf``: simulated over wall time; ``final_mode``.

Sums add the ticks one after the other (the same bits however the trace is cut into chunks), so
an RMS differs from a one-pass ``numpy.mean`` (pairwise sums) by round-off only (1e-15 relative);
maxima, counts and the sampled path are the same numbers. The path length sums a handful of
samples per chunk in order too.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from legs.mpc import QP_PATH_DENSE, QP_PATH_OSQP
from robot.host import RobotMode
from sim.scenario import Scenario

FALL_TILT_DEG = 30.0
"""Roll or pitch beyond which the robot counts as fallen (deg)."""
FALL_SINK_M = 0.2
"""Body this far below its reference counts as fallen (m)."""
PATH_SAMPLE_S = 0.5
"""The body path is sampled every this many seconds for its length (steps and sway averaged out)."""
STEP_US_BIN = 0.1
"""Resolution of the step-time histogram behind ``step_us_median`` (us)."""
STEP_US_TOP = 50_000.0
"""Step times above this (us) share the histogram's top bin."""


def _running_sum(total: Any, x: np.ndarray) -> Any:
    """``total`` plus the rows of ``x`` added one after the other (per column for a 2-D ``x``).

    Sequential addition (``numpy.cumsum``) gives the same bits however the ticks are cut into chunks,
    so a streamed run and a one-pass computation over its whole trace agree exactly.
    """
    if x.ndim == 1:
        return float(np.cumsum(np.concatenate([[total], x]))[-1])
    return np.cumsum(np.vstack([np.asarray(total)[None, :], x]), axis=0)[-1]


def fell_from_trace(arrays: dict[str, np.ndarray]) -> float | None:
    """First time the trace shows a fall by tilt or sink (a body contact is not in a plant trace)."""
    pose, ref = arrays["body_pose"], arrays["body_ref"]
    tilt = np.degrees(np.max(np.abs(pose[:, 3:5]), axis=1))
    bad = np.flatnonzero((tilt > FALL_TILT_DEG) | (ref[:, 2] - pose[:, 2] > FALL_SINK_M))
    return float(arrays["t_s"][bad[0]]) if bad.size else None


def feet_world_m(robot: Any, a: dict[str, np.ndarray]) -> np.ndarray:
    """World positions ``(ticks, n_legs, 3)`` of the actual feet (actual body pose, measured foot poses).

    ``robot.frames.foot_world_from_leg`` over a whole trace at once:
    p = p_body + R_body (hip_i + R_hip_i p_foot_leg), R = Rz(yaw) Ry(pitch) Rx(roll).
    """
    body, foot = a["body_pose"], a["foot_act"][:, :, :3]
    cr, sr = np.cos(body[:, 3]), np.sin(body[:, 3])
    cp, sp = np.cos(body[:, 4]), np.sin(body[:, 4])
    cy, sy = np.cos(body[:, 5]), np.sin(body[:, 5])
    r_b = np.stack([np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
                    np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
                    np.stack([-sp, cp * sr, cp * cr], axis=-1)], axis=1)          # (ticks, 3, 3)
    r_h = np.array([robot.hip_rotation(i) for i in range(robot.n_legs)])         # (legs, 3, 3)
    in_body = robot.hips_m()[None, :, :] + np.einsum("lij,tlj->tli", r_h, foot)
    return body[:, None, :3] + np.einsum("tij,tlj->tli", r_b, in_body)


class _PathLength:
    """Horizontal path length of the body, sampled every :data:`PATH_SAMPLE_S` from its first tick.

    The samples are the first ticks at or after ``t_first + k * PATH_SAMPLE_S`` (numpy's
    ``arange`` grid, so the same ticks as a one-pass ``searchsorted``), plus the last tick.
    """

    def __init__(self) -> None:
        self.t_first = math.nan
        self.t_last = math.nan
        self.ticks = 0
        self.length_m = 0.0
        self._used = 0           # grid points consumed
        self._last_idx = -1      # run-wide index of the last sampled tick
        self._last_xy = np.zeros(2)
        self._end_xy = np.zeros(2)

    def add(self, t: np.ndarray, xy: np.ndarray) -> None:
        if t.size == 0:
            return
        if self.ticks == 0:
            self.t_first = float(t[0])
        # the grid's values do not depend on its end; a point equal to this chunk's last t is sampled here
        grid = np.arange(self.t_first, float(t[-1]) + PATH_SAMPLE_S, PATH_SAMPLE_S)
        grid = grid[grid <= t[-1]]
        new = grid[self._used:]
        self._used = grid.size
        for j in np.searchsorted(t, new):
            idx = self.ticks + int(j)
            if idx > self._last_idx:
                if self._last_idx >= 0:
                    self.length_m += float(np.linalg.norm(xy[j] - self._last_xy))
                self._last_idx, self._last_xy = idx, xy[j].copy()
        self.ticks += t.size
        self.t_last = float(t[-1])
        self._end_xy = xy[-1].copy()

    def total_m(self) -> float:
        if self.ticks < 2:
            return 0.0
        end = self.length_m
        if self.ticks - 1 > self._last_idx:
            end += float(np.linalg.norm(self._end_xy - self._last_xy))
        return end


class _StanceSlip:
    """Per leg: the open full-load stance period (start position, length, largest travel), and the worst."""

    def __init__(self, n_legs: int) -> None:
        self.open = np.zeros(n_legs, dtype=bool)
        self.start_xy = np.zeros((n_legs, 2))
        self.length = np.zeros(n_legs, dtype=int)
        self.travel = np.zeros(n_legs)
        self.worst_m = 0.0
        self.periods = 0

    def _close(self, i: int) -> None:
        if self.length[i] >= 2:
            self.worst_m = max(self.worst_m, float(self.travel[i]))
            self.periods += 1
        self.open[i] = False

    def add(self, on: np.ndarray, feet_xy: np.ndarray) -> None:
        n = on.shape[0]
        for i in range(on.shape[1]):
            edges = np.flatnonzero(np.diff(np.concatenate([[0], on[:, i].astype(int), [0]])))
            if self.open[i] and (n == 0 or not on[0, i]):
                self._close(i)
            for s, e in zip(edges[::2], edges[1::2], strict=True):
                if s == 0 and self.open[i]:                      # the period goes on from the last chunk
                    travel = np.linalg.norm(feet_xy[s:e, i] - self.start_xy[i], axis=1)
                    self.travel[i] = max(self.travel[i], float(np.max(travel)))
                    self.length[i] += e - s
                else:
                    self.start_xy[i] = feet_xy[s, i]
                    travel = np.linalg.norm(feet_xy[s:e, i] - feet_xy[s, i], axis=1)
                    self.travel[i] = float(np.max(travel))
                    self.length[i] = e - s
                    self.open[i] = True
                if e < n:
                    self._close(i)

    def finish(self) -> tuple[float, int]:
        for i in np.flatnonzero(self.open):
            self._close(int(i))
        return self.worst_m * 1e3, self.periods


class WalkMetrics:
    """The walk's figures (module docstring), accumulated over trace chunks in constant memory.

    Args:
        scenario: the scenario run (its timeline sets the steady-speed window).
        sample_time_s: the control period (s).
    """

    def __init__(self, scenario: Scenario, sample_time_s: float) -> None:
        self.scenario = scenario
        self.dt = sample_time_s
        n_legs = scenario.robot.n_legs
        self.ticks = 0
        self._first_pose: np.ndarray | None = None
        self._last_pose = np.zeros(6)
        self._last_ref = np.zeros(6)
        self._going_pose: np.ndarray | None = None      # last tick walking or on wheels
        self._going_ref: np.ndarray | None = None
        self._last_mode = ""
        self._path = _PathLength()
        self._win_path = _PathLength()
        self._win_yaw_first = math.nan
        self._win_yaw_last = math.nan
        self._win_yaw_corr = 0.0
        self._max = {k: 0.0 for k in ("heading", "roll", "pitch", "roll_error", "pitch_error", "height", "force",
                                             "swing", "closure")}
        self._closure_n = 0
        self._closure_seen = False
        self._sq = {"roll": 0.0, "pitch": 0.0}
        self._swing_sq = np.zeros(n_legs)
        self._swing_n = np.zeros(n_legs, dtype=int)
        self._stance_sq = np.zeros(n_legs)
        self._stance_n = np.zeros(n_legs, dtype=int)
        self._leg_force = np.zeros(n_legs)
        self._slip = _StanceSlip(n_legs)
        self._solver = False
        self._qp_failures = 0
        self._qp_paths: dict[str, int] | None = None
        self._deadline = 0
        self._steps = 0
        self._hist = np.zeros(int(STEP_US_TOP / STEP_US_BIN) + 1, dtype=np.int64)
        self._window = self._steady_window()

    # ------------------------------------------------------------------------------
    def _steady_window(self) -> dict[str, Any] | None:
        """The last motion command's steady window (t0, t1 or None for the end) and its expected rates."""
        sc = self.scenario
        steps = sorted((s for s in sc.steps if s.action in ("walk", "twist", "wheel", "stop")), key=lambda s: s.t_s)
        moving = [k for k, s in enumerate(steps) if s.action != "stop"]
        if not moving:
            return None
        k = moving[-1]
        last = steps[k]
        prev = steps[k - 1] if k > 0 and steps[k - 1].action != "stop" else None

        def speed(s: Any) -> float:
            return 0.0 if s is None else math.hypot(s.number("vx_mps"), s.number("vy_mps"))

        def yaw_rate(s: Any) -> float:
            return 0.0 if s is None else s.number("yaw_rate_radps")

        expected, expected_yaw = speed(last), yaw_rate(last)
        if last.action == "wheel":
            def curvature(s: Any) -> float:
                return yaw_rate(s) / speed(s) if s is not None and speed(s) > 0 else 0.0

            dk = abs(curvature(last) - curvature(prev))
            ramp = (abs(expected - speed(prev)) / sc.host.wheel_accel_mps2
                    + (dk / sc.host.curvature_rate_pmps
                       + sc.host.curvature_rate_pmps / sc.host.curvature_accel_pmps2 if dk else 0.0))
        else:
            ramp = sc.gait.planner.twist_ramp_s
        return {"t0": last.t_s + ramp, "t1": steps[k + 1].t_s if k + 1 < len(steps) else None,
                "expected": expected, "expected_yaw": expected_yaw}

    def add(self, a: dict[str, np.ndarray]) -> None:
        """Take one chunk of the trace (the next ticks: :meth:`robot.trace.RobotTrace.drain`)."""
        t = np.asarray(a["t_s"], dtype=float)
        n = t.size
        if "closure_m" in a:
            self._closure_seen = True
            if np.size(a["closure_m"]):
                self._max["closure"] = max(self._max["closure"], float(np.max(a["closure_m"])))
                self._closure_n += int(np.size(a["closure_m"]))
        if n == 0:
            return
        pose, ref = a["body_pose"], a["body_ref"]
        mode = np.asarray(a["mode"])[:n]
        if self._first_pose is None:
            self._first_pose = pose[0].copy()
        self._last_pose, self._last_ref = pose[-1].copy(), ref[-1].copy()
        self._last_mode = str(mode[-1])
        going = np.flatnonzero((mode == RobotMode.WALKING.value) | (mode == RobotMode.WHEEL.value))
        if going.size:
            self._going_pose, self._going_ref = pose[going[-1]].copy(), ref[going[-1]].copy()
        self._path.add(t, pose[:, :2])
        self._add_window(t, pose)
        yaw_err = np.angle(np.exp(1j * (pose[:, 5] - ref[:, 5])))
        mx = self._max
        mx["heading"] = max(mx["heading"], float(np.max(np.abs(yaw_err))))
        mx["roll"] = max(mx["roll"], float(np.max(np.abs(pose[:, 3]))))
        mx["pitch"] = max(mx["pitch"], float(np.max(np.abs(pose[:, 4]))))
        for key, axis in (("roll_error", 3), ("pitch_error", 4)):      # against what the host intends
            wrapped = np.angle(np.exp(1j * (pose[:, axis] - ref[:, axis])))
            mx[key] = max(mx[key], float(np.max(np.abs(wrapped))))
        mx["height"] = max(mx["height"], float(np.max(np.abs(pose[:, 2] - ref[:, 2]))))
        self._sq["roll"] = _running_sum(self._sq["roll"], pose[:, 3] ** 2)
        self._sq["pitch"] = _running_sum(self._sq["pitch"], pose[:, 4] ** 2)
        # foot tracking
        w = np.asarray(a["stance_w"])[:n]
        foot_err = np.linalg.norm(a["foot_ref"][:n, :, :3] - a["foot_act"][:n, :, :3], axis=2)   # (n, legs)
        swing, stance = w <= 0.0, w >= 1.0
        self._swing_sq = _running_sum(self._swing_sq, np.where(swing, foot_err**2, 0.0))
        self._swing_n += np.sum(swing, axis=0)
        self._stance_sq = _running_sum(self._stance_sq, np.where(stance, foot_err**2, 0.0))
        self._stance_n += np.sum(stance, axis=0)
        if np.any(swing):
            mx["swing"] = max(mx["swing"], float(np.max(foot_err[swing])))
        thr = np.abs(a["thrust_n"])
        self._leg_force = np.maximum(self._leg_force, thr.reshape(n, thr.shape[1], -1).max(axis=(0, 2)))
        mx["force"] = max(mx["force"], float(np.max(thr)))
        held = mode != RobotMode.WHEEL.value
        self._slip.add((w >= 1.0) & held[:, None], feet_world_m(self.scenario.robot, a)[:, :, :2])
        if "ok" in a:                   # the legs' own records (NaN step times: commands that never came)
            self._solver = True
            step = np.asarray(a["step_us"], dtype=float)
            self._qp_failures += int(np.sum(~np.asarray(a["ok"], dtype=bool)))
            if "qp_path" in a:
                path = np.asarray(a["qp_path"])
                paths = self._qp_paths or {"dense": 0, "osqp": 0}
                paths["dense"] += int(np.sum(path == QP_PATH_DENSE))
                paths["osqp"] += int(np.sum(path == QP_PATH_OSQP))
                self._qp_paths = paths
            self._deadline += int(np.sum(step > self.dt * 1e6))
            finite = step[np.isfinite(step)]
            self._steps += finite.size
            bins = np.minimum(np.floor(np.maximum(finite, 0.0) / STEP_US_BIN), self._hist.size - 1).astype(np.int64)
            self._hist += np.bincount(bins, minlength=self._hist.size)
        self.ticks += n

    def _add_window(self, t: np.ndarray, pose: np.ndarray) -> None:
        win = self._window
        if win is None:
            return
        sel = t >= win["t0"]
        if win["t1"] is not None:
            sel &= t <= win["t1"]
        if not np.any(sel):
            return
        tw, yaw = t[sel], pose[sel, 5]
        self._win_path.add(tw, pose[sel, :2])
        if math.isnan(self._win_yaw_first):
            self._win_yaw_first = float(yaw[0])
            prev = yaw
        else:
            prev = np.concatenate([[self._win_yaw_last], yaw])
        # numpy.unwrap's correction, summed: unwrap(p)[-1] - unwrap(p)[0] = p[-1] + sum(corr) - p[0]
        dd = np.diff(prev)
        ddmod = np.mod(dd + np.pi, 2 * np.pi) - np.pi
        ddmod[(ddmod == -np.pi) & (dd > 0)] = np.pi
        corr = ddmod - dd
        corr[np.abs(dd) < np.pi] = 0.0
        self._win_yaw_corr += float(np.sum(corr))
        self._win_yaw_last = float(yaw[-1])

    def _step_us_median(self) -> float:
        if self._steps == 0:
            return math.nan
        cum = np.cumsum(self._hist)

        def at(rank: int) -> float:
            return (int(np.searchsorted(cum, rank, side="right")) + 0.5) * STEP_US_BIN

        return 0.5 * (at((self._steps - 1) // 2) + at(self._steps // 2))

    # ------------------------------------------------------------------------------
    def result(self, fell_at_s: float | None, wall_s: float) -> dict[str, Any]:
        """The figures of the ticks taken so far (the module docstring lists them)."""
        sc = self.scenario
        n, dt = self.ticks, self.dt
        if n == 0 or self._first_pose is None:
            raise ValueError("WalkMetrics: no tick recorded yet")
        out: dict[str, Any] = {"scenario": sc.name, "duration_s": n * dt, "payload_kg": sc.robot.payload_kg}
        out.update(sc.world.physics_summary())
        disp = self._last_pose[:2] - self._first_pose[:2]
        out["distance_m"] = float(np.hypot(*disp))
        out["path_length_m"] = self._path.total_m()
        win = self._window
        expected = expected_yaw = mean_speed = mean_yaw = math.nan
        if win is not None:
            expected, expected_yaw = win["expected"], win["expected_yaw"]
            t1 = win["t1"] if win["t1"] is not None else self._path.t_last
            wp = self._win_path
            if wp.ticks > 1 and t1 - win["t0"] > 1.0:
                span = wp.t_last - wp.t_first
                mean_speed = wp.total_m() / span
                mean_yaw = float((self._win_yaw_last + self._win_yaw_corr) - self._win_yaw_first) / span
        out["mean_speed_mps"] = mean_speed
        out["expected_speed_mps"] = expected
        out["mean_yaw_rate_radps"] = mean_yaw
        out["expected_yaw_rate_radps"] = expected_yaw
        out["speed_error_pct"] = (100.0 * (mean_speed - expected) / expected
                                  if expected and math.isfinite(mean_speed) else math.nan)
        # drift across the planned heading, at the last tick the robot was still walking or rolling
        # (once it stands after a stop, the host anchors its reference on the measured body)
        pose_k = self._going_pose if self._going_pose is not None else self._last_pose
        ref_k = self._going_ref if self._going_ref is not None else self._last_ref
        err = pose_k[:2] - ref_k[:2]
        yaw_ref = ref_k[5]
        out["lateral_drift_m"] = float(abs(-math.sin(yaw_ref) * err[0] + math.cos(yaw_ref) * err[1]))
        out["lateral_drift_pct"] = (100.0 * out["lateral_drift_m"] / out["distance_m"]
                                    if out["distance_m"] > 0.05 else math.nan)
        mx = self._max
        out["heading_error_deg"] = math.degrees(mx["heading"])
        out["roll_max_deg"] = math.degrees(mx["roll"])
        out["pitch_max_deg"] = math.degrees(mx["pitch"])
        out["roll_error_deg_max"] = math.degrees(mx["roll_error"])
        out["pitch_error_deg_max"] = math.degrees(mx["pitch_error"])
        out["roll_rms_deg"] = math.degrees(math.sqrt(self._sq["roll"] / n))
        out["pitch_rms_deg"] = math.degrees(math.sqrt(self._sq["pitch"] / n))
        out["height_error_mm_max"] = mx["height"] * 1e3

        def rms(sq: float, count: int) -> float:
            return math.sqrt(sq / count) * 1e3 if count else math.nan

        out["swing_rms_mm"] = rms(float(self._swing_sq.sum()), int(self._swing_n.sum()))
        out["stance_rms_mm"] = rms(float(self._stance_sq.sum()), int(self._stance_n.sum()))
        out["swing_max_mm"] = mx["swing"] * 1e3 if self._swing_n.sum() else math.nan
        out["per_leg"] = [{"leg": i, "swing_rms_mm": rms(float(self._swing_sq[i]), int(self._swing_n[i])),
                           "stance_rms_mm": rms(float(self._stance_sq[i]), int(self._stance_n[i])),
                           "force_max_n": float(self._leg_force[i])} for i in range(self._leg_force.size)]
        # finish a copy: more chunks may come
        out["stance_slip_mm_max"], out["stance_periods"] = copy.deepcopy(self._slip).finish()
        out["force_max_n"] = mx["force"]
        out["force_limit_n"] = sc.robot.leg.thrust_limit_n
        if self._solver:
            out["qp_failures"] = self._qp_failures
            if self._qp_paths is not None:
                out["qp_dense_steps"] = self._qp_paths["dense"]
                out["qp_osqp_steps"] = self._qp_paths["osqp"]
            out["deadline_misses"] = self._deadline
            out["control_steps"] = self._steps
            out["step_us_median"] = self._step_us_median()
        if self._closure_seen:
            out["closure_mm_max"] = mx["closure"] * 1e3 if self._closure_n else math.nan
        out["fell"] = fell_at_s is not None
        out["fell_at_s"] = fell_at_s
        out["rtf"] = n * dt / wall_s if wall_s > 0 else math.nan
        out["final_mode"] = self._last_mode
        return out


def trace_metrics(sc: Scenario, a: dict[str, np.ndarray], fell_at_s: float | None, wall_s: float,
                  dt: float) -> dict[str, Any]:
    """The walk's figures from a whole trace's arrays (one chunk of :class:`WalkMetrics`)."""
    m = WalkMetrics(sc, dt)
    m.add(a)
    return m.result(fell_at_s, wall_s)
