"""An articulated 6-UPS Stewart leg in PyBullet (implements :class:`legs.interfaces.LegPlant`).

Structure (docs/pybullet-leg.md):

* multibody ``leg`` (fixed base): the base plate (frame N, at ``base_height_m`` in the world,
  z up) and six chains. Chain i: a universal joint at base joint a_i (revolute ``u{i}_x``, a
  tiny cross link, revolute ``u{i}_y``), the cylinder housing, and the prismatic joint
  ``p{i}`` along the actuator axis carrying the piston rod. The piston link's frame origin is
  the rod tip, so the joint-to-joint length is ``l_i = q_i + length_offsets_m[i]`` (q_i: the
  prismatic position, 0 at the closed length ``length_min_m``);
* multibody ``platform`` (free base): mass ``platform_mass_kg`` (+ payload at the centroid),
  inertia ``platform_inertia_kgm2`` about the centroid on the axes of frame B;
* six ``JOINT_POINT2POINT`` constraints (the spherical joints) close the chains: piston tip i
  to platform joint b_i. PyBullet takes both pivots in the bodies' centre-of-mass frames.

Chain i is built in a frame Q_i at a_i whose z axis is the actuator direction at the neutral
pose and whose x axis is horizontal, so the U-joint angles stay small over the workspace.
Thrust (positive extends) is a joint force on the prismatic joint. Actuator friction, the
numpy plant's law (:mod:`sim.leg_plant`), is added to it as an explicit joint force at every
physics sub-step. There are no collision shapes: the single-leg bench hangs in the air.

:class:`LegMechanism` is the rigid-body model of the same mechanism in closed form (mass
matrix and weight in platform twist coordinates): the reference that the tests hold the
simulation against, and the account of what the paper's model leaves out.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, fields, replace
from types import TracebackType
from typing import Any, Protocol, Self

import numpy as np

from legs.config import DEFAULT_LEG, GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError, require_finite
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics, LegIK
from legs.rotation import matrix_to_rpy, rpy_rate_matrix, skew
from sim._quiet import bullet_client, pybullet, quiet_stdout

_TINY_MASS_KG = 1e-4
"""Mass of each universal-joint cross link (a multibody link needs a mass)."""
_TINY_INERTIA_KGM2 = 1e-8
"""Principal inertia of each cross link (kg m^2)."""
_FRICTION_MODE_MARGIN = 1.2
"""Margin on the lightest mode's inverse mass (it varies by < 1 % over the workspace)."""


