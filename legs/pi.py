"""PI velocity loop: the paper's baseline and a tuned variant.

Per actuator: f_i = f_ff,i + P e_i + I integral(e_i dt), e = y_r - ldot.
Units (the paper gives none; our reading, docs/leg-model.md): P in N/(m/s), I in N/m.
The paper's P = 25, I = 0.1 read this way give a velocity-loop bandwidth of about
P / m_eff ~ 25 rad/s, which matches the 16-25 ms delays of its Table 3 PI column.
The tuned PI adds the static gravity feedforward f_ff = J_p^-1 [-m g; 0] (the same model
knowledge the MPC has) and gains chosen by `naza leg-track --preset table3` sweeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legs.errors import ConfigError


@dataclass(frozen=True)
class PiConfig:
    """Gains of the PI velocity loop."""

    proportional_n_per_mps: float = 25.0
    """P gain, N of thrust per m/s of leg-velocity error (paper: 25)."""
    integral_n_per_m: float = 0.1
    """I gain, N of thrust per m of integrated velocity error (paper: 0.1)."""
    gravity_feedforward: bool = False
    """Add the static thrusts that hold the platform against gravity."""
    name: str = "pi"
    """Name reported in traces."""

    def __post_init__(self) -> None:
        for n in ("proportional_n_per_mps", "integral_n_per_m"):
            v = getattr(self, n)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"{n} must be a finite number >= 0, got {v!r}")


PAPER_PI = PiConfig()
"""The paper's gains P = 25, I = 0.1, no feedforward."""

TUNED_PI = PiConfig(proportional_n_per_mps=6000.0, integral_n_per_m=1.2e5, gravity_feedforward=True,
                    name="pi-tuned")
"""A PI tuned on the numpy plant: the best of a P x I/P grid (P 300..6000 N s/m, I/P 20..400 1/s)
on the Table 3 cases at 1 and 4 Hz (docs/leg-model.md). P is bounded by discrete stability:
P Ts / m_eff < 2 with the lightest effective actuator mass m_eff = 2.6 kg gives P < 10 400."""


class VelocityPi:
    """PI velocity loop with clamping anti-windup at the thrust limit.

    Args:
        config: gains.
        thrust_limit_n: symmetric thrust limit.
        sample_time_s: control period.
        n_actuators: actuators of the leg.
    """

    def __init__(self, config: PiConfig, thrust_limit_n: float, sample_time_s: float, n_actuators: int) -> None:
        self.config = config
        self.name = config.name
        self.thrust_limit_n = float(thrust_limit_n)
        self.sample_time_s = float(sample_time_s)
        self._n = n_actuators
        self.reset()

    def reset(self, thrust_n: np.ndarray | None = None) -> None:
        """Zero the integrator (thrust_n is accepted for protocol symmetry and ignored)."""
        del thrust_n
        self.integral_m = np.zeros(self._n)
        self.failures = 0
        self.cycles = 0

    def update(self, error_mps: np.ndarray, feedforward_n: np.ndarray) -> np.ndarray:
        """Thrust ``(6,)`` for the velocity error ``(6,)`` and a feedforward ``(6,)``."""
        cfg = self.config
        self.cycles += 1
        ff = feedforward_n if cfg.gravity_feedforward else 0.0
        trial = self.integral_m + error_mps * self.sample_time_s
        raw = ff + cfg.proportional_n_per_mps * error_mps + cfg.integral_n_per_m * trial
        lim = self.thrust_limit_n
        # clamping anti-windup: integrate only where the output is not saturated further
        saturated = (np.abs(raw) > lim) & (np.sign(raw) == np.sign(error_mps))
        self.integral_m = np.where(saturated, self.integral_m, trial)
        return np.clip(raw, -lim, lim)
