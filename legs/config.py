"""The one typed configuration of a Stewart leg (geometry, inertia, limits, friction).

Defaults are the paper's Table 1 where it gives a value; where it does not (joint
layout, stroke, joint cones, cylinder masses) the choice is documented in
``docs/leg-model.md`` and beside each field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

import numpy as np

from legs.errors import ConfigError, check_non_negative, check_positive, reject_unknown_keys

GRAVITY_MPS2: float = 9.81
"""Magnitude of gravity (m/s^2), used everywhere in the project: one constant."""

N_ACTUATORS: int = 6
"""Actuators per Stewart leg (a 6-UPS mechanism has six by construction)."""

CONTROL_PERIOD_S: float = 5e-4
"""The robot's control period (s): the slave CPUs' sample time Ts = 0.5 ms (the paper).

Every config that ticks with the robot (leg controller, plants, foot smoother) takes its
default from here; a scenario whose periods disagree is refused when it is read.
"""


@dataclass(frozen=True)
class LegConfig:
    """Geometry, inertia, limits and friction of one inverted Stewart (6-UPS) leg.

    Frame N sits at the centre of the base joint circle (bolted to the robot body), z up;
    the moving platform (the foot) hangs below it at z = -joint_plane_height_m when neutral.
    Joints sit on a semi-regular hexagon: pairs centred at 0/120/240 deg on the base and at
    60/180/300 deg on the platform, each pair split by +-half_angle. Leg i joins base
    joint i to the platform joint of the neighbouring pair nearest to it.
    """

    base_diameter_m: float = 0.488
    """Diameter of the base (body-side) joint circle (Table 1)."""
    platform_diameter_m: float = 0.340
    """Diameter of the platform (foot-side) joint circle (Table 1)."""
    joint_plane_height_m: float = 0.976
    """Distance between the joint planes at the neutral pose (Table 1)."""
    base_half_angle_deg: float = 8.0
    """Half of the angular split of each base joint pair (chosen: 68 mm between joints)."""
    platform_half_angle_deg: float = 8.0
    """Half of the angular split of each platform joint pair (chosen: 47 mm between joints)."""
    platform_mass_kg: float = 6.422
    """Mass m of the moving platform with its load (Table 1)."""
    platform_inertia_kgm2: tuple[float, float, float] = (0.3246, 0.3246, 0.6439)
    """Principal inertia J of the platform about its centroid, axes of frame B (Table 1)."""
    thrust_limit_n: float = 700.0
    """Actuator thrust limit, symmetric: |f_i| <= thrust_limit_n (Table 1)."""
    length_min_m: float = 0.85
    """Shortest joint-to-joint actuator length (chosen: 400 mm stroke, closed 0.85 m)."""
    length_max_m: float = 1.25
    """Longest joint-to-joint actuator length (chosen)."""
    leg_speed_limit_mps: float = 0.5
    """Actuator speed limit |ldot_i| (chosen; a soft output bound of the MPC)."""
    base_cone_limit_deg: float = 35.0
    """Largest angle between an actuator and the base normal at the universal joint (chosen)."""
    platform_cone_limit_deg: float = 35.0
    """Largest angle between an actuator and the platform normal at the spherical joint (chosen)."""
    condition_limit: float = 400.0
    """Largest accepted 1-norm condition number of J_p, raw (mixed units: rows of n_i and rho_i x n_i).

    The workspace check (:meth:`legs.kinematics.Kinematics.check_workspace`) bounds
    ||J_p||_1 ||J_p^-1||_1, about 51 at the neutral pose; the model build
    (:meth:`legs.model.LegModel.build`) bounds the same figure of J_p^T, the infinity-norm
    condition of J_p, about 67 at the neutral pose. (The 2-norm one there is about 34.)"""
    cylinder_mass_kg: float = 2.0
    """Mass of each cylinder housing, pivoting at the base joint (chosen; plant option)."""
    piston_mass_kg: float = 0.8
    """Mass of each piston rod, moving with the platform joint (chosen; plant option)."""
    static_friction_coeff: float = 0.1
    """Actuator static friction coefficient (Table 1), times the actuator load."""
    dynamic_friction_coeff: float = 0.05
    """Actuator dynamic (sliding) friction coefficient (Table 1), times the actuator load."""
    friction_preload_n: float = 10.0
    """Load-independent friction of each actuator (Table 1)."""
    friction_velocity_mps: float = 2e-3
    """Velocity scale of the smooth friction law (tanh regularisation, chosen)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "platform_inertia_kgm2":
                if not isinstance(value, tuple) or len(value) != 3:
                    raise ConfigError(f"platform_inertia_kgm2 must be 3 numbers, got {value!r}")
                for k, v in enumerate(value):
                    check_positive(f"platform_inertia_kgm2[{k}]", v)
                a, b, c = value
                if a + b < c or a + c < b or b + c < a:
                    raise ConfigError(f"platform_inertia_kgm2 {value!r} violates the triangle inequality")
            elif f.name in (
                "cylinder_mass_kg",
                "piston_mass_kg",
                "static_friction_coeff",
                "dynamic_friction_coeff",
                "friction_preload_n",
            ):
                check_non_negative(f.name, value)
            else:
                check_positive(f.name, value)
        if self.length_min_m >= self.length_max_m:
            raise ConfigError(
                f"length_min_m ({self.length_min_m}) must be < length_max_m ({self.length_max_m})"
            )
        if self.base_half_angle_deg >= 60.0 or self.platform_half_angle_deg >= 60.0:
            raise ConfigError(
                "joint half angles must be < 60 deg so that pairs do not overlap, got "
                f"base {self.base_half_angle_deg}, platform {self.platform_half_angle_deg}"
            )
        if self.dynamic_friction_coeff > self.static_friction_coeff:
            raise ConfigError(
                f"dynamic_friction_coeff ({self.dynamic_friction_coeff}) must be <= "
                f"static_friction_coeff ({self.static_friction_coeff})"
            )
        for name in ("base_cone_limit_deg", "platform_cone_limit_deg"):
            if getattr(self, name) >= 90.0:
                raise ConfigError(f"{name} must be < 90 deg, got {getattr(self, name)}")
        neutral = self.neutral_lengths_m()
        if np.any(neutral < self.length_min_m) or np.any(neutral > self.length_max_m):
            raise ConfigError(
                f"neutral actuator length {neutral[0]:.4f} m lies outside the stroke "
                f"[{self.length_min_m}, {self.length_max_m}] m"
            )

    # Derived geometry -------------------------------------------------------------
    @property
    def n_actuators(self) -> int:
        """Number of actuators of this leg."""
        return N_ACTUATORS

    def base_joints_m(self) -> np.ndarray:
        """Base joint positions a_i in frame N, ``(6, 3)``."""
        return _hexagon(0.5 * self.base_diameter_m, (0.0, 120.0, 240.0), self.base_half_angle_deg, 0.0)

    def platform_joints_m(self) -> np.ndarray:
        """Platform joint positions b_i in frame B, ``(6, 3)``, ordered to match a_i."""
        pts = _hexagon(
            0.5 * self.platform_diameter_m, (60.0, 180.0, 300.0), self.platform_half_angle_deg, 0.0
        )
        # leg i: base joint i to the nearest platform joint of the neighbouring pair
        return np.roll(pts, 1, axis=0)

    def neutral_pose(self) -> np.ndarray:
        """Neutral platform pose ``(6,)``: straight below the base, level."""
        return np.array([0.0, 0.0, -self.joint_plane_height_m, 0.0, 0.0, 0.0])

    def neutral_lengths_m(self) -> np.ndarray:
        """Actuator lengths ``(6,)`` at the neutral pose."""
        legs = (
            self.platform_joints_m() + np.array([0.0, 0.0, -self.joint_plane_height_m]) - self.base_joints_m()
        )
        return np.linalg.norm(legs, axis=1)

    def lumped_actuator_mass_kg(self) -> float:
        """Mass of one actuator lumped at its platform joint: piston + cylinder / 3 (kg).

        A cylinder pivoting at its base joint behaves, for the swinging motion, like a third
        of its mass at the far end (uniform rod); the piston moves with the platform joint.
        """
        return self.piston_mass_kg + self.cylinder_mass_kg / 3.0

    def moving_mass_kg(self, actuators: bool, payload_kg: float = 0.0) -> float:
        """Mass that moves with the platform: platform, payload, lumped actuators if asked (kg)."""
        lumped = self.lumped_actuator_mass_kg() if actuators else 0.0
        return self.platform_mass_kg + payload_kg + self.n_actuators * lumped

    def moving_inertia_kgm2(self, actuators: bool) -> np.ndarray:
        """Inertia ``(3, 3)`` about the centroid in frame B, with lumped actuator masses if asked."""
        inertia = self.inertia_matrix()
        if actuators:
            m = self.lumped_actuator_mass_kg()
            for b in self.platform_joints_m():
                inertia = inertia + m * (b @ b * np.eye(3) - np.outer(b, b))
        return inertia

    def inertia_matrix(self) -> np.ndarray:
        """Principal inertia J as a ``(3, 3)`` diagonal matrix (kg m^2)."""
        return np.diag(np.asarray(self.platform_inertia_kgm2, dtype=float))

    # Construction from a mapping (TOML) -------------------------------------------
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "LegConfig":
        """Build from a mapping (a TOML table), refusing unknown keys by name."""
        reject_unknown_keys(data, (f.name for f in fields(cls)), "leg config")
        kwargs = dict(data)
        if "platform_inertia_kgm2" in kwargs:
            kwargs["platform_inertia_kgm2"] = tuple(kwargs["platform_inertia_kgm2"])
        return cls(**kwargs)


def _hexagon(radius_m: float, centres_deg: tuple[float, ...], half_deg: float, z_m: float) -> np.ndarray:
    pts = []
    for c in centres_deg:
        for s in (-1.0, 1.0):
            t = math.radians(c + s * half_deg)
            pts.append([radius_m * math.cos(t), radius_m * math.sin(t), z_m])
    return np.array(pts)


DEFAULT_LEG = LegConfig()
"""The default BIT-NAZA leg (Table 1 plus the documented choices)."""

__all__ = ["CONTROL_PERIOD_S", "GRAVITY_MPS2", "N_ACTUATORS", "LegConfig", "DEFAULT_LEG"]