@dataclass(frozen=True)
class PyBulletLegConfig:
    """Options of the PyBullet leg plant (geometry, masses, friction coefficients: LegConfig)."""

    sample_time_s: float = 5e-4
    """Control period per :meth:`PyBulletLegPlant.step` (s)."""
    substeps: int = 2
    """Physics steps per control period, each of sample_time_s / substeps."""
    friction: bool = True
    """Actuator friction after Table 1 (the numpy plant's law) as a prismatic joint force."""
    stribeck_velocity_mps: float = 0.01
    """Velocity scale of the static-to-dynamic friction transition (m/s)."""
    payload_kg: float = 0.0
    """Extra point mass carried at the platform centroid (kg)."""
    base_height_m: float = 1.5
    """World height of frame N (the base plate); the platform hangs about 1 m below it (m)."""
    cylinder_length_m: float = 0.80
    """Length of each cylinder housing from its U-joint centre, a uniform solid cylinder (m)."""
    cylinder_radius_m: float = 0.04
    """Radius of the cylinder housing (m)."""
    piston_length_m: float = 0.45
    """Length of each piston rod, uniform, ending at the platform joint (m)."""
    piston_radius_m: float = 0.015
    """Radius of the piston rod (m)."""
    solver_iterations: int = 50
    """Constraint solver iterations per physics step (upper bound)."""
    solver_residual_threshold: float = 1e-12
    """The solver stops below this squared residual; PyBullet's default 1e-7 stops early
    and leaves about 1 % error in the accelerations."""
    erp: float = 0.8
    """Error reduction parameter: fraction of the loop-closure drift corrected per step."""
    stroke_limits: bool = True
    """End stops at length_min_m and length_max_m (limits of the prismatic joints)."""

    def __post_init__(self) -> None:
        for name in ("substeps", "solver_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("sample_time_s", "stribeck_velocity_mps", "base_height_m", "cylinder_length_m",
                     "cylinder_radius_m", "piston_length_m", "piston_radius_m", "solver_residual_threshold"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0.0:
                raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
        if not (isinstance(self.payload_kg, (int, float)) and math.isfinite(self.payload_kg)
                and self.payload_kg >= 0.0):
            raise ConfigError(f"payload_kg must be a finite number >= 0, got {self.payload_kg!r}")
        if not (isinstance(self.erp, (int, float)) and 0.0 <= self.erp <= 1.0):
            raise ConfigError(f"erp must lie in [0, 1], got {self.erp!r}")


class ActuatorDimensions(Protocol):
    """Sizes of the actuator bodies (fields of :class:`PyBulletLegConfig` and of the robot's config)."""

    @property
    def cylinder_length_m(self) -> float:
        """Cylinder housing length from its universal-joint end (m)."""
        ...

    @property
    def cylinder_radius_m(self) -> float:
        """Cylinder housing radius (m)."""
        ...

    @property
    def piston_length_m(self) -> float:
        """Piston rod length, ending at the platform joint (m)."""
        ...

    @property
    def piston_radius_m(self) -> float:
        """Piston rod radius (m)."""
        ...

    @property
    def stroke_limits(self) -> bool:
        """End stops at length_min_m and length_max_m."""
        ...


@dataclass(frozen=True)
class ActuatorBody:
    """Mass distribution of one actuator, shared by the URDF and :class:`LegMechanism`.

    Attributes:
        cylinder_mass_kg: housing mass m_c.
        cylinder_com_m: distance d_c of the housing's centre of mass from a_i.
        cylinder_inertia_kgm2: (transverse, axial) inertia about the housing's centre of mass.
        piston_mass_kg: rod mass m_p.
        piston_com_m: distance d_p of the rod's centre of mass behind its tip.
        piston_inertia_kgm2: (transverse, axial) inertia about the rod's centre of mass.
    """

    cylinder_mass_kg: float
    cylinder_com_m: float
    cylinder_inertia_kgm2: tuple[float, float]
    piston_mass_kg: float
    piston_com_m: float
    piston_inertia_kgm2: tuple[float, float]

    @classmethod
    def from_configs(cls, leg: LegConfig, config: ActuatorDimensions) -> "ActuatorBody":
        """Uniform solid cylinders of the configured lengths and radii."""
        return cls(
            leg.cylinder_mass_kg,
            0.5 * config.cylinder_length_m,
            solid_cylinder(leg.cylinder_mass_kg, config.cylinder_radius_m, config.cylinder_length_m),
            leg.piston_mass_kg,
            0.5 * config.piston_length_m,
            solid_cylinder(leg.piston_mass_kg, config.piston_radius_m, config.piston_length_m),
        )

    def tip_mass_matrix(self, length_m: float, unit: np.ndarray) -> np.ndarray:
        """The actuator's kinetic energy as a mass matrix at its tip, ``(3, 3)`` (kg).

        With the tip velocity v = ldot n + v_t (v_t normal to n), the actuator has
        T = 1/2 m_p ldot^2 + 1/2 m_t |v_t|^2 with the transverse mass
        m_t = (m_c d_c^2 + I_c + m_p (l - d_p)^2 + I_p) / l^2. The spin about the actuator
        axis that the U-joint imposes (axial inertia, of order 1e-3 kg m^2) is neglected.

        Args:
            length_m: joint-to-joint length l (m).
            unit: actuator direction n ``(3,)``.
        """
        m_t = (self.cylinder_mass_kg * self.cylinder_com_m**2 + self.cylinder_inertia_kgm2[0]
               + self.piston_mass_kg * (length_m - self.piston_com_m) ** 2 + self.piston_inertia_kgm2[0]) / length_m**2
        nn = np.outer(unit, unit)
        return m_t * (np.eye(3) - nn) + self.piston_mass_kg * nn

    def tip_weight_n(self, length_m: float, unit: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
        """Generalised force ``(3,)`` (N) of the actuator's weight at its tip.

        Minus the gradient, with respect to the tip, of the potential g (m_c z_c + m_p z_p),
        z_c = a_z + d_c n_z, z_p = a_z + (l - d_p) n_z (z along ``up``). The cylinder's weight
        along its axis goes into the U-joint; only its transverse part reaches the platform.

        Args:
            length_m: joint-to-joint length l (m).
            unit: actuator direction n ``(3,)``.
            up: unit vector opposite to gravity ``(3,)`` in the frame of ``unit``; +z when None.
        """
        ez = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=float)
        transverse = ez - (unit @ ez) * unit             # (1 - n n^T) up, norm sin(angle to vertical)
        grad_c = self.cylinder_com_m / length_m * transverse
        grad_p = ez - self.piston_com_m / length_m * transverse
        return -GRAVITY_MPS2 * (self.cylinder_mass_kg * grad_c + self.piston_mass_kg * grad_p)


class LegMechanism:
    """Closed-form rigid-body model of the articulated leg in platform twist coordinates.

    The equations of motion of the whole mechanism (platform, payload, six U-P actuators)
    at a pose, expressed with xi = [rdot; omega] ``(6,)`` in N:

        M(q) xidot = J_p f + w_g(q) - [0; omega x I_N omega] + (actuator velocity terms)

    with M = M_p + sum_i G_i^T M_i G_i, G_i = [I3, -skew(rho_i)] (tip velocity = G_i xi),
    M_i the actuator's tip mass matrix and w_g = platform weight + sum_i G_i^T (tip weight i).
    The paper's model is this with the actuator terms removed.

    Args:
        leg: the leg configuration.
        actuator: the actuators' mass distribution.
        payload_kg: point mass at the platform centroid (kg).
    """

    def __init__(self, leg: LegConfig, actuator: ActuatorBody, payload_kg: float = 0.0) -> None:
        self.leg = leg
        self.actuator = actuator
        self.mass_kg = leg.platform_mass_kg + payload_kg
        self._inertia = leg.inertia_matrix()

    def _tip_maps(self, ik: LegIK) -> list[np.ndarray]:
        return [np.hstack([np.eye(3), -skew(rho)]) for rho in ik.rho_m]

    def mass_matrix(self, ik: LegIK) -> np.ndarray:
        """Mass matrix M ``(6, 6)`` (kg, kg m, kg m^2) at the pose of ``ik``."""
        mass = np.zeros((6, 6))
        mass[:3, :3] = self.mass_kg * np.eye(3)
        mass[3:, 3:] = ik.rotation @ self._inertia @ ik.rotation.T
        for g, length, unit in zip(self._tip_maps(ik), ik.lengths_m, ik.unit, strict=True):
            mass += g.T @ self.actuator.tip_mass_matrix(float(length), unit) @ g
        return mass

    def weight_wrench(self, ik: LegIK, up: np.ndarray | None = None) -> np.ndarray:
        """Wrench of all the weights on the platform, [force (N); torque about C (N m)] ``(6,)``.

        Args:
            ik: inverse kinematics of the pose.
            up: unit vector opposite to gravity ``(3,)`` in N; +z (a level base) when None.
        """
        ez = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=float)
        wrench = np.concatenate([-self.mass_kg * GRAVITY_MPS2 * ez, np.zeros(3)])
        for g, length, unit in zip(self._tip_maps(ik), ik.lengths_m, ik.unit, strict=True):
            wrench += g.T @ self.actuator.tip_weight_n(float(length), unit, ez)
        return wrench

    def static_thrust_n(self, ik: LegIK, up: np.ndarray | None = None,
                        external_wrench: np.ndarray | None = None) -> np.ndarray:
        """Thrusts ``(6,)`` (N) that hold the mechanism still at the pose: J_p f = -(w_g + w_ext).

        Args:
            ik: inverse kinematics of the pose.
            up: unit vector opposite to gravity ``(3,)`` in N; +z when None.
            external_wrench: any other wrench on the platform, [force (N); torque about C
                (N m)] ``(6,)`` in N (a wheel's weight, the ground's reaction); none when None.
        """
        wrench = self.weight_wrench(ik, up)
        if external_wrench is not None:
            wrench = wrench + np.asarray(external_wrench, dtype=float)
        return np.linalg.solve(Kinematics.jacobian(ik), -wrench)

    def twist_rate(self, ik: LegIK, thrust_n: np.ndarray, omega_radps: np.ndarray) -> np.ndarray:
        """Twist acceleration xidot ``(6,)`` (m/s^2, rad/s^2), neglecting actuator velocity terms."""
        inertia_n = ik.rotation @ self._inertia @ ik.rotation.T
        wrench = Kinematics.jacobian(ik) @ thrust_n + self.weight_wrench(ik)
        wrench[3:] -= np.cross(omega_radps, inertia_n @ omega_radps)
        return np.linalg.solve(self.mass_matrix(ik), wrench)

    def actuator_inverse_mass(self, ik: LegIK) -> np.ndarray:
        """J_p^T M^-1 J_p ``(6, 6)`` (1/kg): actuator velocity change per actuator impulse."""
        jac = Kinematics.jacobian(ik)
        return jac.T @ np.linalg.solve(self.mass_matrix(ik), jac)


