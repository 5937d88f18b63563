"""The host's tuning: one frozen, typed config (a scenario's ``[host]`` table).

Every value is named with its unit. The defaults are the values the host has always used;
:class:`robot.host.HostController` takes one ``HostConfig`` and never changes it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from legs.errors import ConfigError, check_non_negative, check_positive, reject_unknown_keys


@dataclass(frozen=True)
class HostConfig:
    """Tuning of the host's standing, walking and wheel modes."""

    load_transfer_s: float = 0.1
    """Walking: time over which a leg gives up or takes its share of the load (s)."""
    clearance_m: float = 0.005
    """Walking: extra lift of a swing foot above the arch once it has handed over its load (m)."""
    clearance_s: float = 0.4
    """Walking: duration of the clearance rise and descent (s)."""
    neutral_tolerance_m: float = 1e-3
    """Walking: largest distance of a foot from the neutral stance a walk may start from (m)."""
    max_steer_rad: float = math.radians(25.0)
    """Largest foot yaw used to steer a wheel or twisted by a stance foot (rad; the leg reaches 30 deg)."""
    wheel_accel_mps2: float = 0.25
    """Wheels: ramp of the commanded speed (m/s^2): the hub motors never see a step."""
    curvature_rate_pmps: float = 0.2
    """Wheels: largest rate of the path curvature (1/m per s): the feet steer smoothly."""
    curvature_accel_pmps2: float = 0.4
    """Wheels: largest change of that rate (1/m per s^2): the S-curve of the steering."""
    level_gain_1ps: float = 2.0
    """Wheels: integral gain of the levelling loop (1/s): body roll/pitch driven to the command."""
    level_limit_rad: float = math.radians(5.0)
    """Wheels: largest roll or pitch correction of the levelling loop (rad)."""
    straighten_rate_radps: float = 0.1
    """Wheels: rate at which leftover foot yaw and the levelling correction return to 0 (rad/s)."""
    straighten_lift_mps: float = 0.01
    """Wheels: rate at which the load-sharing lift returns to 0 once the wheels have stopped (m/s)."""
    load_admittance_mpns: float = 1.5e-5
    """Wheels: load sharing, foot lift rate per newton of load above the static share (m/s/N)."""
    load_filter_s: float = 0.02
    """Wheels: time constant of the wheel-load filter ahead of the load sharing (s)."""
    max_lift_m: float = 0.08
    """Wheels: largest load-sharing offset of a foot (m), well within the legs' stroke."""
    hold_move_s: float = 1e-3
    """Duration of the posture blend that holds a pose (s): a mode change moves nothing."""
    statics_refresh_m_rad: float = 1e-3
    """The static ground reactions are solved again when the stance set changes or a body or foot
    coordinate moves by more than this (m for positions, rad for angles) since the last solve."""

    def __post_init__(self) -> None:
        for f in fields(self):
            check = check_non_negative if f.name == "clearance_m" else check_positive
            check(f"host.{f.name}", getattr(self, f.name))
        for name in ("max_steer_rad", "level_limit_rad"):
            value = getattr(self, name)
            if value >= math.pi / 2:
                raise ConfigError(f"host.{name} must be below pi/2 rad (90 deg), got {value!r} rad "
                                  f"({math.degrees(value):.1f} deg)")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> HostConfig:
        """Build from a ``[host]`` table; unknown keys are refused by name."""
        reject_unknown_keys(data, (f.name for f in fields(cls)), "host config")
        return cls(**data)
