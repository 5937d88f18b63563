"""The BIT-NAZA robot model: body, six Stewart legs placed around it, wheels, payload.

Body frame: origin at the body's geometric centre, x forward, y left, z up. Each leg's base
frame N_i sits under the body at ``hip_positions_m[i]`` (body frame), rotated by
``hip_yaw_rad[i]`` about z; inside N_i the leg is exactly :class:`legs.config.LegConfig`'s
(platform hanging at z = -0.976 m). Legs are numbered counter-clockwise from the front left
(docs/robot.md): 0 front-left, 1 middle-left, 2 rear-left, 3 rear-right, 4 middle-right,
5 front-right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from legs.config import GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError, check_non_negative, check_positive, reject_unknown_keys
from legs.rotation import rpy_to_matrix

LEG_NAMES: tuple[str, ...] = ("front-left", "middle-left", "rear-left", "rear-right", "middle-right", "front-right")
"""Names of the default six legs, index = leg number."""


def _default_hips() -> tuple[tuple[float, float, float], ...]:
    # body-frame hip positions (m): three per side, the middle pair further out (a hexagon)
    return ((0.80, 0.55, -0.10), (0.0, 0.70, -0.10), (-0.80, 0.55, -0.10),
            (-0.80, -0.55, -0.10), (0.0, -0.70, -0.10), (0.80, -0.55, -0.10))


@dataclass(frozen=True)
class RobotConfig:
    """Body, leg placement, wheels and payload of the robot."""

    leg: LegConfig = field(default_factory=LegConfig)
    """The Stewart leg (the same config for all legs: one source of truth)."""
    hip_positions_m: tuple[tuple[float, float, float], ...] = field(default_factory=_default_hips)
    """Leg base-frame origins in the body frame, one per leg (m)."""
    hip_yaw_rad: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    """Yaw of each leg base frame about the body z axis (rad)."""
    body_mass_kg: float = 250.0
    """Body mass without legs and payload (chosen: frame, batteries, electronics)."""
    body_size_m: tuple[float, float, float] = (2.0, 1.2, 0.20)
    """Body box (length x, width y, height z) for inertia, collision and drawing (m)."""
    payload_kg: float = 0.0
    """Payload carried on the body's top at its centre (0 to 400 kg)."""
    payload_max_kg: float = 400.0
    """Rated payload (kg)."""
    payload_height_m: float = 0.25
    """Height of the payload's centre above the body top (m)."""
    wheel_radius_m: float = 0.15
    """Radius of each wheel under a foot (m)."""
    wheel_width_m: float = 0.10
    """Wheel width (m)."""
    wheel_mass_kg: float = 8.0
    """Mass of each wheel with its hub motor (kg)."""
    wheel_offset_m: float = 0.05
    """Distance from the platform joint plane down to the wheel axle, minus the radius (m)."""
    ground_friction: float = 0.9
    """Lateral friction coefficient of wheel on ground."""
    leg_clearance_m: float = 0.05
    """Smallest gap between neighbouring legs' base joint circles (m)."""

    def __post_init__(self) -> None:
        if not isinstance(self.leg, LegConfig):
            raise ConfigError(f"leg must be a LegConfig, got {type(self.leg).__name__}")
        n = len(self.hip_positions_m)
        if n < 3:
            raise ConfigError(f"hip_positions_m must hold at least 3 legs, got {n}")
        if len(self.hip_yaw_rad) != n:
            raise ConfigError(f"hip_yaw_rad must have {n} entries (one per leg), got {len(self.hip_yaw_rad)}")
        for i, p in enumerate(self.hip_positions_m):
            if len(p) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in p):
                raise ConfigError(f"hip_positions_m[{i}] must be 3 finite numbers, got {p!r}")
        for name in ("body_mass_kg", "wheel_radius_m", "wheel_width_m", "wheel_mass_kg", "payload_max_kg"):
            check_positive(name, getattr(self, name))
        for name in ("payload_height_m", "wheel_offset_m", "ground_friction", "leg_clearance_m"):
            check_non_negative(name, getattr(self, name))
        if len(self.body_size_m) != 3 or not all(v > 0 for v in self.body_size_m):
            raise ConfigError(f"body_size_m must be 3 numbers > 0, got {self.body_size_m!r}")
        if not (math.isfinite(self.payload_kg) and 0 <= self.payload_kg <= self.payload_max_kg):
            raise ConfigError(f"payload_kg must be in [0, {self.payload_max_kg}] kg, got {self.payload_kg!r}")
        hips = np.asarray(self.hip_positions_m, dtype=float)
        need = self.leg.base_diameter_m + self.leg_clearance_m
        for i in range(n):
            for j in range(i + 1, n):
                d = float(np.linalg.norm(hips[i, :2] - hips[j, :2]))
                if d < need:
                    raise ConfigError(
                        f"legs {i} and {j} overlap: their bases are {d:.3f} m apart, less than the base "
                        f"joint circle {self.leg.base_diameter_m} m + clearance {self.leg_clearance_m} m"
                    )

    # -------------------------------------------------------------------------------
    @property
    def n_legs(self) -> int:
        """Number of legs."""
        return len(self.hip_positions_m)

    @cached_property
    def _hips(self) -> np.ndarray:
        hips = np.asarray(self.hip_positions_m, dtype=float)
        hips.setflags(write=False)
        return hips

    @cached_property
    def _hip_rotations(self) -> tuple[np.ndarray, ...]:
        rots = tuple(rpy_to_matrix(0.0, 0.0, yaw) for yaw in self.hip_yaw_rad)
        for r in rots:
            r.setflags(write=False)
        return rots

    def hips_m(self) -> np.ndarray:
        """Hip (leg base frame) positions in the body frame, ``(n_legs, 3)`` (read-only, computed once)."""
        return self._hips

    def hip_rotation(self, i: int) -> np.ndarray:
        """Rotation ``(3, 3)`` of leg i's base frame in the body frame (read-only, computed once)."""
        return self._hip_rotations[i]

    def leg_mass_kg(self) -> float:
        """Moving and fixed mass of one leg: platform, six cylinders and pistons, wheel (kg)."""
        leg = self.leg
        return leg.platform_mass_kg + leg.n_actuators * (leg.cylinder_mass_kg + leg.piston_mass_kg) + self.wheel_mass_kg

    def total_mass_kg(self) -> float:
        """Body + legs + payload (kg)."""
        return self.body_mass_kg + self.n_legs * self.leg_mass_kg() + self.payload_kg

    def weight_n(self) -> float:
        """Total weight (N)."""
        return self.total_mass_kg() * GRAVITY_MPS2

    def foot_to_wheel_contact_m(self) -> float:
        """Vertical distance from the platform centroid down to the wheel's ground contact (m)."""
        return self.wheel_offset_m + 2.0 * self.wheel_radius_m

    def standing_height_m(self, foot_z_in_leg_m: float | None = None) -> float:
        """Body-frame origin height above flat ground with every foot at ``foot_z_in_leg_m``."""
        z_leg = self.leg.neutral_pose()[2] if foot_z_in_leg_m is None else foot_z_in_leg_m
        hip_z = float(np.mean(self.hips_m()[:, 2]))
        return -(hip_z + z_leg) + self.foot_to_wheel_contact_m()

    def body_inertia_kgm2(self) -> np.ndarray:
        """Principal inertia ``(3,)`` of the body box (payload excluded)."""
        a, b, c = self.body_size_m
        m = self.body_mass_kg
        return np.array([m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b)]) / 12.0

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "RobotConfig":
        """Build from a TOML-like mapping; unknown keys are refused by name."""
        reject_unknown_keys(data, (f.name for f in fields(cls)), "robot config")
        kwargs = dict(data)
        if "leg" in kwargs and isinstance(kwargs["leg"], Mapping):
            kwargs["leg"] = LegConfig.from_mapping(kwargs["leg"])
        for key in ("hip_positions_m",):
            if key in kwargs:
                kwargs[key] = tuple(tuple(float(v) for v in p) for p in kwargs[key])
        for key in ("hip_yaw_rad", "body_size_m"):
            if key in kwargs:
                kwargs[key] = tuple(float(v) for v in kwargs[key])
        return cls(**kwargs)