def solid_cylinder(mass_kg: float, radius_m: float, length_m: float) -> tuple[float, float]:
    """(transverse, axial) principal inertia of a uniform solid cylinder about its centroid."""
    return (mass_kg * (3.0 * radius_m**2 + length_m**2) / 12.0, 0.5 * mass_kg * radius_m**2)


class BulletWorld:
    """Lifecycle shared by the PyBullet worlds: the per-instance client, close, ``with``.

    Subclasses set ``self._client`` (a ``BulletClient``) in their constructor.
    """

    _client: bullet_client.BulletClient | None

    @property
    def _bc(self) -> bullet_client.BulletClient:
        client = self._client
        if client is None:
            raise RuntimeError(f"{type(self).__name__} is closed")
        return client

    def _require_open(self) -> None:
        # the cached bound functions carry the client id, which PyBullet reuses after a close
        if self._client is None:
            raise RuntimeError(f"{type(self).__name__} is closed")

    def close(self) -> None:
        """Disconnect the PyBullet world (idempotent)."""
        if self._client is not None:
            self._client.disconnect()
            self._client = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class PyBulletLegPlant(BulletWorld):
    """One articulated leg in its own PyBullet world (DIRECT); a :class:`legs.interfaces.LegPlant`.

    Args:
        leg: geometry, masses, limits and friction of the leg.
        config: plant options (defaults when None).
        **overrides: single fields of :class:`PyBulletLegConfig` replaced on ``config``
            (``PyBulletLegPlant(leg, friction=False)``); an unknown name raises ConfigError.

    Attributes:
        sample_time_s: control period per :meth:`step` (s).
        t_s: plant time (s).
        length_offsets_m: joint-to-joint length at prismatic position 0, ``(6,)`` (m);
            l_i = q_i + length_offsets_m[i] (length_min_m up to float rounding).
        mechanism: the closed-form rigid-body model of this leg.
        last_friction_n: friction forces ``(6,)`` (N) of the last physics sub-step.
    """

    def __init__(self, leg: LegConfig = DEFAULT_LEG, config: PyBulletLegConfig | None = None,
                 **overrides: Any) -> None:
        cfg = PyBulletLegConfig() if config is None else config
        if overrides:
            known = {f.name for f in fields(PyBulletLegConfig)}
            unknown = sorted(set(overrides) - known)
            if unknown:
                raise ConfigError(f"unknown PyBulletLegPlant options {unknown}; known: {sorted(known)}")
            cfg = replace(cfg, **overrides)
        self.leg = leg
        self.config = cfg
        self.sample_time_s = cfg.sample_time_s
        self.kin = Kinematics(leg, "pybullet leg")
        self.actuator = ActuatorBody.from_configs(leg, cfg)
        self.mechanism = LegMechanism(leg, self.actuator, cfg.payload_kg)
        self._n = leg.n_actuators
        self._a_m = leg.base_joints_m()
        self._b_m = leg.platform_joints_m()
        self._chain_rot = chain_frames(leg)
        self._origin = np.array([0.0, 0.0, cfg.base_height_m])
        self._dt_s = cfg.sample_time_s / cfg.substeps
        self._friction_slope_dt = 0.0
        self.t_s = 0.0
        self.last_friction_n = np.zeros(self._n)
        with quiet_stdout():                  # PyBullet prints "argv[0]=" on C stdout at connect
            client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self._client: bullet_client.BulletClient | None = client
        try:
            self._build()
            self.reset(0.0, leg.neutral_pose())
        except BaseException:
            self.close()
            raise

    # World construction ---------------------------------------------------------------
    def _build(self) -> None:
        pb = self._bc
        cfg = self.config
        pb.resetSimulation()
        pb.setGravity(0.0, 0.0, -GRAVITY_MPS2)
        pb.setTimeStep(self._dt_s)
        pb.setPhysicsEngineParameter(numSolverIterations=cfg.solver_iterations, numSubSteps=0,
                                     solverResidualThreshold=cfg.solver_residual_threshold, erp=cfg.erp,
                                     deterministicOverlappingPairs=1)
        leg_urdf, platform_urdf = self.urdf_texts()
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_MAINTAIN_LINK_ORDER
        with tempfile.TemporaryDirectory(prefix="naza_leg_") as tmp:
            leg_path = os.path.join(tmp, "leg.urdf")
            platform_path = os.path.join(tmp, "platform.urdf")
            write_text(leg_path, leg_urdf)
            write_text(platform_path, platform_urdf)
            self._leg_id = pb.loadURDF(leg_path, basePosition=self._origin.tolist(), useFixedBase=True, flags=flags)
            start = self._origin + self.leg.neutral_pose()[:3]
            self._platform_id = pb.loadURDF(platform_path, basePosition=start.tolist(), useFixedBase=False,
                                            flags=flags)
        n_joints = pb.getNumJoints(self._leg_id)
        names = {pb.getJointInfo(self._leg_id, j)[1].decode(): j for j in range(n_joints)}
        self._u1 = [names[f"u{i}_x"] for i in range(self._n)]
        self._u2 = [names[f"u{i}_y"] for i in range(self._n)]
        self._pr = [names[f"p{i}"] for i in range(self._n)]
        all_joints = list(range(n_joints))
        free_joints(pb, self._leg_id)
        free_joints(pb, self._platform_id)
        self._read_back_geometry(all_joints)
        # closures: piston tip to platform joint b_i, pivots in the centre-of-mass frames
        for i in range(self._n):
            cid = pb.createConstraint(self._leg_id, self._pr[i], self._platform_id, -1, pybullet.JOINT_POINT2POINT,
                                      [0.0, 0.0, 0.0], self._tip_in_com[i].tolist(), self._b_m[i].tolist())
            pb.changeConstraint(cid, maxForce=1e9, erp=cfg.erp)
        # bound once: the hot loop skips BulletClient's per-call attribute lookup
        self._step_simulation = pb.stepSimulation
        self._set_joint_forces = pb.setJointMotorControlArray
        self._get_joint_states = pb.getJointStates
        self._get_base_pose = pb.getBasePositionAndOrientation
        self._get_base_velocity = pb.getBaseVelocity
        self._matrix_from_quaternion = pb.getMatrixFromQuaternion

    def _read_back_geometry(self, all_joints: list[int]) -> None:
        """Take the chains' geometry as PyBullet stores it (:func:`read_back_chains`)."""
        chains = read_back_chains(self._bc, self._leg_id, all_joints, self._u1, self._pr, self._origin, np.eye(3))
        self._a_sim_m = chains.base_joints_m
        self._chain_rot_sim = chains.frames
        self.length_offsets_m = chains.length_offsets_m
        self._tip_in_com = chains.tip_in_com_m

    def urdf_texts(self) -> tuple[str, str]:
        """URDF texts of the open chains (base plate and six actuators) and of the platform."""
        leg, cfg = self.leg, self.config
        parts = ['<?xml version="1.0"?>', '<robot name="naza_leg_chains">', '  <link name="base">',
                 '    <inertial><origin xyz="0 0 0"/><mass value="0"/>'
                 '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>', '  </link>']
        parts += chain_urdf(leg, cfg, self.actuator, "base", self._a_m, self._chain_rot)
        parts.append('</robot>')
        ixx, iyy, izz = leg.platform_inertia_kgm2
        mass = leg.platform_mass_kg + cfg.payload_kg
        platform = [
            '<?xml version="1.0"?>', '<robot name="naza_leg_platform">', '  <link name="platform">',
            f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass!r}"/>'
            f'<inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" izz="{izz!r}"/></inertial>',
            visual_xml(0.0, 0.5 * leg.platform_diameter_m, 0.02), '  </link>', '</robot>']
        return "\n".join(parts) + "\n", "\n".join(platform) + "\n"

    # State ----------------------------------------------------------------------------
    def reset(self, t_s: float, pose: np.ndarray, twist: np.ndarray | None = None) -> LegSensors:
        """Place the platform at ``pose`` with every chain closed by inverse kinematics.

        Args:
            t_s: plant time after the reset (s).
            pose: platform pose ``(6,)`` [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad] in N.
            twist: platform twist [rdot; omega] ``(6,)`` in N (m/s, rad/s); at rest when None.
                The joint velocities are set consistently with it.

        Returns:
            The reading at the new state.

        Raises:
            WorkspaceError: the pose violates the stroke, joint cone or conditioning limits.
            ValueError: wrong shapes, or NaN/inf in the pose or the twist.
        """
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (6,):
            raise ValueError(f"pose must have shape (6,), got {pose.shape}")
        tw = np.zeros(6) if twist is None else np.asarray(twist, dtype=float)
        if tw.shape != (6,):
            raise ValueError(f"twist must have shape (6,), got {tw.shape}")
        require_finite("pybullet leg reset twist", tw)
        ik = self.kin.inverse_checked(pose)
        pb = self._bc
        # the chains from PyBullet's own base joints (a_i up to float rounding)
        legs = ik.position_m + ik.rho_m - self._a_sim_m
        lengths = np.linalg.norm(legs, axis=1)
        units = legs / lengths[:, None]
        tip_velocity = tw[:3] + np.cross(tw[3:], ik.rho_m)         # v_b,i = rdot + omega x rho_i, (6, 3)
        for i in range(self._n):
            q1, q2, dq1, dq2 = u_joint_state(self._chain_rot_sim[i], units[i], tip_velocity[i], float(lengths[i]))
            pb.resetJointState(self._leg_id, self._u1[i], q1, dq1)
            pb.resetJointState(self._leg_id, self._u2[i], q2, dq2)
            pb.resetJointState(self._leg_id, self._pr[i], float(lengths[i] - self.length_offsets_m[i]),
                               float(units[i] @ tip_velocity[i]))
        pb.resetBasePositionAndOrientation(self._platform_id, (self._origin + pose[:3]).tolist(),
                                           matrix_to_quaternion(ik.rotation))
        pb.resetBaseVelocity(self._platform_id, tw[:3].tolist(), tw[3:].tolist())
        # explicit friction stays stable if dt * slope * (lightest mode's 1/mass) <= 1
        lightest = float(np.linalg.eigvalsh(self.mechanism.actuator_inverse_mass(ik))[-1])
        self._friction_slope_dt = self._dt_s * lightest * _FRICTION_MODE_MARGIN
        self.t_s = float(t_s)
        self.last_friction_n = np.zeros(self._n)
        return self.sensors()

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Prismatic joint positions ``(6,)`` (m, 0 at the closed length) and velocities ``(6,)`` (m/s)."""
        self._require_open()
        states = self._get_joint_states(self._leg_id, self._pr)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def platform_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Platform state in N: centroid ``(3,)`` (m), R ``(3, 3)``, velocity ``(3,)`` (m/s), omega ``(3,)`` (rad/s)."""
        self._require_open()
        pos, quat = self._get_base_pose(self._platform_id)
        lin, ang = self._get_base_velocity(self._platform_id)
        rot = np.array(self._matrix_from_quaternion(quat)).reshape(3, 3)
        return np.array(pos) - self._origin, rot, np.array(lin), np.array(ang)

    def sensors(self) -> LegSensors:
        """Encoder reading (lengths and rates of the prismatic joints) plus ground truth."""
        q, dq = self.joint_states()
        pos, rot, lin, ang = self.platform_state()
        return LegSensors(self.t_s, q + self.length_offsets_m, dq, np.concatenate([pos, matrix_to_rpy(rot)]),
                          np.concatenate([lin, ang]))

    def pose_rate(self) -> np.ndarray:
        """Time derivative of the platform pose ``(6,)`` (m/s and Euler-angle rates in rad/s)."""
        _, rot, lin, ang = self.platform_state()
        return np.concatenate([lin, np.linalg.solve(rpy_rate_matrix(*matrix_to_rpy(rot)), ang)])

    def ik(self) -> LegIK:
        """Inverse kinematics at the true platform pose."""
        pos, rot, _, _ = self.platform_state()
        return self.kin.inverse_rt(pos, rot)

    def closure_error_m(self) -> float:
        """Largest distance (m) between a piston tip and its platform joint: the loop drift."""
        states = self._bc.getLinkStates(self._leg_id, self._pr, computeForwardKinematics=1)
        tips = np.array([s[4] for s in states]) - self._origin      # piston link frame origin = tip
        pos, rot, _, _ = self.platform_state()
        return float(np.max(np.linalg.norm(tips - (pos + self._b_m @ rot.T), axis=1)))

    # Dynamics -------------------------------------------------------------------------
    def friction_n(self, rates_mps: np.ndarray, thrust_n: np.ndarray) -> np.ndarray:
        """Actuator friction ``(6,)`` (N) at actuator velocities ``(6,)`` (m/s) and thrusts ``(6,)`` (N).

        The numpy plant's law F = -(F_preload + mu(v) |f|) tanh(v / v_eps) with
        mu(v) = mu_d + (mu_s - mu_d) exp(-(v / v_stribeck)^2). Applied explicitly, its slope
        F_c / v_eps at v = 0 must satisfy dt * slope * lambda_max <= 1 (lambda_max: the
        largest eigenvalue of J_p^T M^-1 J_p, the lightest mode's inverse mass, 1/kg);
        where it would not, v_eps is widened to F_c dt lambda_max for that actuator, which
        keeps a sub-step from reversing the motion (no chatter). For the default leg and 2
        sub-steps of 0.25 ms the law is unchanged up to F_c = 12.9 N (|f| = 29 N at rest) and v_eps reaches
        12 mm/s at 700 N; 4 / 8 sub-steps keep it unchanged up to 157 / 415 N.
        """
        return actuator_friction_n(self.leg, self.config.stribeck_velocity_mps, rates_mps, thrust_n,
                                   self._friction_slope_dt)

    def step(self, thrust_n: np.ndarray) -> LegSensors:
        """Apply thrusts ``(6,)`` (N, positive extends) for one sample period; return the new reading."""
        thrust = np.asarray(thrust_n, dtype=float)
        if thrust.shape != (self._n,):
            raise ValueError(f"thrust_n must have shape ({self._n},), got {thrust.shape}")
        require_finite("pybullet leg thrust_n", thrust)
        self._require_open()
        force = thrust
        for _ in range(self.config.substeps):
            if self.config.friction:
                _, rates = self.joint_states()
                self.last_friction_n = self.friction_n(rates, thrust)
                force = thrust + self.last_friction_n
            # TORQUE_CONTROL acts for one stepSimulation only: set it before every sub-step
            self._set_joint_forces(self._leg_id, self._pr, pybullet.TORQUE_CONTROL, forces=force.tolist())
            self._step_simulation()
        self.t_s += self.sample_time_s
        return self.sensors()

    # Export ---------------------------------------------------------------------------
    def export_urdf(self, path: str | os.PathLike[str]) -> tuple[str, str, str]:
        """Write the open chains to ``path``, and the platform and the closures beside it.

        Files: ``<stem>.urdf`` (base plate and six chains, fixed base), ``<stem>_platform.urdf``
        (free body) and ``<stem>_closures.json`` (the six spherical joints: piston link and
        point in its link frame, platform point in B, and the same pivots in the
        centre-of-mass frames that ``createConstraint`` takes).

        Args:
            path: file name of the chains' URDF (``.urdf`` appended when missing; its folder
                is created).

        Returns:
            The three paths written.
        """
        leg_path = os.fspath(path)
        if not leg_path.endswith(".urdf"):
            leg_path += ".urdf"
        stem = leg_path[: -len(".urdf")]
        platform_path = stem + "_platform.urdf"
        closures_path = stem + "_closures.json"
        leg_urdf, platform_urdf = self.urdf_texts()
        os.makedirs(os.path.dirname(os.path.abspath(leg_path)), exist_ok=True)
        closures = {
            "base_height_m": self.config.base_height_m,
            "length_offsets_m": self.length_offsets_m.tolist(),
            "neutral_pose": self.leg.neutral_pose().tolist(),
            "closures": [
                {"type": "point2point",
                 "parent_urdf": os.path.basename(leg_path), "parent_link": f"piston{i}",
                 "parent_point_link_frame_m": [0.0, 0.0, 0.0],
                 "parent_point_com_frame_m": [0.0, 0.0, self.actuator.piston_com_m],
                 "child_urdf": os.path.basename(platform_path), "child_link": "platform",
                 "child_point_link_frame_m": self._b_m[i].tolist(),
                 "child_point_com_frame_m": self._b_m[i].tolist()}
                for i in range(self._n)
            ],
        }
        write_text(leg_path, leg_urdf)
        write_text(platform_path, platform_urdf)
        write_text(closures_path, json.dumps(closures, indent=2) + "\n")
        return leg_path, platform_path, closures_path


