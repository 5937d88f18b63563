"""The whole BIT-NAZA robot in PyBullet: body, payload, six articulated Stewart legs, wheels.

Structure (docs/pybullet-robot.md). PyBullet allows at most 128 degrees of freedom per
multibody, and a constraint row costs in proportion to the degrees of freedom of the
multibodies it joins, so the model is split into seven multibodies joined by 36 constraints:

* multibody ``body`` (floating base, 6 DoF): the body box (mass, inertia and a collision box
  from :class:`robot.config.RobotConfig`) and the payload, a box link fixed on its top
  (skipped when ``payload_kg`` is 0);
* six multibodies ``foot{k}`` (floating base, 25 DoF each): the platform (frame B_k, the
  base, no collision shape), the wheel below it (revolute ``wheel`` along B's y axis at
  ``wheel_offset_m + wheel_radius_m`` below the platform centroid, a cylinder collision shape)
  and the leg's six actuators, each rising from its platform joint b_i: a universal joint
  (revolutes ``u{i}_x``, ``u{i}_y``), the piston rod, the prismatic ``p{i}`` and the cylinder
  housing, whose frame origin is its upper end, the body-side joint a_i;
* 36 ``JOINT_POINT2POINT`` constraints (the body-side spherical joints): the upper end of
  cylinder (k, i) to the body at hip_k + R_hip_k a_i, pivots in the centre-of-mass frames.

The real leg has its universal joints on the body and its spherical joints on the platform;
here they are swapped (S-P-U from the body down). Lengths, forces, masses and the statics are
the same; only the actuators' spin about their own axis (axial inertia about 1e-3 kg m^2,
neglected in :class:`sim.pybullet_leg.LegMechanism` too) follows the platform, not the body.
Only the wheels and the body box collide (with the terrain), so a fall shows as a body
contact. The controller's interface is the real robot's: it reads each actuator's length and
velocity (:meth:`PyBulletRobot.read`), the body's pose and twist (:meth:`PyBulletRobot.imu`,
optionally noisy) and foot contact (:meth:`PyBulletRobot.foot_contacts`); it commands thrusts
(:meth:`PyBulletRobot.apply`) and wheel modes (:meth:`PyBulletRobot.set_wheel_mode`).
Shapes: per-leg arrays are ``(n_legs, 6)``, row k = leg k (docs/conventions.md).
"""

from __future__ import annotations

import json
import math
import os
import struct
import sys
import tempfile
import zlib
from dataclasses import dataclass, field, fields, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from legs.config import GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError, NonFiniteInputError, WorkspaceError, require_finite
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics, LegIK
from legs.rotation import cross_rows, matrix_to_rpy, rpy_to_matrix
from robot.config import LEG_NAMES, RobotConfig
from sim._quiet import bullet_client, pybullet, quiet_stdout
from sim.pybullet_leg import (
    ActuatorBody,
    ActuatorDimensions,
    BulletWorld,
    LegMechanism,
    actuator_friction_n,
    free_joints,
    inertial_xml,
    matrix_to_quaternion,
    read_back_chains,
    u_joint_state,
    visual_xml,
    write_text,
)

_FRICTION_MODE_MARGIN = 1.2
"""Margin on the lightest actuator mode's inverse mass (as in sim.pybullet_leg)."""
_TINY_MASS_KG = 1e-4
"""Mass of each universal-joint cross link (a multibody link needs a mass)."""
_TINY_INERTIA_KGM2 = 1e-8
"""Principal inertia of each cross link (kg m^2)."""
_TINY_PAYLOAD_SIDE_M = 0.01
"""Smallest side of the payload box when payload_height_m is 0 (m)."""
WHEEL_MODES: tuple[str, ...] = ("locked", "velocity")
"""Wheel modes of :meth:`PyBulletRobot.set_wheel_mode`."""
TERRAIN_KINDS: tuple[str, ...] = ("flat", "steps", "heightfield")
"""Kinds of :class:`Terrain`."""


