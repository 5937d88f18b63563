"""Configuration of the PyBullet robot's world: options, IMU noise and terrain.

:class:`PyBulletRobotConfig` (the ``[world]`` table of a scenario) holds the options of
:class:`sim.pybullet_robot.PyBulletRobot`; the actuator and solver settings it shares with the
single leg come from :class:`sim.bullet_common.BulletSettings`. :class:`Terrain` describes the
ground that :func:`sim.terrain.build_terrain` builds; :class:`ImuNoise` the noise of
:meth:`sim.pybullet_robot.PyBulletRobot.imu`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from legs.config import CONTROL_PERIOD_S
from legs.errors import ConfigError
from sim.bullet_common import BulletSettings, check_number, check_unit_interval

TERRAIN_KINDS: tuple[str, ...] = ("flat", "steps", "heightfield")
"""Kinds of :class:`Terrain`."""
LEG_MODELS: tuple[str, ...] = ("articulated", "lumped")
"""Physics models of the legs: ``articulated`` (every actuator a U-P chain closed on the body by
a spherical joint, :class:`sim.pybullet_robot.PyBulletRobot`) or ``lumped`` (each foot only its
platform and wheel, the actuators force elements, :class:`sim.lumped_robot.LumpedRobot`)."""
WHEEL_COLLISIONS: tuple[str, ...] = ("cylinder", "sphere")
"""Collision shapes of a wheel (:attr:`PyBulletRobotConfig.wheel_collision`)."""


@dataclass(frozen=True)
class PhysicsProfile:
    """A named set of solver settings of the robot's world (``naza walk --physics NAME``, ``[world] physics``)."""

    name: str
    """The profile's name."""
    substeps: int
    """Physics steps per 0.5 ms control period."""
    solver_iterations: int
    """Constraint solver iterations per physics step."""
    description: str
    """What it is for, one line."""
    legs: str = "articulated"
    """The legs' physics model (:data:`LEG_MODELS`)."""

    def __post_init__(self) -> None:
        if self.legs not in LEG_MODELS:
            raise ConfigError(f"physics profile {self.name!r}: legs must be one of {LEG_MODELS}, got {self.legs!r}")


PHYSICS_PROFILES: dict[str, PhysicsProfile] = {
    # the reference is BulletSettings' defaults: a world built without a profile is the reference
    "reference": PhysicsProfile("reference", BulletSettings.substeps, BulletSettings.solver_iterations,
                                "two 0.25 ms steps x 50 solver iterations, articulated legs with their 36 "
                                "closures (the settings every figure before the profiles came from)"),
    "fast": PhysicsProfile("fast", 1, 20, "one 0.5 ms step x 20 solver iterations, the same articulated legs and "
                           "closures (within the fidelity guard of the reference: docs/robot.md)"),
    "lumped": PhysicsProfile("lumped", 3, 50, "three 0.167 ms steps x 50 solver iterations, each foot only its "
                             "platform and wheel, the actuators force elements with their masses lumped (within the "
                             "fidelity guard of the reference: docs/robot.md)", legs="lumped"),
}
"""The physics profiles by name (docs/robot.md: what each costs and how far they differ)."""
DEFAULT_PHYSICS_PROFILE = "lumped"
"""The profile the scenarios and the robot commands use unless told otherwise (``reference`` stays
selectable, and is what a ``PyBulletRobotConfig()`` built without a profile holds)."""


def physics_profile(name: object) -> PhysicsProfile:
    """The profile called ``name``; ConfigError naming the value and the choices otherwise."""
    profile = PHYSICS_PROFILES.get(name) if isinstance(name, str) else None
    if profile is None:
        raise ConfigError(f"unknown physics profile {name!r}; choose one of {sorted(PHYSICS_PROFILES)}")
    return profile


@dataclass(frozen=True)
class ImuNoise:
    """White Gaussian noise on :meth:`PyBulletRobot.imu` (standard deviations; 0 = exact)."""

    position_m: float = 0.0
    """Body position noise (m), per axis."""
    angle_rad: float = 0.0
    """Roll, pitch and yaw noise (rad)."""
    velocity_mps: float = 0.0
    """Body linear velocity noise (m/s), per axis."""
    rate_radps: float = 0.0
    """Body angular velocity noise (rad/s), per axis."""
    seed: int = 0
    """Seed of the noise generator (re-seeded at every reset)."""

    def __post_init__(self) -> None:
        for name in ("position_m", "angle_rad", "velocity_mps", "rate_radps"):
            check_number(f"imu_noise.{name}", getattr(self, name), 0.0, strict=False)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ConfigError(f"imu_noise.seed must be an integer, got {self.seed!r}")

    @property
    def enabled(self) -> bool:
        """True if any standard deviation is positive."""
        return any(v > 0.0 for v in (self.position_m, self.angle_rad, self.velocity_mps, self.rate_radps))