# Shared chain machinery (also used by sim.pybullet_robot) ---------------------------------
def chain_frames(leg: LegConfig) -> list[np.ndarray]:
    """Chain frames Q_i ``(3, 3)`` in N: z along the neutral actuator direction, x horizontal."""
    ik = Kinematics(leg).inverse(leg.neutral_pose())
    frames = []
    for n in ik.unit:
        x = np.cross(np.array([0.0, 0.0, 1.0]), n)
        x /= np.linalg.norm(x)
        frames.append(np.column_stack([x, np.cross(n, x), n]))
    return frames


def chain_urdf(leg: LegConfig, dims: ActuatorDimensions, act: ActuatorBody, parent_link: str,
               joints_m: np.ndarray, frames: list[np.ndarray], prefix: str = "") -> list[str]:
    """URDF lines of one leg's six U-P chains hanging from ``parent_link``.

    Chain i: revolute ``{prefix}u{i}_x`` (parent to ``{prefix}cross{i}``), revolute
    ``{prefix}u{i}_y`` (to ``{prefix}cylinder{i}``), prismatic ``{prefix}p{i}`` (to
    ``{prefix}piston{i}``, whose frame origin is the rod tip).

    Args:
        leg: the leg (masses, stroke, limits).
        dims: actuator sizes and whether the stroke has end stops.
        act: the actuators' mass distribution.
        parent_link: the link the U-joints hang from.
        joints_m: U-joint centres ``(6, 3)`` in the parent link's frame (m).
        frames: chain frames ``(3, 3)`` in the parent link's frame (z along the actuator).
        prefix: prefix of every joint and link name.
    """
    stroke = leg.length_max_m - leg.length_min_m
    lower, upper = (0.0, stroke) if dims.stroke_limits else (1.0, -1.0)   # lower > upper: no limit
    parts: list[str] = []
    for i in range(leg.n_actuators):
        parts += [
            f'  <joint name="{prefix}u{i}_x" type="continuous">', f'    <parent link="{parent_link}"/>',
            f'    <child link="{prefix}cross{i}"/>',
            f'    <origin xyz="{_fmt(joints_m[i])}" rpy="{_fmt(matrix_to_rpy(frames[i]))}"/>',
            '    <axis xyz="1 0 0"/>', '  </joint>',
            f'  <link name="{prefix}cross{i}">', inertial_xml(_TINY_MASS_KG, 0.0, (_TINY_INERTIA_KGM2,) * 2),
            '  </link>',
            f'  <joint name="{prefix}u{i}_y" type="continuous">', f'    <parent link="{prefix}cross{i}"/>',
            f'    <child link="{prefix}cylinder{i}"/>', '    <origin xyz="0 0 0" rpy="0 0 0"/>',
            '    <axis xyz="0 1 0"/>', '  </joint>',
            f'  <link name="{prefix}cylinder{i}">',
            inertial_xml(act.cylinder_mass_kg, act.cylinder_com_m, act.cylinder_inertia_kgm2),
            visual_xml(act.cylinder_com_m, dims.cylinder_radius_m, dims.cylinder_length_m), '  </link>',
            f'  <joint name="{prefix}p{i}" type="prismatic">', f'    <parent link="{prefix}cylinder{i}"/>',
            f'    <child link="{prefix}piston{i}"/>', f'    <origin xyz="0 0 {leg.length_min_m!r}" rpy="0 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{lower!r}" upper="{upper!r}" effort="{leg.thrust_limit_n!r}" '
            f'velocity="{leg.leg_speed_limit_mps!r}"/>', '  </joint>',
            f'  <link name="{prefix}piston{i}">',
            inertial_xml(act.piston_mass_kg, -act.piston_com_m, act.piston_inertia_kgm2),
            visual_xml(-act.piston_com_m, dims.piston_radius_m, dims.piston_length_m), '  </link>',
        ]
    return parts