# Configuration --------------------------------------------------------------------------
def _check_number(name: str, value: object, low: float, strict: bool) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (value <= low if strict else value < low):                  # type: ignore[operator]
        relation = ">" if strict else ">="
        raise ConfigError(f"{name} must be a finite number {relation} {low}, got {value!r}")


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
            _check_number(f"imu_noise.{name}", getattr(self, name), 0.0, strict=False)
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
            _check_number(f"TerrainStep.size_m[{k}]", v, 0.0, strict=True)
        _check_number("TerrainStep.height_m", self.height_m, 0.0, strict=True)
        _check_number("TerrainStep.yaw_rad", self.yaw_rad, -math.inf, strict=True)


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
        _check_number("Terrain.cell_size_m", self.cell_size_m, 0.0, strict=True)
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
class PyBulletRobotConfig:
    """Options of the PyBullet robot (geometry, masses, payload and ground friction: RobotConfig)."""

    sample_time_s: float = 5e-4
    """Control period per :meth:`PyBulletRobot.advance` (s)."""
    substeps: int = 2
    """Physics steps per control period, each of sample_time_s / substeps."""
    friction: bool = True
    """Actuator friction (the leg's law, sim.pybullet_leg) as a prismatic joint force."""
    stribeck_velocity_mps: float = 0.01
    """Velocity scale of the static-to-dynamic friction transition (m/s)."""
    imu_noise: ImuNoise = field(default_factory=ImuNoise)
    """Noise of :meth:`PyBulletRobot.imu` (exact by default)."""
    gui: bool = False
    """Open PyBullet's GUI (needs a display) instead of the headless DIRECT server."""
    terrain: Terrain = field(default_factory=Terrain)
    """The ground (flat by default)."""
    solver_iterations: int = 50
    """Constraint solver iterations per physics step (upper bound)."""
    solver_residual_threshold: float = 1e-10
    """The solver stops below this squared residual (PyBullet's default 1e-7 stops early)."""
    erp: float = 0.8
    """Error reduction parameter of the 36 loop closures (fraction of drift corrected per step)."""
    contact_erp: float = 0.2
    """Error reduction parameter of the wheel-ground contacts (penetration corrected per step)."""
    friction_erp: float = 0.2
    """Error reduction parameter of the contact friction (slip drift corrected per step)."""
    contact_slop_m: float = 0.0
    """Penetration a contact keeps uncorrected (m). PyBullet's default 1e-5 m lets a wheel set
    exactly on the ground carry nothing for one step, then 1.8 times its load: 0 avoids that."""
    cylinder_length_m: float = 0.80
    """Length of each cylinder housing from its U-joint centre, a uniform solid cylinder (m)."""
    cylinder_radius_m: float = 0.04
    """Radius of the cylinder housing (m)."""
    piston_length_m: float = 0.45
    """Length of each piston rod, uniform, ending at the platform joint (m)."""
    piston_radius_m: float = 0.015
    """Radius of the piston rod (m)."""
    stroke_limits: bool = True
    """End stops at length_min_m and length_max_m (limits of the prismatic joints)."""
    wheel_torque_limit_nm: float = 30.0
    """Largest torque of a wheel's hub motor in velocity mode (N m)."""
    brake_torque_nm: float = 1000.0
    """Largest torque that holds a locked wheel (N m)."""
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

    def __post_init__(self) -> None:
        for name in ("substeps", "solver_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("sample_time_s", "stribeck_velocity_mps", "solver_residual_threshold", "cylinder_length_m",
                     "cylinder_radius_m", "piston_length_m", "piston_radius_m", "wheel_torque_limit_nm",
                     "brake_torque_nm", "frame_period_s", "camera_distance_m"):
            _check_number(name, getattr(self, name), 0.0, strict=True)
        for name in ("contact_force_threshold_n", "penetration_tolerance_m", "contact_slop_m"):
            _check_number(name, getattr(self, name), 0.0, strict=False)
        for name in ("camera_yaw_deg", "camera_pitch_deg"):
            _check_number(name, getattr(self, name), -math.inf, strict=True)
        for name in ("erp", "contact_erp", "friction_erp"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ConfigError(f"{name} must lie in [0, 1], got {value!r}")
        if not isinstance(self.imu_noise, ImuNoise):
            raise ConfigError(f"imu_noise must be an ImuNoise, got {type(self.imu_noise).__name__}")
        if not isinstance(self.terrain, Terrain):
            raise ConfigError(f"terrain must be a Terrain, got {type(self.terrain).__name__}")
        size = self.frame_size_px
        if len(size) != 2 or not all(isinstance(v, int) and v >= 8 for v in size):
            raise ConfigError(f"frame_size_px must be two integers >= 8, got {size!r}")


# Results ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class WeightBalance:
    """Vertical force balance of the body at the current state (:meth:`PyBulletRobot.weight_carried_n`).

    The thrusts push on the body at the body-side joints along -n (n: base to platform
    joint). Their upward components carry the body and the payload (``carried_weight_n``)
    plus the part of the actuators' own weight that hangs on the body-side joints
    (``actuator_hang_n``: the cylinder's weight along its axis, for a vertical actuator the
    whole cylinder), which lies between 0 and ``actuator_weight_n``.

    Attributes:
        actuator_vertical_n: sum over all actuators of the upward component of -f n (N).
        carried_weight_n: weight of body and payload (N).
        actuator_hang_n: the actuators' weight that the body-side joints carry at this pose (N).
        actuator_weight_n: weight of all cylinders and pistons (N): the bound on the hang.
        contact_normal_n: sum of the wheels' ground normal forces after the last step (N).
        total_weight_n: weight of the whole robot (N).
    """

    actuator_vertical_n: float
    carried_weight_n: float
    actuator_hang_n: float
    actuator_weight_n: float
    contact_normal_n: float
    total_weight_n: float

    @property
    def residual_n(self) -> float:
        """actuator_vertical_n - carried_weight_n - actuator_hang_n (N): 0 for static thrusts."""
        return self.actuator_vertical_n - self.carried_weight_n - self.actuator_hang_n


@runtime_checkable
class RobotPlant(Protocol):
    """A whole robot to control leg by leg: the PyBullet world, a numpy model or the real robot."""

    n_legs: int
    """Number of legs."""
    sample_time_s: float
    """Control period that :meth:`advance` covers (s)."""

    def read(self) -> list[LegSensors]:
        """Encoder reading of every leg (lengths and rates of its actuators), index = leg."""
        ...

    def apply(self, thrusts: Any) -> None:
        """Set every actuator's thrust (N), ``(n_legs, 6)`` or a list of ``(6,)``, for the next period."""
        ...

    def advance(self) -> None:
        """Advance one control period."""
        ...


# The plant -------------------------------------------------------------------------------
class PyBulletRobot(BulletWorld):
    """The whole robot in its own PyBullet world (DIRECT by default); a :class:`RobotPlant`.

    Args:
        robot: body, legs, wheels, payload and ground friction.
        config: simulation options (defaults when None).
        **overrides: single fields of :class:`PyBulletRobotConfig` replaced on ``config``
            (``PyBulletRobot(robot, friction=False)``); an unknown name raises ConfigError.

    Attributes:
        robot: the robot configuration.
        config: the simulation options.
        n_legs: number of legs.
        n_actuators: actuators per leg.
        sample_time_s: control period per :meth:`advance` (s).
        t_s: plant time (s).
        length_offsets_m: joint-to-joint length at prismatic position 0, ``(n_legs, 6)`` (m).
        mechanism: the closed-form model of one leg's mechanism without its wheel (for statics).
    """

    def __init__(self, robot: RobotConfig | None = None, config: PyBulletRobotConfig | None = None,
                 **overrides: Any) -> None:
        cfg = PyBulletRobotConfig() if config is None else config
        if overrides:
            known = {f.name for f in fields(PyBulletRobotConfig)}
            unknown = sorted(set(overrides) - known)
            if unknown:
                raise ConfigError(f"unknown PyBulletRobot options {unknown}; known: {sorted(known)}")
            cfg = replace(cfg, **overrides)
        robot = RobotConfig() if robot is None else robot
        if not isinstance(robot, RobotConfig):
            raise ConfigError(f"robot must be a RobotConfig, got {type(robot).__name__}")
        if cfg.gui and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                                  or os.environ.get("WAYLAND_DISPLAY")):
            raise ConfigError("gui=True needs a display, but neither DISPLAY nor WAYLAND_DISPLAY is set; "
                              "use gui=False (headless) and render_png / frames_dir instead")
        self.robot = robot
        self.config = cfg
        leg = robot.leg
        self.leg = leg
        self.n_legs = robot.n_legs
        self.n_actuators = leg.n_actuators
        self.sample_time_s = cfg.sample_time_s
        self.actuator = ActuatorBody.from_configs(leg, cfg)
        self.mechanism = LegMechanism(leg, self.actuator, 0.0)
        self.kins = [Kinematics(leg, f"leg {k}") for k in range(self.n_legs)]
        self._names = [f"leg {k} ({LEG_NAMES[k]})" if self.n_legs == len(LEG_NAMES) else f"leg {k}"
                       for k in range(self.n_legs)]
        self._hips = robot.hips_m()
        self._hip_rot = [robot.hip_rotation(k) for k in range(self.n_legs)]
        self._hip_rot_arr = np.array(self._hip_rot)                          # (n, 3, 3) N_k -> body
        self._hip_in_leg = np.einsum("kji,kj->ki", self._hip_rot_arr, self._hips)   # R_h^T hip, (n, 3)
        self._a_m = leg.base_joints_m()
        self._b_m = leg.platform_joints_m()
        self._dt_s = cfg.sample_time_s / cfg.substeps
        self._axle_m = robot.wheel_offset_m + robot.wheel_radius_m     # platform centroid to axle (m)
        shape = (self.n_legs, self.n_actuators)
        self._thrust = np.zeros(shape)
        self._friction = np.zeros(shape)
        self._state_cache: dict[str, Any] = {}
        """Queries of the current physics state (read-only arrays), dropped by advance() and reset()."""
        self._slope_dt = np.zeros((self.n_legs, 1))
        self._wheel_modes = ["locked"] * self.n_legs
        self._wheel_targets = np.zeros(self.n_legs)
        self._rng = np.random.default_rng(cfg.imu_noise.seed)
        self._next_frame_s = 0.0
        self._frame_index = 0
        self._frames = cfg.frames_dir is not None or cfg.gui
        self.t_s = 0.0
        mode = pybullet.GUI if cfg.gui else pybullet.DIRECT
        with quiet_stdout():                  # PyBullet prints "argv[0]=" on C stdout at connect
            client = bullet_client.BulletClient(connection_mode=mode)
        self._client: bullet_client.BulletClient | None = client
        try:
            self._build()
            lift = np.array([0.0, 0.0, cfg.terrain.max_height_m(), 0.0, 0.0, 0.0])
            self.reset(0.0, self.standing_body_pose() + lift)          # standing, clear of the terrain
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Disconnect the PyBullet world (idempotent)."""
        self._state_cache.clear()
        super().close()

    # World construction ---------------------------------------------------------------
    def _build(self) -> None:
        pb = self._bc
        cfg, robot = self.config, self.robot
        pb.resetSimulation()
        pb.setGravity(0.0, 0.0, -GRAVITY_MPS2)
        pb.setTimeStep(self._dt_s)
        pb.setPhysicsEngineParameter(numSolverIterations=cfg.solver_iterations, numSubSteps=0,
                                     solverResidualThreshold=cfg.solver_residual_threshold, erp=cfg.erp,
                                     contactERP=cfg.contact_erp, frictionERP=cfg.friction_erp,
                                     contactSlop=cfg.contact_slop_m, deterministicOverlappingPairs=1)
        if cfg.gui:
            pb.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
        self._terrain_ids = self._build_terrain()
        body_urdf, foot_urdf = self.urdf_texts()
        # implicit cylinders: without the flag PyBullet meshes a URDF cylinder and adds a 1 mm margin
        flags = (pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_MAINTAIN_LINK_ORDER
                 | pybullet.URDF_USE_IMPLICIT_CYLINDER)
        park = np.array([0.0, 0.0, 20.0])               # where the feet wait for the first reset
        with tempfile.TemporaryDirectory(prefix="naza_robot_") as tmp:
            body_path = os.path.join(tmp, "body.urdf")
            foot_path = os.path.join(tmp, "foot.urdf")
            write_text(body_path, body_urdf)
            write_text(foot_path, foot_urdf)
            self._body_id = pb.loadURDF(body_path, basePosition=[0.0, 0.0, robot.standing_height_m()],
                                        useFixedBase=False, flags=flags)
            self._foot_ids = [pb.loadURDF(foot_path, basePosition=(park + [3.0 * k, 0.0, 0.0]).tolist(),
                                          useFixedBase=False, flags=flags) for k in range(self.n_legs)]
        m = self.n_actuators
        foot0 = self._foot_ids[0]
        n_joints = pb.getNumJoints(foot0)
        names = {pb.getJointInfo(foot0, j)[1].decode(): j for j in range(n_joints)}
        self._wheel = names["wheel"]
        self._u1 = [names[f"u{i}_x"] for i in range(m)]
        self._u2 = [names[f"u{i}_y"] for i in range(m)]
        self._pr = [names[f"p{i}"] for i in range(m)]     # the prismatic joints; child links: the cylinders
        self._payload_link = 0 if pb.getNumJoints(self._body_id) else None
        free_joints(pb, self._body_id)
        for foot in self._foot_ids:
            free_joints(pb, foot)
            pb.changeDynamics(foot, self._wheel, lateralFriction=robot.ground_friction, rollingFriction=0.0,
                              spinningFriction=0.0, restitution=0.0)
        pb.changeDynamics(self._body_id, -1, lateralFriction=robot.ground_friction, restitution=0.0)
        # the chains as PyBullet stores them (the same URDF for every foot), in the platform frame B
        chains = read_back_chains(pb, foot0, list(range(n_joints)), self._u1, self._pr, park, np.eye(3))
        self._b_sim_m = chains.base_joints_m
        self._chain_rot_sim = chains.frames
        self.length_offsets_m = np.tile(chains.length_offsets_m, (self.n_legs, 1))
        self._tip_in_com = chains.tip_in_com_m
        # closures: upper end of cylinder (k, i) to body point hip_k + R_hip_k a_i (body COM = frame origin)
        self._a_body_m = np.array([self._hips[k] + self._a_m @ self._hip_rot[k].T for k in range(self.n_legs)])
        self._constraint_ids = []
        for k, foot in enumerate(self._foot_ids):
            for i in range(m):
                cid = pb.createConstraint(foot, self._pr[i], self._body_id, -1, pybullet.JOINT_POINT2POINT,
                                          [0.0, 0.0, 0.0], self._tip_in_com[i].tolist(),
                                          self._a_body_m[k, i].tolist())
                pb.changeConstraint(cid, maxForce=1e9, erp=cfg.erp)
                self._constraint_ids.append(cid)
        self._foot_links = list(range(n_joints))
        self._foot_link_masses = np.array([pb.getDynamicsInfo(foot0, j)[0] for j in self._foot_links])
        self._foot_base_mass = float(pb.getDynamicsInfo(foot0, -1)[0])
        self._cross_mass_kg = float(self._foot_link_masses[self._u1[0]])
        self._body_masses = np.array([pb.getDynamicsInfo(self._body_id, j)[0]
                                      for j in range(-1, pb.getNumJoints(self._body_id))])
        self._colour()
        # bound once: the hot loop skips BulletClient's per-call attribute lookup
        self._step_simulation = pb.stepSimulation
        self._set_joint_forces = pb.setJointMotorControlArray
        self._get_joint_states = pb.getJointStates
        self._get_base_pose = pb.getBasePositionAndOrientation
        self._get_base_velocity = pb.getBaseVelocity
        self._matrix_from_quaternion = pb.getMatrixFromQuaternion

    def _build_terrain(self) -> list[int]:
        """Ground plane at z = 0 (collision plane, thin box for drawing) plus the terrain's features."""
        pb = self._bc
        terrain = self.config.terrain
        plane_shape = pb.createCollisionShape(pybullet.GEOM_PLANE)
        plane_visual = pb.createVisualShape(pybullet.GEOM_BOX, halfExtents=[25.0, 25.0, 0.005],
                                            visualFramePosition=[0.0, 0.0, -0.005], rgbaColor=[0.75, 0.78, 0.72, 1])
        ids = [pb.createMultiBody(0.0, plane_shape, plane_visual, [0.0, 0.0, 0.0])]
        for step in terrain.steps:
            half = [0.5 * step.size_m[0], 0.5 * step.size_m[1], 0.5 * step.height_m]
            shape = pb.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
            visual = pb.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[0.55, 0.5, 0.45, 1])
            ids.append(pb.createMultiBody(0.0, shape, visual, [step.centre_m[0], step.centre_m[1], half[2]],
                                          pb.getQuaternionFromEuler([0.0, 0.0, step.yaw_rad])))
        if terrain.kind == "heightfield":
            heights = np.asarray(terrain.heights_m, dtype=float)
            rows, cols = heights.shape
            shape = pb.createCollisionShape(pybullet.GEOM_HEIGHTFIELD,
                                            meshScale=[terrain.cell_size_m, terrain.cell_size_m, 1.0],
                                            heightfieldData=heights.ravel().tolist(),
                                            numHeightfieldRows=cols, numHeightfieldColumns=rows)
            # Bullet centres the field on the middle of its height range
            centre_z = 0.5 * (float(heights.min()) + float(heights.max()))
            ids.append(pb.createMultiBody(0.0, shape, -1, [terrain.origin_m[0], terrain.origin_m[1], centre_z]))
            pb.changeVisualShape(ids[-1], -1, rgbaColor=[0.55, 0.5, 0.45, 1])
        for body in ids:
            pb.changeDynamics(body, -1, lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0,
                              restitution=0.0)
        return ids

    def _colour(self) -> None:
        """Colours for the GUI and the TinyRenderer frames."""
        pb = self._bc
        pb.changeVisualShape(self._body_id, -1, rgbaColor=[0.35, 0.45, 0.6, 1])
        if self._payload_link is not None:
            pb.changeVisualShape(self._body_id, self._payload_link, rgbaColor=[0.7, 0.55, 0.3, 1])
        for foot in self._foot_ids:
            pb.changeVisualShape(foot, -1, rgbaColor=[0.9, 0.5, 0.15, 1])
            pb.changeVisualShape(foot, self._wheel, rgbaColor=[0.08, 0.08, 0.08, 1])
            for i in range(self.n_actuators):
                pb.changeVisualShape(foot, self._u2[i], rgbaColor=[0.8, 0.8, 0.82, 1])
                pb.changeVisualShape(foot, self._pr[i], rgbaColor=[0.25, 0.25, 0.28, 1])

    def urdf_texts(self) -> tuple[str, str]:
        """URDF texts of the body (body box and payload) and of one foot (platform, wheel, six chains)."""
        robot, cfg, leg = self.robot, self.config, self.leg
        sx, sy, sz = robot.body_size_m
        ixx, iyy, izz = (float(v) for v in robot.body_inertia_kgm2())
        box = f'<box size="{sx!r} {sy!r} {sz!r}"/>'
        parts = ['<?xml version="1.0"?>', '<robot name="naza_body">', '  <link name="body">',
                 f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{robot.body_mass_kg!r}"/>'
                 f'<inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" izz="{izz!r}"/></inertial>',
                 f'    <visual><origin xyz="0 0 0"/><geometry>{box}</geometry></visual>',
                 f'    <collision><origin xyz="0 0 0"/><geometry>{box}</geometry></collision>', '  </link>']
        if robot.payload_kg > 0.0:
            side = max(2.0 * robot.payload_height_m, _TINY_PAYLOAD_SIDE_M)
            inertia = robot.payload_kg * side * side / 6.0                 # cube about its centre
            z = 0.5 * sz + robot.payload_height_m
            parts += ['  <joint name="payload_mount" type="fixed">', '    <parent link="body"/>',
                      '    <child link="payload"/>', f'    <origin xyz="0 0 {z!r}" rpy="0 0 0"/>', '  </joint>',
                      '  <link name="payload">',
                      f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{robot.payload_kg!r}"/>'
                      f'<inertia ixx="{inertia!r}" ixy="0" ixz="0" iyy="{inertia!r}" iyz="0" izz="{inertia!r}"/>'
                      '</inertial>',
                      f'    <visual><origin xyz="0 0 0"/><geometry><box size="{side!r} {side!r} {side!r}"/>'
                      '</geometry></visual>', '  </link>']
        parts.append('</robot>')
        px, py, pz = leg.platform_inertia_kgm2
        r, w, mw = robot.wheel_radius_m, robot.wheel_width_m, robot.wheel_mass_kg
        i_axle, i_trans = 0.5 * mw * r * r, mw * (3.0 * r * r + w * w) / 12.0
        cyl = f'<cylinder radius="{r!r}" length="{w!r}"/>'
        half_pi = repr(0.5 * math.pi)
        foot = ['<?xml version="1.0"?>', '<robot name="naza_foot">', '  <link name="platform">',
                f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{leg.platform_mass_kg!r}"/>'
                f'<inertia ixx="{px!r}" ixy="0" ixz="0" iyy="{py!r}" iyz="0" izz="{pz!r}"/></inertial>',
                f'    <visual><origin xyz="0 0 0"/><geometry><cylinder radius="{0.5 * leg.platform_diameter_m!r}" '
                'length="0.02"/></geometry></visual>', '  </link>',
                '  <joint name="wheel" type="continuous">', '    <parent link="platform"/>',
                '    <child link="wheel"/>',
                f'    <origin xyz="0 0 {-self._axle_m!r}" rpy="0 0 0"/>', '    <axis xyz="0 1 0"/>', '  </joint>',
                '  <link name="wheel">',
                f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mw!r}"/>'
                f'<inertia ixx="{i_trans!r}" ixy="0" ixz="0" iyy="{i_axle!r}" iyz="0" izz="{i_trans!r}"/></inertial>',
                f'    <visual><origin xyz="0 0 0" rpy="{half_pi} 0 0"/><geometry>{cyl}</geometry></visual>',
                f'    <collision><origin xyz="0 0 0" rpy="{half_pi} 0 0"/><geometry>{cyl}</geometry></collision>',
                '  </link>']
        foot += rising_chain_urdf(leg, cfg, self.actuator, "platform", self._b_m, rising_chain_frames(leg))
        foot.append('</robot>')
        return "\n".join(parts) + "\n", "\n".join(foot) + "\n"

    # Standing poses -------------------------------------------------------------------
    def standing_foot_poses(self, foot_z_leg: float | None = None) -> np.ndarray:
        """Feet straight below their bases, level, at ``foot_z_leg`` (neutral when None): ``(n_legs, 6)``."""
        poses = np.tile(self.leg.neutral_pose(), (self.n_legs, 1))
        if foot_z_leg is not None:
            _check_number("foot_z_leg", foot_z_leg, -math.inf, strict=True)
            poses[:, 2] = foot_z_leg
        return poses

    def standing_body_pose(self, foot_z_leg: float | None = None) -> np.ndarray:
        """Level body pose ``(6,)`` over the world origin that puts every wheel exactly on flat ground.

        With each foot straight below its base at ``foot_z_leg`` in the leg frame (neutral
        z when None), the lowest point of each wheel touches z = 0.

        Raises:
            ConfigError: the hips do not lie in one horizontal plane, so no level body puts
                all wheels on the ground with the same foot height.
        """
        z_leg = self.leg.neutral_pose()[2] if foot_z_leg is None else float(foot_z_leg)
        heights = -(self._hips[:, 2] + z_leg) + self.robot.foot_to_wheel_contact_m()
        if float(np.ptp(heights)) > 1e-9:
            raise ConfigError(f"hips at different heights {self._hips[:, 2].tolist()} m: no level standing pose "
                              "with one foot height; pass per-leg foot poses to reset instead")
        return np.array([0.0, 0.0, float(heights[0]), 0.0, 0.0, 0.0])

    # Reset ----------------------------------------------------------------------------
    def reset(self, t_s: float = 0.0, body_pose: np.ndarray | None = None,
              foot_poses_leg: np.ndarray | None = None) -> list[LegSensors]:
        """Place the body and every foot at rest, every chain closed by inverse kinematics.

        Thrusts are zeroed and every wheel is locked.

        Args:
            t_s: plant time after the reset (s).
            body_pose: body pose ``(6,)`` in the world; :meth:`standing_body_pose` when None.
            foot_poses_leg: foot (platform) poses ``(n_legs, 6)``, each in its leg's frame N_k;
                :meth:`standing_foot_poses` when None.

        Returns:
            The reading at the new state.

        Raises:
            WorkspaceError: a foot pose violates its leg's stroke, cone or conditioning limits,
                or a wheel would start inside the terrain (both checked before anything moves).
            ValueError: wrong shapes, or NaN/inf in the poses.
        """
        body = self.standing_body_pose() if body_pose is None else np.asarray(body_pose, dtype=float)
        feet = self.standing_foot_poses() if foot_poses_leg is None else np.asarray(foot_poses_leg, dtype=float)
        if body.shape != (6,):
            raise ValueError(f"body_pose must have shape (6,), got {body.shape}")
        if feet.shape != (self.n_legs, 6):
            raise ValueError(f"foot_poses_leg must have shape ({self.n_legs}, 6), got {feet.shape}")
        require_finite("body_pose", body)
        iks = []
        for k in range(self.n_legs):
            require_finite(f"{self._names[k]} foot pose", feet[k])
            iks.append(self.kins[k].inverse_checked(feet[k]))
        pb = self._bc
        saved = pb.saveState()
        try:
            self._place(body, iks)
            self._check_clear_of_terrain()
        except BaseException:
            pb.restoreState(saved)
            raise
        finally:
            pb.removeState(saved)
            self._state_cache.clear()
        for k, ik in enumerate(iks):
            lightest = float(np.linalg.eigvalsh(self.mechanism.actuator_inverse_mass(ik))[-1])
            self._slope_dt[k, 0] = self._dt_s * lightest * _FRICTION_MODE_MARGIN
        self._thrust[:] = 0.0
        self._friction[:] = 0.0
        for k in range(self.n_legs):
            self.set_wheel_mode(k, "locked")
        self._rng = np.random.default_rng(self.config.imu_noise.seed)
        self.t_s = float(t_s)
        self._next_frame_s = self.t_s
        self._frame_index = 0
        return self.read()

    def _place(self, body_pose: np.ndarray, iks: list[LegIK]) -> None:
        pb = self._bc
        r_b = rpy_to_matrix(*body_pose[3:])
        p_b = body_pose[:3]
        pb.resetBasePositionAndOrientation(self._body_id, p_b.tolist(), matrix_to_quaternion(r_b))
        pb.resetBaseVelocity(self._body_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        zero = np.zeros(3)
        for k, ik in enumerate(iks):
            foot = self._foot_ids[k]
            # each chain from PyBullet's own platform joint (b_i up to float rounding) up to a_i, in B
            rot = ik.rotation
            up = (self._a_m - ik.position_m) @ rot - self._b_sim_m          # R^T (a_i - r) - b_i, (6, 3)
            lengths = np.linalg.norm(up, axis=1)
            units = up / lengths[:, None]
            for i in range(self.n_actuators):
                q1, q2, _, _ = u_joint_state(self._chain_rot_sim[i], units[i], zero, float(lengths[i]))
                pb.resetJointState(foot, self._u1[i], q1, 0.0)
                pb.resetJointState(foot, self._u2[i], q2, 0.0)
                pb.resetJointState(foot, self._pr[i], float(lengths[i] - self.length_offsets_m[k, i]), 0.0)
            r_n = r_b @ self._hip_rot[k]
            p_foot = p_b + r_b @ self._hips[k] + r_n @ ik.position_m
            pb.resetBasePositionAndOrientation(foot, p_foot.tolist(), matrix_to_quaternion(r_n @ rot))
            pb.resetBaseVelocity(foot, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
            pb.resetJointState(foot, self._wheel, 0.0, 0.0)

    def _check_clear_of_terrain(self) -> None:
        pb = self._bc
        tol = self.config.penetration_tolerance_m
        for k, foot in enumerate(self._foot_ids):
            for ground in self._terrain_ids:
                points = pb.getClosestPoints(foot, ground, 0.0, linkIndexA=self._wheel)
                depth = -min((p[8] for p in points), default=0.0)
                if depth > tol:
                    raise WorkspaceError(f"{self._names[k]}: the wheel would start {depth * 1e3:.2f} mm inside the "
                                         f"terrain (tolerance penetration_tolerance_m={tol} m); raise the body")

    # RobotPlant -----------------------------------------------------------------------
    # The queries below are made once per physics state: RobotRun, the host and the friction
    # law ask for the same state several times per tick. Each is cached in _state_cache as
    # read-only arrays until the next physics step or reset; the public methods return copies.
    def _body_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Body position ``(3,)``, rotation ``(3, 3)``, velocity ``(3,)``, omega ``(3,)`` (world; read-only)."""
        got = self._state_cache.get("body")
        if got is None:
            pos, quat = self._get_base_pose(self._body_id)
            lin, ang = self._get_base_velocity(self._body_id)
            got = _read_only(np.array(pos), np.array(self._matrix_from_quaternion(quat)).reshape(3, 3),
                             np.array(lin), np.array(ang))
            self._state_cache["body"] = got
        return got

    def _feet(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Feet positions ``(n, 3)``, rotations ``(n, 3, 3)``, velocities and omegas ``(n, 3)`` (world; read-only)."""
        got = self._state_cache.get("feet")
        if got is None:
            poses = [self._get_base_pose(foot) for foot in self._foot_ids]
            twists = [self._get_base_velocity(foot) for foot in self._foot_ids]
            matrix = self._matrix_from_quaternion
            rot = np.array([matrix(p[1]) for p in poses]).reshape(self.n_legs, 3, 3)
            got = _read_only(np.array([p[0] for p in poses]), rot, np.array([t[0] for t in twists]),
                             np.array([t[1] for t in twists]))
            self._state_cache["feet"] = got
        return got

    def _joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`joint_states`, the cached read-only arrays."""
        got = self._state_cache.get("joints")
        if got is None:
            shape = (self.n_legs, self.n_actuators)
            states = [s for foot in self._foot_ids for s in self._get_joint_states(foot, self._pr)]
            got = _read_only(np.array([s[0] for s in states]).reshape(shape),
                             np.array([s[1] for s in states]).reshape(shape))
            self._state_cache["joints"] = got
        return got

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Prismatic positions ``(n_legs, 6)`` (m, 0 at the closed length) and velocities ``(n_legs, 6)`` (m/s)."""
        self._require_open()
        q, dq = self._joint_states()
        return q.copy(), dq.copy()

    def read(self) -> list[LegSensors]:
        """Every leg's encoders plus ground truth (index = leg).

        Per leg: ``lengths_m`` ``(6,)`` and ``rates_mps`` ``(6,)`` of its actuators;
        ``true_pose`` ``(6,)``: the foot (platform centroid) pose in the leg's frame N_k, which
        moves with the body; ``true_twist`` ``(6,)``: [rdot; omega] of the foot relative to N_k,
        in N_k (rdot the rate of the position in N_k, so that ldot = J_p^T true_twist).
        """
        self._require_open()
        q, dq = self._joint_states()
        lengths = q + self.length_offsets_m
        dq = dq.copy()
        p_b, r_b, v_b, w_b = self._body_frame()
        p_f, r_f, v_f, w_f = self._feet()
        r_nt = (r_b @ self._hip_rot_arr).transpose(0, 2, 1)     # world -> N_k, (n, 3, 3)
        rel = p_f - p_b                                          # (n, 3) world
        v_rel = v_f - v_b - cross_rows(np.broadcast_to(w_b, rel.shape), rel)   # foot velocity seen from the body
        r_rel = r_nt @ r_f                                       # B_k -> N_k
        out = np.empty((self.n_legs, 12))
        out[:, 0:3] = np.einsum("kij,kj->ki", r_nt, rel) - self._hip_in_leg
        out[:, 3] = np.arctan2(r_rel[:, 2, 1], r_rel[:, 2, 2])
        out[:, 4] = np.arcsin(np.clip(-r_rel[:, 2, 0], -1.0, 1.0))
        out[:, 5] = np.arctan2(r_rel[:, 1, 0], r_rel[:, 0, 0])
        out[:, 6:9] = np.einsum("kij,kj->ki", r_nt, v_rel)
        out[:, 9:12] = np.einsum("kij,kj->ki", r_nt, w_f - w_b)
        t_s = self.t_s
        return [LegSensors(t_s, lengths[k], dq[k], out[k, :6], out[k, 6:]) for k in range(self.n_legs)]

    def apply(self, thrusts: Any) -> None:
        """Set the thrusts (N, positive extends) held over the next :meth:`advance`.

        Args:
            thrusts: ``(n_legs, 6)`` array or a list of ``(6,)`` arrays, row k = leg k. Not
                clipped (the controller clips to thrust_limit_n).

        Raises:
            ValueError: wrong shape.
            NonFiniteInputError: NaN or inf, naming the leg and the actuators.
        """
        try:
            arr = np.asarray(thrusts, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"thrusts must be ({self.n_legs}, {self.n_actuators}) numbers: {exc}") from None
        if arr.shape != (self.n_legs, self.n_actuators):
            raise ValueError(f"thrusts must have shape ({self.n_legs}, {self.n_actuators}), got {arr.shape}")
        finite = np.isfinite(arr)
        if not finite.all():
            k = int(np.flatnonzero(~finite.all(axis=1))[0])
            bad = np.flatnonzero(~finite[k])
            raise NonFiniteInputError(f"{self._names[k]} thrust holds non-finite values at actuators "
                                      f"{bad.tolist()}: {arr[k, bad].tolist()}")
        self._thrust[:] = arr

    def advance(self) -> None:
        """Advance one control period: ``substeps`` physics steps, thrust and friction set before each."""
        self._require_open()
        thrust = self._thrust
        forces = thrust.tolist()
        for _ in range(self.config.substeps):
            if self.config.friction:
                _, rates = self._joint_states()          # the first sub-step reuses read()'s query
                self._friction = actuator_friction_n(self.leg, self.config.stribeck_velocity_mps, rates, thrust,
                                                     self._slope_dt)
                forces = (thrust + self._friction).tolist()
            # TORQUE_CONTROL acts for one stepSimulation only: set it before every sub-step
            for k, foot in enumerate(self._foot_ids):
                self._set_joint_forces(foot, self._pr, pybullet.TORQUE_CONTROL, forces=forces[k])
            self._step_simulation()
            self._state_cache.clear()
        self.t_s += self.sample_time_s
        if self._frames and self.t_s >= self._next_frame_s - 1e-12:
            self._frame()

    # Body, feet, wheels ---------------------------------------------------------------
    def body_state(self) -> tuple[np.ndarray, np.ndarray]:
        """True body pose ``(6,)`` (world) and twist ``(6,)`` [v (m/s, world); omega (rad/s, world)]."""
        self._require_open()
        got = self._state_cache.get("body_state")
        if got is None:
            p_b, r_b, v_b, w_b = self._body_frame()
            got = _read_only(np.concatenate([p_b, matrix_to_rpy(r_b)]), np.concatenate([v_b, w_b]))
            self._state_cache["body_state"] = got
        return got[0].copy(), got[1].copy()

    def imu(self) -> tuple[np.ndarray, np.ndarray]:
        """Body pose ``(6,)`` and twist ``(6,)`` as :meth:`body_state`, plus the configured noise."""
        pose, twist = self.body_state()
        noise = self.config.imu_noise
        if noise.enabled:
            std_pose = np.repeat([noise.position_m, noise.angle_rad], 3)
            std_twist = np.repeat([noise.velocity_mps, noise.rate_radps], 3)
            pose = pose + self._rng.normal(0.0, 1.0, 6) * std_pose
            twist = twist + self._rng.normal(0.0, 1.0, 6) * std_twist
        return pose, twist

    def foot_contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Wheel-ground contact after the last physics step.

        Returns:
            ``(n_legs,)`` bool (normal force above ``contact_force_threshold_n``) and the
            wheels' ground normal forces ``(n_legs,)`` (N).
        """
        self._require_open()
        got = self._state_cache.get("contacts")
        if got is None:
            # one query of every contact point, summed per wheel in PyBullet's order (the same
            # sums as one getContactPoints(bodyA=foot, linkIndexA=wheel) per foot)
            forces = np.zeros(self.n_legs)
            terrain = set(self._terrain_ids)
            leg_of = {foot: k for k, foot in enumerate(self._foot_ids)}
            wheel = self._wheel
            for p in self._bc.getContactPoints():
                body_a, body_b, link_a, link_b = p[1], p[2], p[3], p[4]
                if link_a == wheel and body_a in leg_of and body_b in terrain:
                    forces[leg_of[body_a]] += p[9]
                elif link_b == wheel and body_b in leg_of and body_a in terrain:
                    forces[leg_of[body_b]] += p[9]
            got = _read_only(forces > self.config.contact_force_threshold_n, forces)
            self._state_cache["contacts"] = got
        return got[0].copy(), got[1].copy()

    def body_contact_n(self) -> float:
        """Normal force (N) of the body box on the terrain after the last step: > 0 means it fell."""
        pb = self._bc
        terrain = set(self._terrain_ids)
        return float(sum(p[9] for p in pb.getContactPoints(bodyA=self._body_id, linkIndexA=-1) if p[2] in terrain))

    def wheel_clearance_m(self) -> np.ndarray:
        """Distance ``(n_legs,)`` (m) of each wheel from the terrain now (negative: penetration)."""
        pb = self._bc
        out = np.full(self.n_legs, math.inf)
        for k, foot in enumerate(self._foot_ids):
            for ground in self._terrain_ids:
                for p in pb.getClosestPoints(foot, ground, 1.0, linkIndexA=self._wheel):
                    out[k] = min(out[k], p[8])
        return out

    def foot_world_poses(self) -> np.ndarray:
        """Foot (platform centroid) poses ``(n_legs, 6)`` in the world."""
        self._require_open()
        p_f, r_f, _, _ = self._feet()
        return np.array([np.concatenate([p_f[k], matrix_to_rpy(r_f[k])]) for k in range(self.n_legs)])

    def set_wheel_mode(self, leg: int, mode: str, speed_radps: float = 0.0) -> None:
        """Lock a wheel (foot mode) or drive it at a speed (wheel mode).

        Args:
            leg: leg index.
            mode: ``locked`` (held by up to brake_torque_nm) or ``velocity`` (hub motor at
                ``speed_radps``, up to wheel_torque_limit_nm). A positive speed rolls the foot
                along its platform's +x axis (forward for the default layout).
            speed_radps: wheel speed relative to the platform (rad/s), velocity mode only.
        """
        if not isinstance(leg, int) or isinstance(leg, bool) or not 0 <= leg < self.n_legs:
            raise ValueError(f"leg must be an integer in [0, {self.n_legs - 1}], got {leg!r}")
        if mode not in WHEEL_MODES:
            raise ValueError(f"wheel mode must be one of {WHEEL_MODES}, got {mode!r}")
        speed = float(speed_radps)
        if not math.isfinite(speed):
            raise NonFiniteInputError(f"{self._names[leg]} wheel speed must be finite, got {speed_radps!r}")
        if mode == "locked":
            speed, torque = 0.0, self.config.brake_torque_nm
        else:
            torque = self.config.wheel_torque_limit_nm
        self._bc.setJointMotorControl2(self._foot_ids[leg], self._wheel, pybullet.VELOCITY_CONTROL,
                                       targetVelocity=speed, force=torque)
        self._wheel_modes[leg] = mode
        self._wheel_targets[leg] = speed

    def wheel_modes(self) -> list[tuple[str, float]]:
        """(mode, target speed rad/s) of every wheel."""
        return [(m, float(s)) for m, s in zip(self._wheel_modes, self._wheel_targets, strict=True)]

    def wheel_speeds(self) -> np.ndarray:
        """Wheel speeds ``(n_legs,)`` relative to their platforms (rad/s)."""
        pb = self._bc
        return np.array([pb.getJointState(foot, self._wheel)[1] for foot in self._foot_ids])

    # Diagnostics ----------------------------------------------------------------------
    def closure_errors_m(self) -> np.ndarray:
        """Distance ``(n_legs, 6)`` (m) between every cylinder's upper end and its body joint."""
        pb = self._bc
        tips = np.array([[s[4] for s in pb.getLinkStates(foot, self._pr, computeForwardKinematics=1)]
                         for foot in self._foot_ids])
        p_b, r_b, _, _ = self._body_frame()
        joints = p_b + self._a_body_m @ r_b.T
        return np.linalg.norm(tips - joints, axis=2)

    def closure_error_m(self) -> float:
        """Largest distance (m) over all closures between a cylinder's upper end and its body joint."""
        return float(self.closure_errors_m().max())

    def actuator_forces_n(self) -> np.ndarray:
        """The thrusts last applied ``(n_legs, 6)`` (N), friction excluded."""
        return self._thrust.copy()

    def friction_forces_n(self) -> np.ndarray:
        """Actuator friction ``(n_legs, 6)`` (N) of the last physics sub-step (0 with friction off)."""
        return self._friction.copy()

    def leg_iks(self) -> list[LegIK]:
        """Inverse kinematics of every leg at its true foot pose in its leg frame."""
        p_b, r_b, _, _ = self._body_frame()
        p_f, r_f, _, _ = self._feet()
        out = []
        for k in range(self.n_legs):
            r_n = r_b @ self._hip_rot[k]
            pos = r_n.T @ (p_f[k] - p_b) - self._hip_rot[k].T @ self._hips[k]
            out.append(self.kins[k].inverse_rt(pos, r_n.T @ r_f[k]))
        return out

    def masses_kg(self) -> dict[str, float]:
        """Masses in the simulation (kg): body, payload, crosses, cylinders, pistons, platforms, wheels, total."""
        n, m = self.n_legs, self.n_actuators
        leg, robot = self.leg, self.robot
        crosses = n * (float(self._foot_link_masses.sum()) - m * (leg.cylinder_mass_kg + leg.piston_mass_kg)
                       - robot.wheel_mass_kg)
        out = {"body": float(self._body_masses[0]), "payload": float(self._body_masses[1:].sum()),
               "crosses": crosses, "cylinders": n * m * leg.cylinder_mass_kg, "pistons": n * m * leg.piston_mass_kg,
               "platforms": n * self._foot_base_mass, "wheels": n * robot.wheel_mass_kg}
        out["total"] = sum(out.values())
        return out

    def centre_of_mass_m(self) -> np.ndarray:
        """Centre of mass ``(3,)`` of the whole robot in the world (m)."""
        pb = self._bc
        p_b, _, _, _ = self._body_frame()
        moment = self._body_masses[0] * p_b
        if self._payload_link is not None:
            moment = moment + self._body_masses[1] * np.array(pb.getLinkState(self._body_id, self._payload_link,
                                                                             computeForwardKinematics=1)[0])
        p_f, _, _, _ = self._feet()
        for k, foot in enumerate(self._foot_ids):
            states = pb.getLinkStates(foot, self._foot_links, computeForwardKinematics=1)
            moment = moment + self._foot_base_mass * p_f[k] + self._foot_link_masses @ np.array([s[0] for s in states])
        return moment / self.masses_kg()["total"]

    def wheel_contact_points_m(self) -> np.ndarray:
        """Lowest point ``(n_legs, 3)`` of every wheel in the world (its contact on flat ground) (m)."""
        p_f, r_f, _, _ = self._feet()
        up = np.array([0.0, 0.0, 1.0])
        out = np.empty((self.n_legs, 3))
        for k in range(self.n_legs):
            centre = p_f[k] - self._axle_m * r_f[k][:, 2]
            axle = r_f[k][:, 1]
            radial = up - (up @ axle) * axle
            out[k] = centre - self.robot.wheel_radius_m * radial / np.linalg.norm(radial)
        return out

    def ground_reactions_n(self) -> np.ndarray:
        """Static ground forces ``(n_legs, 3)`` (N, world) at the wheel contacts that carry the robot.

        The least-norm forces G_k at the wheels' lowest points with sum G_k = M g e_z and no
        net moment about the centre of mass (statically indeterminate with more than three
        feet: the least-norm choice shares the load evenly on a symmetric layout).
        """
        contacts = self.wheel_contact_points_m()
        com = self.centre_of_mass_m()
        weight = self.masses_kg()["total"] * GRAVITY_MPS2
        n = self.n_legs
        a = np.zeros((6, 3 * n))
        for k in range(n):
            a[:3, 3 * k:3 * k + 3] = np.eye(3)
            r = contacts[k] - com
            a[3:, 3 * k:3 * k + 3] = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
        b = np.array([0.0, 0.0, weight, 0.0, 0.0, 0.0])
        sol, *_ = np.linalg.lstsq(a, b, rcond=None)
        return sol.reshape(n, 3)

    def static_thrusts_n(self, ground_forces_n: np.ndarray | None = None) -> np.ndarray:
        """Thrusts ``(n_legs, 6)`` (N) that hold the robot still at its current state.

        Per leg k, the platform and wheel in static balance in N_k: J_p f = -(w_g + w_wheel +
        w_ground), with w_g the platform's and the actuators' weights
        (:class:`sim.pybullet_leg.LegMechanism`, gravity along the body's tilt), w_wheel the
        weights of the wheel at its axle and of the U-joint crosses at b_i, and w_ground the
        ground force at the wheel's lowest point.

        Args:
            ground_forces_n: ground force on each wheel ``(n_legs, 3)`` (N, world);
                :meth:`ground_reactions_n` when None. Zeros give the thrusts of feet in the air.
        """
        ground = self.ground_reactions_n() if ground_forces_n is None else np.asarray(ground_forces_n, dtype=float)
        if ground.shape != (self.n_legs, 3):
            raise ValueError(f"ground_forces_n must have shape ({self.n_legs}, 3), got {ground.shape}")
        require_finite("ground_forces_n", ground)
        _, r_b, _, _ = self._body_frame()
        contacts = self.wheel_contact_points_m()
        p_f, _, _, _ = self._feet()
        out = np.empty((self.n_legs, self.n_actuators))
        weight_wheel = self.robot.wheel_mass_kg * GRAVITY_MPS2
        for k, ik in enumerate(self.leg_iks()):
            r_n = r_b @ self._hip_rot[k]
            up = r_n.T @ np.array([0.0, 0.0, 1.0])
            axle_c = -self._axle_m * ik.rotation[:, 2]                 # wheel centre from C, in N_k
            f_wheel = -weight_wheel * up
            f_ground = r_n.T @ ground[k]
            contact_c = r_n.T @ (contacts[k] - p_f[k])
            f_cross = -self._cross_mass_kg * GRAVITY_MPS2 * up            # each U-joint cross at b_i
            wrench = np.concatenate([f_wheel + f_ground + self.n_actuators * f_cross,
                                     np.cross(axle_c, f_wheel) + np.cross(contact_c, f_ground)
                                     + np.cross(ik.rho_m.sum(axis=0), f_cross)])
            out[k] = self.mechanism.static_thrust_n(ik, up, wrench)
        return out

    def weight_carried_n(self) -> WeightBalance:
        """Vertical balance of the body under the last applied thrusts at the current state."""
        leg = self.leg
        _, r_b, _, _ = self._body_frame()
        g = GRAVITY_MPS2
        act = self.actuator
        vertical = hang = 0.0
        for k, ik in enumerate(self.leg_iks()):
            units_w = ik.unit @ (r_b @ self._hip_rot[k]).T             # (6, 3) world
            nz = units_w[:, 2]
            vertical += float(-(self._thrust[k] * nz).sum())
            # the actuator's weight on its body-side joint (derivation in docs/pybullet-robot.md)
            k_t = (act.cylinder_mass_kg * act.cylinder_com_m
                   + act.piston_mass_kg * (ik.lengths_m - act.piston_com_m)) / ik.lengths_m
            hang += float(((act.cylinder_mass_kg + act.piston_mass_kg) * g - act.piston_mass_kg * g * nz**2
                           - k_t * g * (1.0 - nz**2)).sum())
        masses = self.masses_kg()
        _, normals = self.foot_contacts()
        return WeightBalance(
            actuator_vertical_n=vertical,
            carried_weight_n=(masses["body"] + masses["payload"]) * g,
            actuator_hang_n=hang,
            actuator_weight_n=self.n_legs * leg.n_actuators * (leg.cylinder_mass_kg + leg.piston_mass_kg) * g,
            contact_normal_n=float(normals.sum()),
            total_weight_n=masses["total"] * g,
        )

    # Rendering ------------------------------------------------------------------------
    def render_rgb(self, width: int = 640, height: int = 480) -> np.ndarray:
        """Image ``(height, width, 3)`` uint8 from TinyRenderer, the camera following the body."""
        pb = self._bc
        cfg = self.config
        target, _, _, _ = self._body_frame()
        view = pb.computeViewMatrixFromYawPitchRoll(cameraTargetPosition=target.tolist(),
                                                    distance=cfg.camera_distance_m, yaw=cfg.camera_yaw_deg,
                                                    pitch=cfg.camera_pitch_deg, roll=0.0, upAxisIndex=2)
        proj = pb.computeProjectionMatrixFOV(fov=50.0, aspect=width / height, nearVal=0.05, farVal=60.0)
        _, _, rgba, _, _ = pb.getCameraImage(width, height, view, proj, renderer=pybullet.ER_TINY_RENDERER,
                                             shadow=1, lightDirection=[1.0, 1.0, 2.0])
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def render_png(self, path: str | os.PathLike[str], width: int = 640, height: int = 480) -> str:
        """Write a PNG of the current state (TinyRenderer, camera following the body); return its path."""
        out = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(out))
        os.makedirs(folder, exist_ok=True)
        write_png(out, self.render_rgb(width, height))
        return out

    def _frame(self) -> None:
        """Every frame_period_s: write a PNG (frames_dir) and move the GUI's camera after the body."""
        cfg = self.config
        if cfg.frames_dir is not None:
            width, height = cfg.frame_size_px
            self.render_png(os.path.join(cfg.frames_dir, f"frame_{self._frame_index:05d}.png"), width, height)
            self._frame_index += 1
        self._next_frame_s += cfg.frame_period_s
        if cfg.gui:
            target, _, _, _ = self._body_frame()
            self._bc.resetDebugVisualizerCamera(cfg.camera_distance_m, cfg.camera_yaw_deg, cfg.camera_pitch_deg,
                                                target.tolist())

    # Export ---------------------------------------------------------------------------
    def export_urdf(self, directory: str | os.PathLike[str]) -> dict[str, str]:
        """Write the model: the open-chain body, one foot, and the closures beside them.

        Files in ``directory`` (created): ``naza_body.urdf`` (body box and payload;
        floating base), ``naza_foot.urdf`` (platform, wheel and six chains, loaded once per
        leg) and ``naza_closures.json`` (the 36 spherical joints: cylinder link and point in
        its link frame and in its centre-of-mass frame, body point, plus each foot's standing
        pose and the degree-of-freedom count). Load both URDFs with
        ``flags=URDF_USE_INERTIA_FROM_FILE``.

        Returns:
            Paths by role: ``body``, ``foot``, ``closures``.
        """
        folder = os.fspath(directory)
        os.makedirs(folder, exist_ok=True)
        paths = {"body": os.path.join(folder, "naza_body.urdf"), "foot": os.path.join(folder, "naza_foot.urdf"),
                 "closures": os.path.join(folder, "naza_closures.json")}
        body_urdf, foot_urdf = self.urdf_texts()
        body_pose = self.standing_body_pose()
        r_b = rpy_to_matrix(*body_pose[3:])
        feet = []
        for k, pose in enumerate(self.standing_foot_poses()):
            r_n = r_b @ self._hip_rot[k]
            p = body_pose[:3] + r_b @ self._hips[k] + r_n @ pose[:3]
            feet.append({"leg": k, "name": f"foot{k}", "urdf": os.path.basename(paths["foot"]),
                         "standing_position_m": p.tolist(), "standing_rpy_rad": matrix_to_rpy(r_n).tolist()})
        n, m = self.n_legs, self.n_actuators
        closures = [{"type": "point2point", "leg": k, "actuator": i,
                     "parent": f"foot{k}", "parent_urdf": os.path.basename(paths["foot"]),
                     "parent_link": f"cylinder{i}", "parent_point_link_frame_m": [0.0, 0.0, 0.0],
                     "parent_point_com_frame_m": [0.0, 0.0, self.actuator.cylinder_com_m],
                     "child": "body", "child_urdf": os.path.basename(paths["body"]), "child_link": "body",
                     "child_point_link_frame_m": self._a_body_m[k, i].tolist(),
                     "child_point_com_frame_m": self._a_body_m[k, i].tolist()}
                    for k in range(n) for i in range(m)]
        doc = {
            "standing_body_pose": body_pose.tolist(),
            "feet": feet,
            "closures": closures,
            "length_offsets_m": self.length_offsets_m.tolist(),
            "wheel_joint": "wheel",
            "dof": {"body_multibody": 6, "foot_multibody": 7 + 3 * m, "coordinates": 6 + n * (7 + 3 * m),
                    "closure_equations": 3 * n * m, "mechanism": 6 + n * m + n},
        }
        write_text(paths["body"], body_urdf)
        write_text(paths["foot"], foot_urdf)
        write_text(paths["closures"], json.dumps(doc, indent=2) + "\n")
        return paths


# A reference force law ------------------------------------------------------------------
class LengthHold:
    """The trivial force law of the tests and the benchmark (not a controller of the robot).

    f = f_static + K (l_ref - l) - D ldot per actuator, from the encoders only. With K = 0 it
    is "static thrusts plus a little damping". Some K is needed as soon as the ground pushes
    sideways (wheels driven): a leg under constant thrusts has no stiffness, its foot runs
    ahead of the body and the robot falls (docs/pybullet-robot.md).

    Args:
        static_thrusts_n: feed-forward thrusts ``(n_legs, 6)`` (N), e.g.
            :meth:`PyBulletRobot.static_thrusts_n`.
        lengths_ref_m: lengths to hold ``(n_legs, 6)`` (m).
        stiffness_npm: K (N/m).
        damping_nspm: D (N s/m).
    """

    def __init__(self, static_thrusts_n: np.ndarray, lengths_ref_m: np.ndarray, stiffness_npm: float = 0.0,
                 damping_nspm: float = 200.0) -> None:
        self.static_thrusts_n = np.array(static_thrusts_n, dtype=float)
        self.lengths_ref_m = np.array(lengths_ref_m, dtype=float)
        if self.static_thrusts_n.shape != self.lengths_ref_m.shape or self.static_thrusts_n.ndim != 2:
            raise ValueError(f"static_thrusts_n {self.static_thrusts_n.shape} and lengths_ref_m "
                             f"{self.lengths_ref_m.shape} must be equal (n_legs, n_actuators) shapes")
        require_finite("static_thrusts_n", self.static_thrusts_n)
        require_finite("lengths_ref_m", self.lengths_ref_m)
        _check_number("stiffness_npm", stiffness_npm, 0.0, strict=False)
        _check_number("damping_nspm", damping_nspm, 0.0, strict=False)
        self.stiffness_npm = float(stiffness_npm)
        self.damping_nspm = float(damping_nspm)
        self._out = np.empty_like(self.static_thrusts_n)

    def update(self, sensors: list[LegSensors]) -> np.ndarray:
        """Thrusts ``(n_legs, 6)`` (N) for the readings ``sensors`` (one per leg); the array is reused."""
        out = self._out
        for k, reading in enumerate(sensors):
            out[k] = (self.static_thrusts_n[k] + self.stiffness_npm * (self.lengths_ref_m[k] - reading.lengths_m)
                      - self.damping_nspm * reading.rates_mps)
        return out


# Helpers ----------------------------------------------------------------------------------
def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """The arrays, flagged read-only (cached state: a caller that writes into one fails loudly)."""
    for arr in arrays:
        arr.flags.writeable = False
    return arrays


def rising_chain_frames(leg: LegConfig) -> list[np.ndarray]:
    """Chain frames ``(3, 3)`` in the platform frame B: z from b_i towards a_i at neutral, x horizontal."""
    ik = Kinematics(leg).inverse(leg.neutral_pose())
    frames = []
    for n in ik.unit:
        z = -n
        x = np.cross(np.array([0.0, 0.0, 1.0]), z)
        x /= np.linalg.norm(x)
        frames.append(np.column_stack([x, np.cross(z, x), z]))
    return frames


def rising_chain_urdf(leg: LegConfig, dims: ActuatorDimensions, act: ActuatorBody, parent_link: str,
                      joints_m: np.ndarray, frames: list[np.ndarray]) -> list[str]:
    """URDF lines of six U-P chains rising from ``parent_link`` (the platform) to the body.

    Chain i: revolute ``u{i}_x`` (platform to ``cross{i}``, at b_i), revolute ``u{i}_y`` (to
    ``piston{i}``, the rod rising from b_i), prismatic ``p{i}`` (to ``cylinder{i}``, the housing,
    whose frame origin is its upper end a_i). The joint-to-joint length is the prismatic
    position plus ``length_min_m``; a positive joint force extends the actuator.

    Args:
        leg: the leg (masses, stroke, limits).
        dims: actuator sizes and whether the stroke has end stops.
        act: the actuators' mass distribution.
        parent_link: the platform link.
        joints_m: platform joints b_i ``(6, 3)`` in the platform frame (m).
        frames: chain frames ``(3, 3)`` in the platform frame (z along the actuator, upwards).
    """
    stroke = leg.length_max_m - leg.length_min_m
    lower, upper = (0.0, stroke) if dims.stroke_limits else (1.0, -1.0)   # lower > upper: no limit
    fmt = " ".join
    parts: list[str] = []
    for i in range(leg.n_actuators):
        xyz = fmt(repr(float(v)) for v in joints_m[i])
        rpy = fmt(repr(float(v)) for v in matrix_to_rpy(frames[i]))
        parts += [
            f'  <joint name="u{i}_x" type="continuous">', f'    <parent link="{parent_link}"/>',
            f'    <child link="cross{i}"/>', f'    <origin xyz="{xyz}" rpy="{rpy}"/>', '    <axis xyz="1 0 0"/>',
            '  </joint>',
            f'  <link name="cross{i}">', inertial_xml(_TINY_MASS_KG, 0.0, (_TINY_INERTIA_KGM2,) * 2), '  </link>',
            f'  <joint name="u{i}_y" type="continuous">', f'    <parent link="cross{i}"/>',
            f'    <child link="piston{i}"/>', '    <origin xyz="0 0 0" rpy="0 0 0"/>', '    <axis xyz="0 1 0"/>',
            '  </joint>',
            f'  <link name="piston{i}">', inertial_xml(act.piston_mass_kg, act.piston_com_m, act.piston_inertia_kgm2),
            visual_xml(act.piston_com_m, dims.piston_radius_m, dims.piston_length_m), '  </link>',
            f'  <joint name="p{i}" type="prismatic">', f'    <parent link="piston{i}"/>',
            f'    <child link="cylinder{i}"/>', f'    <origin xyz="0 0 {leg.length_min_m!r}" rpy="0 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{lower!r}" upper="{upper!r}" effort="{leg.thrust_limit_n!r}" '
            f'velocity="{leg.leg_speed_limit_mps!r}"/>', '  </joint>',
            f'  <link name="cylinder{i}">',
            inertial_xml(act.cylinder_mass_kg, -act.cylinder_com_m, act.cylinder_inertia_kgm2),
            visual_xml(-act.cylinder_com_m, dims.cylinder_radius_m, dims.cylinder_length_m), '  </link>',
        ]
    return parts


def write_png(path: str, rgb: np.ndarray) -> None:
    """Write an RGB image ``(height, width, 3)`` uint8 as a PNG (zlib, no extra dependency)."""
    img = np.ascontiguousarray(rgb, dtype=np.uint8)
    height, width, _ = img.shape
    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(height))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    with open(path, "wb") as fh:
        fh.write(png)


__all__ = ["ImuNoise", "LengthHold", "PyBulletRobot", "PyBulletRobotConfig", "RobotPlant", "Terrain", "TerrainStep",
           "WeightBalance", "rising_chain_frames", "rising_chain_urdf", "write_png"]