@dataclass(frozen=True)
class TerrainStep:
    """A box standing on the ground plane (a step, a kerb, a plank)."""

    centre_m: tuple[float, float]
    """Centre of the box's footprint in the world (x, y) (m)."""
    size_m: tuple[float, float]
    """Footprint (length along x, width along y) before the yaw (m)."""
    height_m: float
    """Height of the box's top above the ground plane (m)."""
    yaw_rad: float = 0.0
    """Rotation of the box about the world z axis (rad)."""

    def __post_init__(self) -> None:
        if len(self.centre_m) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in self.centre_m):
            raise ConfigError(f"TerrainStep.centre_m must be 2 finite numbers, got {self.centre_m!r}")
        if len(self.size_m) != 2:
            raise ConfigError(f"TerrainStep.size_m must be 2 numbers, got {self.size_m!r}")
        for k, v in enumerate(self.size_m):
            check_number(f"TerrainStep.size_m[{k}]", v, 0.0, strict=True)
        check_number("TerrainStep.height_m", self.height_m, 0.0, strict=True)
        check_number("TerrainStep.yaw_rad", self.yaw_rad, -math.inf, strict=True)


@dataclass(frozen=True)
class Terrain:
    """The ground: a flat plane at z = 0, optionally with boxes or a height field on it."""

    kind: str = "flat"
    """``flat`` (the plane only), ``steps`` (plus :attr:`steps`) or ``heightfield``."""
    steps: tuple[TerrainStep, ...] = ()
    """Boxes on the plane (kind ``steps``)."""
    heights_m: tuple[tuple[float, ...], ...] = ()
    """Height field (kind ``heightfield``): rows along y, columns along x, heights >= 0 (m)."""
    cell_size_m: float = 0.1
    """Grid spacing of the height field (m)."""
    origin_m: tuple[float, float] = (0.0, 0.0)
    """World (x, y) of the height field's centre (m)."""

    def __post_init__(self) -> None:
        if self.kind not in TERRAIN_KINDS:
            raise ConfigError(f"Terrain.kind must be one of {TERRAIN_KINDS}, got {self.kind!r}")
        if self.kind == "steps" and not self.steps:
            raise ConfigError("Terrain.kind 'steps' needs at least one TerrainStep in steps")
        if self.kind != "steps" and self.steps:
            raise ConfigError(f"Terrain.steps is given but kind is {self.kind!r}; use kind='steps'")
        for k, step in enumerate(self.steps):
            if not isinstance(step, TerrainStep):
                raise ConfigError(f"Terrain.steps[{k}] must be a TerrainStep, got {type(step).__name__}")
        check_number("Terrain.cell_size_m", self.cell_size_m, 0.0, strict=True)
        if self.kind == "heightfield":
            rows = len(self.heights_m)
            cols = {len(r) for r in self.heights_m}
            if rows < 2 or len(cols) != 1 or min(cols) < 2:
                raise ConfigError("Terrain.heights_m must be a rectangular grid of at least 2 x 2 heights, got "
                                  f"{rows} rows of lengths {sorted(cols)}")
            arr = np.asarray(self.heights_m, dtype=float)
            if not np.all(np.isfinite(arr)) or arr.min() < 0.0:
                raise ConfigError(f"Terrain.heights_m must be finite and >= 0, got min {arr.min()!r}")
        elif self.heights_m:
            raise ConfigError(f"Terrain.heights_m is given but kind is {self.kind!r}; use kind='heightfield'")

    def max_height_m(self) -> float:
        """Highest point of the terrain above the ground plane (m)."""
        if self.kind == "steps":
            return max(step.height_m for step in self.steps)
        if self.kind == "heightfield":
            return float(np.max(self.heights_m))
        return 0.0