def free_joints(pb: bullet_client.BulletClient, body_id: int) -> None:
    """No damping, no sleeping and no default velocity motors (they would brake every joint)."""
    n_joints = pb.getNumJoints(body_id)
    for link in range(-1, n_joints):
        pb.changeDynamics(body_id, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                          activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING)
    if n_joints:
        pb.setJointMotorControlArray(body_id, list(range(n_joints)), pybullet.VELOCITY_CONTROL,
                                     forces=[0.0] * n_joints)


@dataclass(frozen=True)
class ChainGeometry:
    """One leg's chains as PyBullet stores them, in the frame of the body they start from.

    Attributes:
        base_joints_m: the chains' root U-joint centres ``(6, 3)`` (m): a_i for the leg's
            chains, b_i for the robot's chains rising from the platform.
        frames: chain frames Q_i ``(3, 3)`` (the cross links' frames at zero joint angles).
        length_offsets_m: joint-to-joint length at prismatic position 0 ``(6,)`` (m).
        tip_in_com_m: the far end of each chain (the frame origin of the prismatic joint's
            child link) in that link's centre-of-mass frame ``(6, 3)`` (m), the pivot that
            ``createConstraint`` takes.
    """

    base_joints_m: np.ndarray
    frames: list[np.ndarray]
    length_offsets_m: np.ndarray
    tip_in_com_m: np.ndarray


