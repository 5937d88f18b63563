"""Single-leg tracking runs: the paper's tests (Table 2, Fig. 7, Table 3, the cycloid arch).

A :class:`TrackCase` names everything a run needs; :func:`run_case` closes the loop
``plant -> LegController -> plant`` on the plant's clock and returns a :class:`TrackResult`
with the trace (numpy arrays, one row per control tick) and the metrics of legs.metrics.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Callable

import numpy as np

from legs.config import CONTROL_PERIOD_S, LegConfig
from legs.controller import VELOCITY_LOOPS, ControllerConfig, LegController, PositionLoopConfig
from legs.errors import ConfigError
from legs.interfaces import AXES, LegPlant, LegReference
from legs.metrics import fit_sine, percentile_us, step_metrics
from legs.mpc import MpcConfig
from sim.summary import write_json

AXIS_COLUMNS: tuple[str, ...] = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
"""CSV names of the pose axes with their units."""
CONTROLLERS: tuple[str, ...] = VELOCITY_LOOPS
SIGNALS: tuple[str, ...] = ("sine", "step", "cycloid")
PLANTS: tuple[str, ...] = ("model", "pybullet")


@dataclass(frozen=True)
class TrackCase:
    """One single-leg tracking run."""

    name: str = "case"
    """Label in reports."""
    controller: str = "mpc"
    """Velocity loop: mpc, pi (paper gains) or pi-tuned."""
    signal: str = "sine"
    """sine (on one axis), step (leg-velocity step on all actuators) or cycloid (foot arch)."""
    axis: str = "pitch"
    """Axis of the sine."""
    amp: float = 0.0873
    """Sine amplitude (m or rad)."""
    freq_hz: float = 2.0
    """Sine frequency."""
    step_velocity_mps: float = 0.15
    """Leg-velocity step size (m/s)."""
    step_time_s: float = 0.005
    """When the step is applied (s)."""
    arch_width_m: float = 0.32
    """Cycloid arch width (stride)."""
    arch_height_m: float = 0.08
    """Cycloid arch height."""
    arch_period_s: float = 3.0
    """Time per arch."""
    duration_s: float = 2.0
    """Simulated time (s)."""
    plant: str = "model"
    """model (numpy rigid body) or pybullet (articulated leg)."""
    payload_kg: float = 0.0
    """Extra mass on the platform, unknown to the controller's model (kg)."""
    friction: bool = True
    """Actuator friction in the plant."""
    actuator_masses: bool = True
    """Cylinder and piston masses in the plant."""
    horizon: int = 5
    """MPC prediction horizon p."""
    control_horizon: int = 2
    """MPC control horizon m."""
    offset_free: bool = True
    """MPC disturbance estimate (False: the paper's MPC)."""
    model_actuator_masses: bool = True
    """The controller's model includes the lumped actuator masses (False: the paper's model)."""
    kp_per_s: float = 240.0
    """Position-loop gain (1/s)."""
    sample_time_s: float = CONTROL_PERIOD_S
    """Control period (s)."""
    settle_periods: float = 1.0
    """Sine periods dropped before the fit (at least one)."""
    sensors: str = "ideal"
    """Sensor profile of the leg (robot.sensors.PROFILES): ``realistic`` adds the encoders' resolution and
    noise, differentiated rates, the thrust delay and the cylinders' dynamics (docs/sensors.md)."""

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ConfigError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.signal not in SIGNALS:
            raise ConfigError(f"signal must be one of {SIGNALS}, got {self.signal!r}")
        if self.axis not in AXES:
            raise ConfigError(f"axis must be one of {AXES}, got {self.axis!r}")
        if self.plant not in PLANTS:
            raise ConfigError(f"plant must be one of {PLANTS}, got {self.plant!r}")
        from robot.sensors import PROFILES

        if self.sensors not in PROFILES:
            raise ConfigError(f"sensors must be one of {PROFILES}, got {self.sensors!r}")
        for name in ("duration_s", "freq_hz", "sample_time_s", "arch_period_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        for name in ("amp", "step_velocity_mps", "payload_kg", "arch_width_m", "arch_height_m", "kp_per_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ConfigError(f"{name} must be a finite number, got {v!r}")
        if self.payload_kg < 0:
            raise ConfigError(f"payload_kg must be >= 0, got {self.payload_kg}")
        if self.settle_periods < 1.0:
            raise ConfigError(
                f"settle_periods must be >= 1 (drop at least the first period), got {self.settle_periods}")
        if self.signal == "sine" and self.duration_s < (self.settle_periods + 1.0) / self.freq_hz:
            raise ConfigError(
                f"duration_s={self.duration_s} is too short for a sine fit at {self.freq_hz} Hz: need at least "
                f"{(self.settle_periods + 1.0) / self.freq_hz:.3f} s ({self.settle_periods:g} settling period(s) + 1)"
            )


# ------------------------------------------------------------------------------------------
# References
def cycloid_arch(t_s: float, width_m: float, height_m: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's plain cycloid arch in the leg's x-z plane (Fig. 9), as an offset from the start.

    x = W (phi - sin phi) / (2 pi) - W / 2, z = H (1 - cos phi) / 2, phi = 2 pi t / T,
    held at the end point after T. Returns (offset (3,), velocity (3,)).
    """
    tau = min(max(t_s, 0.0), period_s)
    phi = 2.0 * math.pi * tau / period_s
    dphi = 2.0 * math.pi / period_s if 0.0 <= t_s <= period_s else 0.0
    pos = np.array([width_m * (phi - math.sin(phi)) / (2 * math.pi) - 0.5 * width_m, 0.0,
                    0.5 * height_m * (1 - math.cos(phi))])
    vel = np.array([width_m * (1 - math.cos(phi)) / (2 * math.pi) * dphi, 0.0, 0.5 * height_m * math.sin(phi) * dphi])
    return pos, vel


def reference_at(case: TrackCase, neutral: np.ndarray, t_s: float) -> LegReference:
    """Desired platform motion of a case at time ``t_s``."""
    if case.signal == "sine":
        i = AXES.index(case.axis)
        w = 2 * math.pi * case.freq_hz
        pose = neutral.copy()
        rate = np.zeros(6)
        pose[i] += case.amp * math.sin(w * t_s)
        rate[i] = case.amp * w * math.cos(w * t_s)
        return LegReference(pose, rate)
    if case.signal == "cycloid":
        off, vel = cycloid_arch(t_s, case.arch_width_m, case.arch_height_m, case.arch_period_s)
        pose = neutral.copy()
        pose[:3] += off
        rate = np.zeros(6)
        rate[:3] = vel
        return LegReference(pose, rate)
    v = case.step_velocity_mps if t_s >= case.step_time_s else 0.0
    return LegReference(neutral.copy(), np.zeros(6), leg_velocity_mps=np.full(6, v))


# ------------------------------------------------------------------------------------------
def make_plant(case: TrackCase, leg: LegConfig) -> LegPlant:
    """Build the plant a case asks for, behind the sensor models of ``case.sensors`` when not ideal."""
    plant = _true_plant(case, leg)
    if case.sensors == "ideal":
        return plant
    from robot.sensing import SensingLegPlant

    return SensingLegPlant(plant, _sensor_config(case), leg.thrust_limit_n)  # type: ignore[return-value]


def _true_plant(case: TrackCase, leg: LegConfig) -> LegPlant:
    if case.plant == "model":
        from sim.leg_plant import LegPlantConfig, NumpyLegPlant

        return NumpyLegPlant(leg, LegPlantConfig(sample_time_s=case.sample_time_s, friction=case.friction,
                                                 actuator_masses=case.actuator_masses, payload_kg=case.payload_kg))
    from sim.pybullet_leg import PyBulletLegConfig, PyBulletLegPlant  # imported only when asked

    if not case.actuator_masses:
        raise ConfigError("the PyBullet leg always has its cylinders and pistons: actuator_masses=False "
                          "is only available on the model plant (--plant model)")

    return PyBulletLegPlant(leg, PyBulletLegConfig(sample_time_s=case.sample_time_s, friction=case.friction,
                                                   payload_kg=case.payload_kg))


def make_controller(case: TrackCase, leg: LegConfig) -> LegController:
    """Build the leg controller a case asks for."""
    cfg = ControllerConfig(
        sample_time_s=case.sample_time_s,
        velocity_loop=case.controller,
        position=PositionLoopConfig(kp_per_s=case.kp_per_s),
        mpc=MpcConfig(prediction_horizon=case.horizon, control_horizon=case.control_horizon,
                      disturbance_observer=case.offset_free),
        model_actuator_masses=case.model_actuator_masses,
        input_delay_ticks=_sensor_config(case).latency.leg_thrust_ticks,
    )
    return LegController(leg, cfg)


def _sensor_config(case: TrackCase) -> Any:
    from robot.sensors import SensorConfig

    return SensorConfig.preset(case.sensors)


@dataclass
class TrackResult:
    """Trace and metrics of one run (arrays: rows are ticks)."""

    case: TrackCase
    t_s: np.ndarray
    ref_pose: np.ndarray
    act_pose: np.ndarray
    lengths_m: np.ndarray
    rates_mps: np.ndarray
    length_ref_m: np.ndarray
    velocity_ref_mps: np.ndarray
    thrust_n: np.ndarray
    status: list[str]
    step_us: np.ndarray
    qp_iterations: np.ndarray
    fk_iterations: np.ndarray
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def t_reached_s(self) -> float:
        """Simulated time run (s): the ticks recorded times the control period."""
        return len(self.t_s) * self.case.sample_time_s

    def write_csv(self, path: str) -> None:
        """Write the trace: t_s, ref_/act_ per axis, per-actuator lengths, rates, thrusts, status."""
        n = self.lengths_m.shape[1]
        header = ["t_s"]
        header += [f"ref_{c}" for c in AXIS_COLUMNS] + [f"act_{c}" for c in AXIS_COLUMNS]
        header += [f"length_{i}_m" for i in range(n)] + [f"length_ref_{i}_m" for i in range(n)]
        header += [f"rate_{i}_mps" for i in range(n)] + [f"rate_ref_{i}_mps" for i in range(n)]
        header += [f"thrust_{i}_n" for i in range(n)] + ["status", "step_us", "qp_iterations", "fk_iterations"]
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for k in range(self.t_s.size):
                row = [f"{self.t_s[k]:.6f}"]
                row += [f"{v:.9g}" for v in self.ref_pose[k]] + [f"{v:.9g}" for v in self.act_pose[k]]
                for arr in (self.lengths_m, self.length_ref_m, self.rates_mps, self.velocity_ref_mps, self.thrust_n):
                    row += [f"{v:.9g}" for v in arr[k]]
                row += [self.status[k], f"{self.step_us[k]:.1f}", int(self.qp_iterations[k]),
                        int(self.fk_iterations[k])]
                w.writerow(row)


def validate_reference(case: TrackCase, leg: LegConfig, step_s: float = 0.005) -> None:
    """Check the whole reference against the leg's workspace before anything runs.

    Raises:
        WorkspaceError: naming the time, the actuator, the quantity and the limit.
    """
    from legs.errors import WorkspaceError
    from legs.kinematics import Kinematics

    kin = Kinematics(leg, "leg")
    neutral = leg.neutral_pose()
    for t in np.arange(0.0, case.duration_s + step_s, step_s):
        ref = reference_at(case, neutral, float(t))
        try:
            kin.inverse_checked(ref.pose)
        except WorkspaceError as exc:
            raise WorkspaceError(
                f"reference of case '{case.name}' at t={t:.3f} s leaves the workspace: {exc}") from None


class CaseEnded(Exception):
    """A case ended before its duration: a stop request (a signal) or an exception inside the run.

    Attributes:
        result: the case's ticks so far, with the metrics that could be computed from them.
        reason: ``SIGINT``, ``SIGTERM`` or ``error: <type>: <message>``.
    """

    def __init__(self, result: "TrackResult", reason: str) -> None:
        self.result = result
        self.reason = reason
        super().__init__(f"case {result.case.name!r} ended at t = {result.t_reached_s:.4f} s: {reason}")


def run_case(case: TrackCase, leg: LegConfig | None = None, progress: bool = False,
             on_tick: Callable[[int, int], None] | None = None, stop: Any = None) -> TrackResult:
    """Run one case and compute its metrics.

    Args:
        case: what to run.
        leg: leg configuration (default: the BIT-NAZA leg).
        progress: show a tqdm bar on stderr.
        on_tick: optional callback (tick, total) for other progress displays.
        stop: a :class:`sim.run_control.StopSignals` checked every tick (None: none).

    Raises:
        CaseEnded: a stop request, Ctrl-C or an exception inside the run ended the case early
            (its ``result`` holds the ticks run; the exception is its cause).
    """
    leg = leg or LegConfig()
    validate_reference(case, leg)
    plant = make_plant(case, leg)
    try:
        ctl = make_controller(case, leg)
        n_ticks = int(round(case.duration_s / case.sample_time_s))
        neutral = leg.neutral_pose()
        start = reference_at(case, neutral, 0.0)
        sensors = plant.reset(0.0, start.pose)
        ctl.reset(0.0, sensors)
        n = leg.n_actuators
        tr = {k: np.empty((n_ticks, 6)) for k in ("ref", "act")}
        arrs = {k: np.empty((n_ticks, n)) for k in ("l", "ld", "r", "rr", "f")}
        status: list[str] = []
        step_us = np.empty(n_ticks)
        qp_it = np.empty(n_ticks, dtype=int)
        fk_it = np.empty(n_ticks, dtype=int)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n_ticks, desc=case.name, unit="tick", leave=False, mininterval=0.5)
        try:
            _track_loop(case, ctl, plant, sensors, neutral, n_ticks, tr, arrs, status, step_us, qp_it, fk_it,
                               bar, on_tick, stop)
        except (KeyboardInterrupt, Exception) as exc:
            from sim.run_control import StopRequested

            if bar is not None:
                bar.close()
            done = len(status)
            reason = (exc.signal_name if isinstance(exc, StopRequested) else "SIGINT"
                      if isinstance(exc, KeyboardInterrupt) else f"error: {type(exc).__name__}: {exc}")
            result = TrackResult(case, np.arange(done) * case.sample_time_s, tr["ref"][:done], tr["act"][:done],
                                 arrs["l"][:done], arrs["r"][:done], arrs["ld"][:done], arrs["rr"][:done],
                                 arrs["f"][:done], status, step_us[:done], qp_it[:done], fk_it[:done])
            try:
                result.metrics = compute_metrics(result, ctl.failures)
            except (ValueError, IndexError, ArithmeticError):     # too few ticks for a figure (a fit, a step)
                result.metrics = {"case": case.name, "controller": case.controller, "signal": case.signal,
                                  "plant": case.plant}
            raise CaseEnded(result, reason) from exc
        if bar is not None:
            bar.close()
        result = TrackResult(case, np.arange(n_ticks) * case.sample_time_s, tr["ref"], tr["act"], arrs["l"],
                             arrs["r"], arrs["ld"], arrs["rr"], arrs["f"], status, step_us, qp_it, fk_it)
        result.metrics = compute_metrics(result, ctl.failures)
        return result
    finally:
        close = getattr(plant, "close", None)
        if close is not None:
            close()


def _track_loop(case: TrackCase, ctl: LegController, plant: LegPlant, sensors: Any, neutral: np.ndarray,
                n_ticks: int, tr: dict[str, np.ndarray], arrs: dict[str, np.ndarray], status: list[str],
                step_us: np.ndarray, qp_it: np.ndarray, fk_it: np.ndarray, bar: Any,
                on_tick: Callable[[int, int], None] | None, stop: Any) -> int:
    """The closed loop of :func:`run_case`: fills the arrays tick by tick, ``status`` last.

    The length of ``status`` counts the whole ticks.
    """
    for k in range(n_ticks):
        if stop is not None:
            stop.check()
        t = k * case.sample_time_s
        ref = reference_at(case, neutral, t)
        cmd = ctl.update(t, ref, sensors)
        tr["ref"][k] = ref.pose
        tr["act"][k] = sensors.true_pose if sensors.true_pose is not None else cmd.pose_estimate
        arrs["l"][k] = sensors.lengths_m
        arrs["r"][k] = sensors.rates_mps
        arrs["ld"][k] = cmd.length_ref_m
        arrs["rr"][k] = cmd.velocity_ref_mps
        arrs["f"][k] = cmd.thrust_n
        step_us[k] = cmd.solve_time_us
        qp_it[k] = cmd.qp_iterations
        fk_it[k] = cmd.fk_iterations
        status.append(cmd.status)
        sensors = plant.step(cmd.thrust_n)
        if bar is not None and k % 200 == 0:
            bar.update(min(200, n_ticks - k))
        if on_tick is not None:
            on_tick(k, n_ticks)
    return n_ticks


def compute_metrics(res: TrackResult, failures: int) -> dict[str, Any]:
    """The contract's metrics (SI units) computed from the trace."""
    case = res.case
    t = res.t_s
    nan = math.nan
    m: dict[str, Any] = {
        "case": case.name, "controller": case.controller, "signal": case.signal, "plant": case.plant,
        "delay_s": nan, "amplitude_error": nan, "rms_error": nan, "max_abs_error": nan,
        "force_min_n": nan, "force_max_n": nan, "rise_time_s": nan, "overshoot_pct": nan,
        "steady_state_error_pct": nan,
    }
    if case.signal == "sine":
        i = AXES.index(case.axis)
        window = t >= case.settle_periods / case.freq_hz
        fit = fit_sine(t[window], res.act_pose[window, i], case.freq_hz, case.amp)
        err = res.act_pose[window, i] - res.ref_pose[window, i]
        m.update(delay_s=fit.delay_s, amplitude_error=fit.amplitude_error,
                 rms_error=float(np.sqrt(np.mean(err**2))), max_abs_error=float(np.max(np.abs(err))))
    elif case.signal == "step":
        window = t >= case.step_time_s
        # each actuator's response; the worst of the six is reported
        rows = [step_metrics(t, res.rates_mps[:, j], case.step_velocity_mps, case.step_time_s)
                for j in range(res.rates_mps.shape[1])]
        m.update(rise_time_s=max(r.rise_time_s for r in rows), overshoot_pct=max(r.overshoot_pct for r in rows),
                 steady_state_error_pct=max((r.steady_state_error_pct for r in rows), key=abs))
        # rms and max velocity error over the steady-state window (the last 20 % after the step)
        tail_err = res.rates_mps[t >= t[-1] - 0.2 * (t[-1] - case.step_time_s)] - case.step_velocity_mps
        m.update(rms_error=float(np.sqrt(np.mean(tail_err**2))), max_abs_error=float(np.max(np.abs(tail_err))))
    else:
        window = t >= 0.0
        err = np.linalg.norm(res.act_pose[:, :3] - res.ref_pose[:, :3], axis=1)
        m.update(rms_error=float(np.sqrt(np.mean(err**2))), max_abs_error=float(np.max(err)))
    f = res.thrust_n[window]
    m.update(force_min_n=float(f.min()), force_max_n=float(f.max()))
    m.update(mpc_solve_us_median=percentile_us(res.step_us, 50), mpc_solve_us_p99=percentile_us(res.step_us, 99),
             qp_failures=int(failures), fallback_ticks=int(sum(1 for s in res.status if ":" in s)),
             qp_iterations_median=float(np.median(res.qp_iterations)),
             fk_iterations_max=int(np.max(res.fk_iterations)))
    return m


# ------------------------------------------------------------------------------------------
# Presets: the paper's cases, with its numbers beside ours
PAPER: dict[str, dict[str, float]] = {
    "table2 m=1": {"rise_time_s": 3.5e-3, "overshoot_pct": 0.0, "steady_state_error_pct": -6.0},
    "table2 m=2": {"rise_time_s": 0.5e-3, "overshoot_pct": 0.0, "steady_state_error_pct": -1.7},
    "table2 m=4": {"rise_time_s": 0.5e-3, "overshoot_pct": 0.0, "steady_state_error_pct": -1.7},
    "fig7": {"amplitude_error": 0.0004, "delay_s": 0.0005, "force_min_n": -15.0, "force_max_n": 40.0},
    "table3 1Hz mpc": {"delay_s": 0.0015, "amplitude_error": -0.0008},
    "table3 2Hz mpc": {"delay_s": 0.001, "amplitude_error": 0.0004},
    "table3 4Hz mpc": {"delay_s": 0.006, "amplitude_error": 0.0061},
    "table3 1Hz pi": {"delay_s": 0.025, "amplitude_error": -0.0074},
    "table3 2Hz pi": {"delay_s": 0.016, "amplitude_error": -0.0004},
    "table3 4Hz pi": {"delay_s": 0.022, "amplitude_error": 0.0189},
}
"""The paper's published figures (Table 2, Fig. 7, Table 3). Its Table 3 is an experiment
on the real leg; rows of ours come from the plant chosen. 'rise < 0.5 ms' is stored as 0.5 ms."""

PRESETS: tuple[str, ...] = ("table2", "fig7", "table3", "cycloid")


def preset_cases(preset: str, base: TrackCase, duration_s: float | None = None) -> list[TrackCase]:
    """The cases of a preset.

    Args:
        preset: table2, fig7, table3 or cycloid.
        base: carries the options the user set (plant, payload, friction...).
        duration_s: override of the preset's durations (a sine keeps at least the settling
            periods plus one period for its fit).
    """
    def sine_duration(freq_hz: float, default_s: float) -> float:
        need = (base.settle_periods + 1.0) / freq_hz
        return max(need, duration_s if duration_s is not None else default_s)

    if preset == "table2":
        out = []
        for m_ in (1, 2, 4):
            for off in (False, True):
                tag = "paper-mpc" if not off else "offset-free"
                out.append(replace(base, name=f"table2 m={m_} {tag}", controller="mpc", signal="step",
                                   horizon=5, control_horizon=m_, offset_free=off,
                                   model_actuator_masses=off and base.model_actuator_masses,
                                   duration_s=duration_s or 0.1))
        return out
    if preset == "fig7":
        return [replace(base, name="fig7", controller="mpc", signal="sine", axis="pitch", amp=0.15, freq_hz=2.0,
                        horizon=5, control_horizon=2, duration_s=sine_duration(2.0, 2.0))]
    if preset == "table3":
        return [replace(base, name=f"table3 {f:g}Hz {c}", controller=c, signal="sine", axis="pitch", amp=0.0873,
                        freq_hz=f, duration_s=sine_duration(f, 2.0))
                for f in (1.0, 2.0, 4.0) for c in CONTROLLERS]
    if preset == "cycloid":
        return [replace(base, name=f"cycloid {c}", controller=c, signal="cycloid",
                        duration_s=duration_s or base.arch_period_s)
                for c in CONTROLLERS]
    raise ConfigError(f"preset must be one of {PRESETS}, got {preset!r}")


def paper_value(case_name: str, key: str) -> float | None:
    """The paper's figure for a case and metric, if it printed one."""
    for prefix, vals in PAPER.items():
        if case_name.startswith(prefix) and key in vals:
            return vals[key]
        # our table3 pi-tuned rows compare with the paper's PI column
        if case_name.replace("pi-tuned", "pi").startswith(prefix) and key in vals:
            return vals[key]
    return None


def case_stem(case: TrackCase) -> str:
    """File name stem of a case's outputs (``table3_1Hz_mpc``)."""
    return case.name.replace(" ", "_").replace("=", "")


def write_case(res: TrackResult, out_dir: str) -> list[str]:
    """Write one case's CSV and PNG plot into ``out_dir`` (as soon as the case has run); return the paths."""
    os.makedirs(out_dir, exist_ok=True)
    stem = case_stem(res.case)
    csv_path = os.path.join(out_dir, f"{stem}.csv")
    res.write_csv(csv_path)
    paths = [csv_path]
    if res.t_s.size >= 2:
        paths.append(plot_result(res, os.path.join(out_dir, f"{stem}.png")))
    return paths


def write_summary(rows: list[dict[str, Any]], out_dir: str) -> str:
    """``summary.json``: one row per case (:func:`summary_row`, or :func:`pending_row` for one not run)."""
    return write_json(rows, os.path.join(out_dir, "summary.json"))


def pending_row(case: TrackCase, reason: str = "not run") -> dict[str, Any]:
    """The summary row of a case that did not run (yet)."""
    return {"case": case.name, "complete": False, "reason": reason, "t_reached_s": 0.0,
            "duration_planned_s": case.duration_s}


def write_outputs(results: list[TrackResult], out_dir: str) -> list[str]:
    """Write per-case CSV and PNG plots plus summary.json into ``out_dir``; return the paths."""
    paths = []
    for res in results:
        paths += write_case(res, out_dir)
    paths.append(write_summary([summary_row(r) for r in results], out_dir))
    return paths


def summary_row(res: TrackResult) -> dict[str, Any]:
    """Metrics of one run with the paper's values beside them (key ``paper``) and the case."""
    row = dict(res.metrics)
    paper = {k: v for k in row if (v := paper_value(res.case.name, k)) is not None}
    row["paper"] = paper
    complete = res.t_s.size == int(round(res.case.duration_s / res.case.sample_time_s))
    row.update(complete=complete, reason="finished" if complete else "stopped", t_reached_s=res.t_reached_s,
               duration_planned_s=res.case.duration_s)
    row["settings"] = {k: v for k, v in asdict(res.case).items() if k != "name"}
    return row


def plot_result(res: TrackResult, path: str) -> str:
    """Paper-style figure: desired vs actual, error, actuator forces."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    case = res.case
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=case.signal != "cycloid")
    t = res.t_s
    if case.signal == "sine":
        i = AXES.index(case.axis)
        unit = AXIS_COLUMNS[i].split("_")[1]
        axes[0].plot(t, res.ref_pose[:, i], "k--", label="desired")
        axes[0].plot(t, res.act_pose[:, i], "r", label="actual")
        axes[0].set_ylabel(f"{case.axis} ({unit})")
        axes[1].plot(t, res.act_pose[:, i] - res.ref_pose[:, i], "b")
        axes[1].set_ylabel(f"error ({unit})")
    elif case.signal == "step":
        axes[0].plot(t, res.velocity_ref_mps, "k--", lw=0.8)
        axes[0].plot(t, res.rates_mps, lw=1.0)
        axes[0].set_ylabel("leg velocity (m/s)")
        axes[1].plot(t, res.rates_mps - case.step_velocity_mps * (t >= case.step_time_s)[:, None])
        axes[1].set_ylabel("velocity error (m/s)")
    else:
        x0 = res.ref_pose[0, 0]
        axes[0].plot((res.ref_pose[:, 0] - x0) * 1e3, (res.ref_pose[:, 2] - res.ref_pose[0, 2]) * 1e3, "k--",
                     label="desired")
        axes[0].plot((res.act_pose[:, 0] - x0) * 1e3, (res.act_pose[:, 2] - res.ref_pose[0, 2]) * 1e3, "r",
                     label="actual")
        axes[0].set_xlabel("x (mm)")
        axes[0].set_ylabel("z (mm)")
        err = np.linalg.norm(res.act_pose[:, :3] - res.ref_pose[:, :3], axis=1)
        axes[1].plot(t, err * 1e3, "b")
        axes[1].set_ylabel("position error (mm)")
    axes[0].legend(loc="upper right") if case.signal != "step" else None
    axes[2].plot(t, res.thrust_n)
    axes[2].set_ylabel("thrust (N)")
    axes[2].set_xlabel("t (s)")
    for a in axes:
        a.grid(True, alpha=0.3)
    m = res.metrics
    fig.suptitle(f"{case.name} [{case.controller}, {case.plant}]  rms {m.get('rms_error', math.nan):.3g}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