@dataclass(frozen=True)
class PyBulletRobotConfig(BulletSettings):
    """Options of the PyBullet robot (geometry, masses, payload and ground friction: RobotConfig).

    The actuator and solver settings it shares with the single leg are those of
    :class:`sim.bullet_common.BulletSettings`.
    """

    sample_time_s: float = CONTROL_PERIOD_S
    """Control period per :meth:`PyBulletRobot.advance` (s)."""
    imu_noise: ImuNoise = field(default_factory=ImuNoise)
    """Noise of :meth:`PyBulletRobot.imu` (exact by default)."""
    gui: bool = False
    """Open PyBullet's GUI (needs a display) instead of the headless DIRECT server."""
    terrain: Terrain = field(default_factory=Terrain)
    """The ground (flat by default)."""
    solver_residual_threshold: float = 1e-10
    """The solver stops below this squared residual (PyBullet's default 1e-7 stops early)."""
    contact_erp: float = 0.2
    """Error reduction parameter of the wheel-ground contacts (penetration corrected per step)."""
    friction_erp: float = 0.2
    """Error reduction parameter of the contact friction (slip drift corrected per step)."""
    contact_slop_m: float = 0.0
    """Penetration a contact keeps uncorrected (m). PyBullet's default 1e-5 m lets a wheel set
    exactly on the ground carry nothing for one step, then 1.8 times its load: 0 avoids that."""
    wheel_torque_limit_nm: float = 30.0
    """Largest torque of a wheel's hub motor in velocity mode (N m)."""
    brake_torque_nm: float = 1000.0
    """Largest torque that holds a locked wheel (N m)."""
    wheel_contact_stiffness_npm: float = 0.0
    """Radial stiffness of a wheel's tyre against the ground (N/m; 0: rigid contact). PyBullet
    turns it and :attr:`wheel_contact_damping_nspm` into the ERP and CFM of every contact point
    of the wheel: a spring and damper in the contact's normal, per point (a ``sphere`` wheel has
    one on smooth ground, a ``cylinder`` 1-4 as it rolls: docs/walking.md, the tyre)."""
    wheel_contact_damping_nspm: float = 0.0
    """Damping of the tyre in the contact's normal (N s/m); used only with a stiffness > 0."""
    wheel_collision: str = "cylinder"
    """The wheel's collision shape: ``cylinder`` (a flat tread, a line contact) or ``sphere`` (a
    fully crowned tread of the wheel's radius, one contact point on smooth ground)."""
    contact_force_threshold_n: float = 1.0
    """A wheel is in contact when its ground normal force exceeds this (N)."""
    penetration_tolerance_m: float = 1e-3
    """Reset refuses a wheel that starts deeper than this in the terrain (m)."""
    frames_dir: str | None = None
    """When set, :meth:`PyBulletRobot.advance` writes PNG frames (TinyRenderer) into this folder."""
    frame_period_s: float = 0.04
    """Simulated time between two frames (s); the GUI's camera follows the body at this period."""
    frame_size_px: tuple[int, int] = (320, 240)
    """Frame width and height (pixels)."""
    camera_distance_m: float = 4.5
    """Distance of the camera from the body (m); it follows the body."""
    camera_yaw_deg: float = 35.0
    """Camera yaw about the world z axis (deg)."""
    camera_pitch_deg: float = -20.0
    """Camera pitch (deg, negative looks down)."""
    physics: str = "reference"
    """Name of the physics profile the solver settings came from (:data:`PHYSICS_PROFILES`); set
    :attr:`substeps` and :attr:`solver_iterations` with it through :meth:`with_physics`. The
    class defaults are the ``reference`` profile's; scenarios and the robot commands use
    :data:`DEFAULT_PHYSICS_PROFILE`."""

    def __post_init__(self) -> None:
        super().__post_init__()
        physics_profile(self.physics)
        for name in ("sample_time_s", "wheel_torque_limit_nm", "brake_torque_nm", "frame_period_s",
                     "camera_distance_m"):
            check_number(name, getattr(self, name), 0.0, strict=True)
        for name in ("contact_force_threshold_n", "penetration_tolerance_m", "contact_slop_m",
                     "wheel_contact_stiffness_npm", "wheel_contact_damping_nspm"):
            check_number(name, getattr(self, name), 0.0, strict=False)
        for name in ("camera_yaw_deg", "camera_pitch_deg"):
            check_number(name, getattr(self, name), -math.inf, strict=True)
        for name in ("contact_erp", "friction_erp"):
            check_unit_interval(name, getattr(self, name))
        if self.wheel_collision not in WHEEL_COLLISIONS:
            raise ConfigError(f"wheel_collision must be one of {list(WHEEL_COLLISIONS)}, got {self.wheel_collision!r}")
        if not isinstance(self.imu_noise, ImuNoise):
            raise ConfigError(f"imu_noise must be an ImuNoise, got {type(self.imu_noise).__name__}")
        if not isinstance(self.terrain, Terrain):
            raise ConfigError(f"terrain must be a Terrain, got {type(self.terrain).__name__}")
        size = self.frame_size_px
        if len(size) != 2 or not all(isinstance(v, int) and v >= 8 for v in size):
            raise ConfigError(f"frame_size_px must be two integers >= 8, got {size!r}")

    @property
    def leg_model(self) -> str:
        """The legs' physics model of the profile :attr:`physics` (:data:`LEG_MODELS`)."""
        return physics_profile(self.physics).legs

    def with_physics(self, name: str) -> "PyBulletRobotConfig":
        """These options with the solver settings of the profile ``name`` (ConfigError if unknown)."""
        profile = physics_profile(name)
        return replace(self, physics=profile.name, substeps=profile.substeps,
                       solver_iterations=profile.solver_iterations)

    def physics_summary(self) -> dict[str, Any]:
        """The profile and the solver settings in use, for a run's summary."""
        return {"physics": self.physics, "substeps": self.substeps, "solver_iterations": self.solver_iterations}


__all__ = ["DEFAULT_PHYSICS_PROFILE", "LEG_MODELS", "PHYSICS_PROFILES", "TERRAIN_KINDS", "WHEEL_COLLISIONS", "ImuNoise",
           "PhysicsProfile", "PyBulletRobotConfig", "Terrain", "TerrainStep", "physics_profile"]
