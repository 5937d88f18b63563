"""References for stand-alone leg nodes: :class:`SineReference` (``naza node leg I --reference sine``).

A stand-alone leg node (:class:`comms.leg_node.LegNode` with a :class:`legs.controller.LegController`
of the default leg) takes its references from a function of plant time: this one holds every leg's
neutral pose plus a sine on one axis. The node commands are defined in :mod:`comms.node_cli` and run as
processes by ``python -m naza.node``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from comms.checks import check_finite
from legs.interfaces import AXES, LegReference


@dataclass(frozen=True)
class SineReference:
    """A ``reference_fn``: every leg holds its neutral pose plus a sine on one axis.

    ``pose(t) = neutral + amp sin(2 pi freq t + leg phase_per_leg)`` on ``axis``, with its
    exact derivative as the pose rate. ``amp = 0`` holds the neutral pose. The host node will
    replace this with the gait's foot trajectories.
    """

    neutral_pose: tuple[float, ...]
    """Neutral platform pose ``(6,)`` [m, m, m, rad, rad, rad] in the leg base frame N."""
    axis: str = "z"
    """Axis of the sine: x, y, z, roll, pitch or yaw."""
    amp: float = 0.0
    """Amplitude (m for x/y/z, rad for the angles)."""
    freq_hz: float = 1.0
    """Frequency (Hz)."""
    phase_per_leg_rad: float = 0.0
    """Phase offset between consecutive legs (rad)."""

    def __post_init__(self) -> None:
        if len(self.neutral_pose) != 6:
            raise ValueError(f"neutral_pose must hold 6 numbers, got {len(self.neutral_pose)}")
        if self.axis not in AXES:
            raise ValueError(f"axis must be one of {', '.join(AXES)}, got {self.axis!r}")
        for name in ("amp", "freq_hz", "phase_per_leg_rad"):
            check_finite(name, getattr(self, name))
        if self.freq_hz <= 0:
            raise ValueError(f"freq_hz must be > 0, got {self.freq_hz!r}")

    def __call__(self, t_s: float, leg: int) -> LegReference:
        """The reference of leg ``leg`` at plant time ``t_s`` (s)."""
        k = AXES.index(self.axis)
        w = 2.0 * math.pi * self.freq_hz
        arg = w * t_s + leg * self.phase_per_leg_rad
        pose = np.array(self.neutral_pose, dtype=float)
        rate = np.zeros(6)
        pose[k] += self.amp * math.sin(arg)
        rate[k] = self.amp * w * math.cos(arg)
        return LegReference(pose, rate)