def read_back_chains(pb: bullet_client.BulletClient, body_id: int, all_joints: list[int], cross_joints: list[int],
                     prismatic_joints: list[int], base_position_m: np.ndarray, base_rotation: np.ndarray
                     ) -> ChainGeometry:
    """Take chains' geometry as PyBullet stores it (its URDF import rounds it to float).

    Sets every joint of ``all_joints`` to zero, then reads the root joints and Q_i from the
    cross links' frames, the length offset from the far end (the frame origin of each
    prismatic joint's child link) and that end in the child's centre-of-mass frame, all in the
    base's frame (given by its world position ``(3,)`` and rotation ``(3, 3)``). The joint
    inverse kinematics uses these, so the loops close to about 1e-7 m.
    """
    for j in all_joints:
        pb.resetJointState(body_id, j, 0.0, 0.0)
    cross = pb.getLinkStates(body_id, cross_joints, computeForwardKinematics=1)
    piston = pb.getLinkStates(body_id, prismatic_joints, computeForwardKinematics=1)
    rot_t = np.asarray(base_rotation, dtype=float).T
    a_m = (np.array([s[4] for s in cross]) - base_position_m) @ rot_t.T
    frames = [rot_t @ np.array(pb.getMatrixFromQuaternion(s[5])).reshape(3, 3) for s in cross]
    tips = (np.array([s[4] for s in piston]) - base_position_m) @ rot_t.T
    tip_in_com = np.empty((len(piston), 3))
    for i, s in enumerate(piston):
        rot_com = np.array(pb.getMatrixFromQuaternion(s[1])).reshape(3, 3)
        tip_in_com[i] = rot_com.T @ (np.array(s[4]) - np.array(s[0]))
    return ChainGeometry(a_m, frames, np.linalg.norm(tips - a_m, axis=1), tip_in_com)


