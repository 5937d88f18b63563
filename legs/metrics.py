"""Tracking metrics computed from traces, as the paper measures them (MODEL-NOTES).

Sine: after the transient, least-squares fit y = a sin(wt) + b cos(wt) + c at the input
frequency; amplitude error = hypot(a, b) - A_in; delay = phase lag / w (positive = lag).
Step: rise time 10-90 %, overshoot in %, steady-state relative error over the last 20 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SineFit:
    """Result of a sine fit.

    Attributes:
        amplitude: fitted amplitude hypot(a, b).
        phase_rad: fitted phase (output = amplitude sin(w t + phase) + offset).
        offset: fitted constant c.
        amplitude_error: amplitude - input amplitude.
        delay_s: (input phase - output phase) / w; positive when the output lags.
    """

    amplitude: float
    phase_rad: float
    offset: float
    amplitude_error: float
    delay_s: float


def fit_sine(t_s: np.ndarray, y: np.ndarray, freq_hz: float, amp_in: float, phase_in_rad: float = 0.0) -> SineFit:
    """Least-squares sine fit at a known frequency.

    Args:
        t_s: times ``(N,)``.
        y: samples ``(N,)``.
        freq_hz: input frequency.
        amp_in: input amplitude.
        phase_in_rad: input phase (input = amp_in sin(w t + phase_in)).
    """
    if freq_hz <= 0 or t_s.size < 4:
        raise ValueError(f"fit_sine needs freq_hz > 0 and >= 4 samples, got {freq_hz} and {t_s.size}")
    w = 2.0 * math.pi * freq_hz
    basis = np.column_stack([np.sin(w * t_s), np.cos(w * t_s), np.ones_like(t_s)])
    (a, b, c), *_ = np.linalg.lstsq(basis, y, rcond=None)
    amp = math.hypot(a, b)
    phase = math.atan2(b, a)
    lag = (phase_in_rad - phase + math.pi) % (2.0 * math.pi) - math.pi
    return SineFit(amp, phase, float(c), amp - amp_in, lag / w)


@dataclass(frozen=True)
class StepMetrics:
    """Step response figures.

    Attributes:
        rise_time_s: time from 10 % to 90 % of the final value.
        overshoot_pct: peak above the final value in % of the step.
        steady_state_error_pct: (mean of the last 20 % - target) / target in %.
    """

    rise_time_s: float
    overshoot_pct: float
    steady_state_error_pct: float


def step_metrics(t_s: np.ndarray, y: np.ndarray, target: float, t_step_s: float, y0: float = 0.0) -> StepMetrics:
    """Rise time (10-90 % of the target, from the step instant), overshoot, steady-state error.

    Args:
        t_s: times ``(N,)``.
        y: response ``(N,)``.
        target: commanded final value.
        t_step_s: when the step was applied.
        y0: initial value.
    """
    span = target - y0
    if span == 0:
        raise ValueError("step_metrics needs a non-zero step")
    after = t_s >= t_step_s
    tt, yy = t_s[after], (y[after] - y0) / span
    def first_cross(level: float) -> float:
        idx = np.flatnonzero(yy >= level)
        if idx.size == 0:
            return math.nan
        i = int(idx[0])
        if i == 0:
            return float(tt[0])
        # linear interpolation between samples
        f = (level - yy[i - 1]) / (yy[i] - yy[i - 1])
        return float(tt[i - 1] + f * (tt[i] - tt[i - 1]))
    rise = first_cross(0.9) - first_cross(0.1)
    n_tail = max(1, int(0.2 * tt.size))
    final = float(np.mean(yy[-n_tail:]))
    overshoot = max(0.0, float(np.max(yy)) - 1.0) * 100.0
    return StepMetrics(rise, overshoot, (final - 1.0) * 100.0)


def percentile_us(values: np.ndarray, q: float) -> float:
    """Percentile of timings, NaN for an empty array."""
    return float(np.percentile(values, q)) if values.size else math.nan
