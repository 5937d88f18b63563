"""Fidelity figures of a physics profile from a run's trace: the swing loop's period-2 oscillation.

At one 0.5 ms physics step the swing foot's MPC and the constraint solver's response at the
actuators can form a period-2 oscillation (docs/robot.md): the thrusts alternate from one
control period to the next. :func:`nyquist_amplitude` measures the alternating part of a signal
sampled every control period: the second difference x[k+1] - 2 x[k] + x[k-1] of
c + A (-1)^k is -4 A (-1)^k, so (-1)^k times it over 4, averaged over a window, is the
amplitude A of the oscillation at the Nyquist frequency, while a smooth signal's second
difference (its acceleration times the period squared) and noise average out.
:func:`swing_oscillation` takes it of the thrusts and the foot positions of every leg in
swing (out of contact for the whole window).
"""

from __future__ import annotations

from typing import Any

import numpy as np

OSCILLATION_WINDOW = 16
"""Control periods per window of :func:`nyquist_amplitude` (8 ms at 0.5 ms)."""


def nyquist_amplitude(x: np.ndarray, window: int = OSCILLATION_WINDOW) -> np.ndarray:
    """Amplitude of the period-2 component of ``x`` ``(T, ...)``, per window start: ``(T - 1 - window, ...)``.

    Row j covers the second differences centred on samples j + 1 .. j + window.
    """
    x = np.asarray(x, dtype=float)
    if x.shape[0] < window + 2:
        raise ValueError(f"need at least window + 2 = {window + 2} samples, got {x.shape[0]}")
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    sign = np.where(np.arange(d2.shape[0]) % 2 == 0, 1.0, -1.0).reshape((-1,) + (1,) * (x.ndim - 1))
    c = np.cumsum(np.concatenate([np.zeros((1,) + d2.shape[1:]), d2 * sign / 4.0]), axis=0)
    return np.abs(c[window:] - c[:-window]) / window


def swing_oscillation(arrays: dict[str, np.ndarray], window: int = OSCILLATION_WINDOW) -> dict[str, Any]:
    """The period-2 amplitude of the swing legs' thrusts and foot positions over a trace.

    Args:
        arrays: a robot trace's arrays (``thrust_n`` and ``foot_act`` ``(T, n_legs, 6)``,
            ``contact`` ``(T, n_legs)``, ``t_s`` ``(T,)``).
        window: control periods per window.

    Returns:
        ``swing_windows`` (leg-windows counted), the largest and the 99th-percentile amplitude
        over swing windows of the thrust (``swing_osc_thrust_n_max``, ``_p99``; largest over the
        six actuators) and of the foot position (``swing_osc_foot_um_max``, ``_p99``; largest of
        x, y, z), and ``swing_osc_thrust_n_max_t_s``, where the largest thrust amplitude is.
    """
    contact = np.asarray(arrays["contact"], dtype=bool)
    thrust = nyquist_amplitude(arrays["thrust_n"], window).max(axis=2)             # (W, n_legs)
    foot = nyquist_amplitude(np.asarray(arrays["foot_act"])[:, :, :3], window).max(axis=2) * 1e6
    # a window is a swing window when the leg is out of contact at every sample it touches
    out_of_contact = np.cumsum(np.concatenate([np.zeros((1, contact.shape[1])), ~contact]), axis=0)
    span = window + 2
    swing = (out_of_contact[span:] - out_of_contact[:-span]) == span                 # (T - span + 1, n_legs)
    swing = swing[: thrust.shape[0]]
    out: dict[str, Any] = {"swing_windows": int(swing.sum())}
    if not swing.any():
        return out | {"swing_osc_thrust_n_max": None, "swing_osc_thrust_n_p99": None,
                      "swing_osc_foot_um_max": None, "swing_osc_foot_um_p99": None,
                      "swing_osc_thrust_n_max_t_s": None}
    masked = np.where(swing, thrust, -np.inf)
    j = int(np.unravel_index(np.argmax(masked), masked.shape)[0])
    return out | {
        "swing_osc_thrust_n_max": float(thrust[swing].max()),
        "swing_osc_thrust_n_p99": float(np.percentile(thrust[swing], 99)),
        "swing_osc_foot_um_max": float(foot[swing].max()),
        "swing_osc_foot_um_p99": float(np.percentile(foot[swing], 99)),
        "swing_osc_thrust_n_max_t_s": float(np.asarray(arrays["t_s"])[j + 1]),
    }


__all__ = ["OSCILLATION_WINDOW", "nyquist_amplitude", "swing_oscillation"]