def u_joint_state(chain_frame: np.ndarray, unit: np.ndarray, tip_velocity: np.ndarray, length_m: float
                  ) -> tuple[float, float, float, float]:
    """U-joint angles (rad) and rates (rad/s) of a chain along ``unit`` with a tip velocity (m/s).

    Args:
        chain_frame: the chain frame Q_i ``(3, 3)``, in the frame of ``unit``.
        unit: actuator direction n ``(3,)``.
        tip_velocity: velocity of the rod tip relative to the base ``(3,)`` (m/s).
        length_m: joint-to-joint length (m).

    Returns:
        (q1, q2, dq1, dq2): angles of ``u_x`` and ``u_y`` and their rates.
    """
    d = chain_frame.T @ unit                # = Rx(q1) Ry(q2) e_z = [s2, -s1 c2, c1 c2]
    q2 = math.asin(max(-1.0, min(1.0, float(d[0]))))
    q1 = math.atan2(-float(d[1]), float(d[2]))
    # angular velocity dq1 x1 + dq2 y2 with (w x n) l = the tip velocity normal to n
    x1 = chain_frame[:, 0]
    y2 = chain_frame @ np.array([0.0, math.cos(q1), math.sin(q1)])
    normal_velocity = tip_velocity - (tip_velocity @ unit) * unit
    cols = np.column_stack([np.cross(x1, unit), np.cross(y2, unit)]) * length_m
    (dq1, dq2), *_ = np.linalg.lstsq(cols, normal_velocity, rcond=None)
    return q1, q2, float(dq1), float(dq2)


def actuator_friction_n(leg: LegConfig, stribeck_velocity_mps: float, rates_mps: np.ndarray, thrust_n: np.ndarray,
                        slope_dt: np.ndarray | float) -> np.ndarray:
    """Actuator friction (N), any shape of ``rates_mps`` and ``thrust_n`` (broadcast with ``slope_dt``).

    F = -(F_preload + mu(v) |f|) tanh(v / v_eps), mu(v) = mu_d + (mu_s - mu_d) exp(-(v / v_s)^2),
    v_eps = max(friction_velocity_mps, F_c slope_dt) (see :meth:`PyBulletLegPlant.friction_n`).

    Args:
        leg: friction coefficients, preload and velocity scale.
        stribeck_velocity_mps: v_s (m/s).
        rates_mps: actuator velocities (m/s).
        thrust_n: actuator thrusts (N).
        slope_dt: sub-step time times the lightest mode's inverse mass (s/kg), per actuator or scalar.
    """
    mu = leg.dynamic_friction_coeff + (leg.static_friction_coeff - leg.dynamic_friction_coeff) * np.exp(
        -((rates_mps / stribeck_velocity_mps) ** 2))
    coulomb = leg.friction_preload_n + mu * np.abs(thrust_n)
    v_eps = np.maximum(leg.friction_velocity_mps, coulomb * slope_dt)
    return -coulomb * np.tanh(rates_mps / v_eps)


def matrix_to_quaternion(rot: np.ndarray) -> list[float]:
    """Quaternion [x, y, z, w] (PyBullet's order) of a rotation matrix ``(3, 3)``."""
    tr = rot[0, 0] + rot[1, 1] + rot[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(rot[2, 1] - rot[1, 2]) / s, (rot[0, 2] - rot[2, 0]) / s, (rot[1, 0] - rot[0, 1]) / s, 0.25 * s]
    elif rot[0, 0] > rot[1, 1] and rot[0, 0] > rot[2, 2]:
        s = 2.0 * math.sqrt(1.0 + rot[0, 0] - rot[1, 1] - rot[2, 2])
        q = [0.25 * s, (rot[0, 1] + rot[1, 0]) / s, (rot[0, 2] + rot[2, 0]) / s, (rot[2, 1] - rot[1, 2]) / s]
    elif rot[1, 1] > rot[2, 2]:
        s = 2.0 * math.sqrt(1.0 + rot[1, 1] - rot[0, 0] - rot[2, 2])
        q = [(rot[0, 1] + rot[1, 0]) / s, 0.25 * s, (rot[1, 2] + rot[2, 1]) / s, (rot[0, 2] - rot[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + rot[2, 2] - rot[0, 0] - rot[1, 1])
        q = [(rot[0, 2] + rot[2, 0]) / s, (rot[1, 2] + rot[2, 1]) / s, 0.25 * s, (rot[1, 0] - rot[0, 1]) / s]
    return [float(v) for v in q]


def write_text(path: str, text: str) -> None:
    """Write a UTF-8 text file."""
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def _fmt(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)


def inertial_xml(mass_kg: float, com_z_m: float, inertia: tuple[float, float]) -> str:
    """URDF inertial element: centre of mass on the link's z axis, (transverse, axial) inertia."""
    it, ia = inertia
    return (f'    <inertial><origin xyz="0 0 {com_z_m!r}" rpy="0 0 0"/><mass value="{mass_kg!r}"/>'
            f'<inertia ixx="{it!r}" ixy="0" ixz="0" iyy="{it!r}" iyz="0" izz="{ia!r}"/></inertial>')


def visual_xml(centre_z_m: float, radius_m: float, length_m: float) -> str:
    """URDF visual element: a cylinder along the link's z axis (for rendering only)."""
    return (f'    <visual><origin xyz="0 0 {centre_z_m!r}"/><geometry><cylinder radius="{radius_m!r}" '
            f'length="{length_m!r}"/></geometry></visual>')


__all__ = ["ActuatorBody", "ActuatorDimensions", "ChainGeometry", "LegMechanism", "PyBulletLegConfig",
           "PyBulletLegPlant", "actuator_friction_n", "chain_frames", "chain_urdf", "free_joints",
           "matrix_to_quaternion", "read_back_chains", "solid_cylinder", "u_joint_state", "write_text"]
