"""An articulated 6-UPS Stewart leg in PyBullet (implements :class:`legs.interfaces.LegPlant`).

Structure (docs/pybullet-leg.md):

* multibody ``leg`` (fixed base): the base plate (frame N, at ``base_height_m`` in the world,
  z up) and six chains. Chain i: a universal joint at base joint a_i (revolute about x_i, a
  tiny cross link, revolute about y_i), the cylinder housing, and a prismatic joint along the
  actuator axis carrying the piston rod. The piston link's frame origin is the rod tip, so
  the joint-to-joint length is ``l_i = q_i + length_min_m`` (q_i: prismatic position);
* multibody ``platform`` (free base, mass ``platform_mass_kg`` + payload, inertia
  ``platform_inertia_kgm2`` about the centroid on the axes of frame B);
* six ``JOINT_POINT2POINT`` constraints (spherical joints) closing the chains: piston tip i
  to platform joint b_i. PyBullet takes the pivots in each body's centre-of-mass frame.

Chain frames: chain i is built in a frame Q_i at a_i whose z axis is the actuator direction
at the neutral pose and whose x axis is horizontal, so the U-joint angles stay small over
the workspace. Thrust (positive extends) is a joint force on the prismatic joint; actuator
friction, after :mod:`sim.leg_plant`, is added to it as an explicit force, re-evaluated at
every physics sub-step. No collision shapes: the single-leg bench hangs in the air.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, fields, replace
from types import TracebackType
from typing import Any

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from legs.config import DEFAULT_LEG, GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError, require_finite
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics, LegIK
from legs.rotation import matrix_to_rpy, rpy_rate_matrix, rpy_to_matrix

_TINY_MASS_KG = 1e-4
"""Mass of each universal-joint cross link (a massless link is not allowed in a multibody)."""
_TINY_INERTIA_KGM2 = 1e-8
"""Principal inertia of each cross link."""


@dataclass(frozen=True)
class PyBulletLegConfig:
    """Options of the PyBullet leg plant (the leg's geometry and masses come from LegConfig)."""

    sample_time_s: float = 5e-4
    """Control period per :meth:`PyBulletLegPlant.step` (s)."""
    substeps: int = 2
    """Physics steps per control period (each of sample_time_s / substeps)."""
    friction: bool = True
    """Actuator friction after Table 1 (the numpy plant's law), as a prismatic joint force."""
    stribeck_velocity_mps: float = 0.01
    """Velocity scale of the static-to-dynamic friction transition (m/s)."""
    payload_kg: float = 0.0
    """Extra point mass carried at the platform centroid (kg)."""
    base_height_m: float = 1.5
    """World height of frame N (the base plate); the platform hangs about 1 m below it."""
    cylinder_length_m: float = 0.80
    """Length of each cylinder housing from its U-joint centre, a uniform solid cylinder (m)."""
    cylinder_radius_m: float = 0.04
    """Radius of the cylinder housing (m)."""
    piston_length_m: float = 0.45
    """Length of each piston rod ending at its tip (the platform joint), uniform (m)."""
    piston_radius_m: float = 0.015
    """Radius of the piston rod (m)."""
    solver_iterations: int = 50
    """Constraint solver iterations per physics step."""
    solver_residual_threshold: float = 1e-12
    """Solver stops when the squared constraint residual falls below this; PyBullet's default
    (1e-7) stops early and leaves about 1 % error in the accelerations (m^2/s^2)."""
    erp: float = 0.8
    """Error reduction parameter of the closure constraints (fraction of drift fixed per step)."""
    stroke_limits: bool = True
    """End stops at length_min_m and length_max_m (joint limits of the prismatic joints)."""

    def __post_init__(self) -> None:
        if not isinstance(self.substeps, int) or isinstance(self.substeps, bool) or self.substeps < 1:
            raise ConfigError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        if not isinstance(self.solver_iterations, int) or self.solver_iterations < 1:
            raise ConfigError(f"solver_iterations must be an integer >= 1, got {self.solver_iterations!r}")
        for name in ("sample_time_s", "stribeck_velocity_mps", "solver_residual_threshold", "base_height_m", "cylinder_length_m",
                     "cylinder_radius_m", "piston_length_m", "piston_radius_m"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0.0:
                raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
        if not (isinstance(self.payload_kg, (int, float)) and math.isfinite(self.payload_kg)
                and self.payload_kg >= 0.0):
            raise ConfigError(f"payload_kg must be a finite number >= 0, got {self.payload_kg!r}")
        if not (isinstance(self.erp, (int, float)) and 0.0 <= self.erp <= 1.0):
            raise ConfigError(f"erp must lie in [0, 1], got {self.erp!r}")


@dataclass(frozen=True)
class ActuatorBody:
    """Mass distribution of one actuator, shared by the URDF and the reference model.

    Attributes:
        cylinder_mass_kg: housing mass.
        cylinder_com_m: distance of the housing's centre of mass from the U-joint centre a_i.
        cylinder_inertia_kgm2: (transverse, axial) inertia about the housing's centre of mass.
        piston_mass_kg: rod mass.
        piston_com_m: distance of the rod's centre of mass behind its tip (towards a_i).
        piston_inertia_kgm2: (transverse, axial) inertia about the rod's centre of mass.
    """

    cylinder_mass_kg: float
    cylinder_com_m: float
    cylinder_inertia_kgm2: tuple[float, float]
    piston_mass_kg: float
    piston_com_m: float
    piston_inertia_kgm2: tuple[float, float]

    @classmethod
    def from_configs(cls, leg: LegConfig, config: PyBulletLegConfig) -> "ActuatorBody":
        """Uniform solid cylinders of the configured lengths and radii."""
        return cls(
            leg.cylinder_mass_kg,
            0.5 * config.cylinder_length_m,
            _solid_cylinder(leg.cylinder_mass_kg, config.cylinder_radius_m, config.cylinder_length_m),
            leg.piston_mass_kg,
            0.5 * config.piston_length_m,
            _solid_cylinder(leg.piston_mass_kg, config.piston_radius_m, config.piston_length_m),
        )

    def tip_mass_matrix(self, length_m: float, unit: np.ndarray) -> np.ndarray:
        """Actuator kinetic energy as a mass matrix at the tip, ``(3, 3)`` (kg).

        With the tip velocity v = ldot n + v_t (v_t normal to n), the U-joint actuator has
        T = 1/2 m_a ldot^2 + 1/2 m_t |v_t|^2, m_a = piston mass (axial) and
        m_t = (m_c d_c^2 + I_c + m_p (l - d_p)^2 + I_p) / l^2 (transverse; the small spin
        about the actuator axis that the U-joint imposes is neglected).

        Args:
            length_m: joint-to-joint length l (m).
            unit: actuator direction n ``(3,)``.
        """
        m_t = (self.cylinder_mass_kg * self.cylinder_com_m**2 + self.cylinder_inertia_kgm2[0]
               + self.piston_mass_kg * (length_m - self.piston_com_m) ** 2 + self.piston_inertia_kgm2[0]) / length_m**2
        nn = np.outer(unit, unit)
        return m_t * (np.eye(3) - nn) + self.piston_mass_kg * nn

    def tip_gravity_force_n(self, length_m: float, unit: np.ndarray) -> np.ndarray:
        """Force ``(3,)`` (N) that the actuator's weight exerts at its tip (at rest).

        Minus the gradient of the potential g (m_c z_c + m_p z_p) with respect to the tip,
        with z_c = a_z + d_c n_z and z_p = a_z + (l - d_p) n_z.
        """
        ez = np.array([0.0, 0.0, 1.0])
        dz = length_m * unit[2]          # b_z - a_z
        grad_c = self.cylinder_com_m / length_m * (ez - unit[2] * unit)
        grad_p = (1.0 - self.piston_com_m / length_m) * ez + self.piston_com_m * dz / length_m**2 * unit
        return -GRAVITY_MPS2 * (self.cylinder_mass_kg * grad_c + self.piston_mass_kg * grad_p)


def _solid_cylinder(mass_kg: float, radius_m: float, length_m: float) -> tuple[float, float]:
    """(transverse, axial) principal inertia of a uniform solid cylinder about its centroid."""
    return (mass_kg * (3.0 * radius_m**2 + length_m**2) / 12.0, 0.5 * mass_kg * radius_m**2)


class PyBulletLegPlant:
    """One articulated leg in its own PyBullet world (DIRECT); a :class:`legs.interfaces.LegPlant`.

    Args:
        leg: geometry, masses, limits and friction of the leg.
        config: plant options; keyword ``overrides`` replace single fields of it
            (``PyBulletLegPlant(leg, friction=False)``); unknown names raise ConfigError.

    Attributes:
        sample_time_s: control period per :meth:`step` (s).
        t_s: plant time (s).
    """

    def __init__(self, leg: LegConfig = DEFAULT_LEG, config: PyBulletLegConfig | None = None,
                 **overrides: Any) -> None:
        base_config = PyBulletLegConfig() if config is None else config
        if overrides:
            known = {f.name for f in fields(PyBulletLegConfig)}
            unknown = sorted(set(overrides) - known)
            if unknown:
                raise ConfigError(f"unknown PyBulletLegPlant options {unknown}; known: {sorted(known)}")
            base_config = replace(base_config, **overrides)
        self.leg = leg
        self.config = base_config
        self.sample_time_s = base_config.sample_time_s
        self.kin = Kinematics(leg, "pybullet leg")
        self.actuator = ActuatorBody.from_configs(leg, base_config)
        self._n = leg.n_actuators
        self._a_m = leg.base_joints_m()
        self._b_m = leg.platform_joints_m()
        self._chain_rot = _chain_frames(leg)
        self._origin = np.array([0.0, 0.0, base_config.base_height_m])
        self._dt = base_config.sample_time_s / base_config.substeps
        self._thrust = np.zeros(self._n)
        self.last_friction_n = np.zeros(self._n)
        """Friction forces ``(6,)`` (N) applied at the last sub-step."""
        self.t_s = 0.0
        self._client: bullet_client.BulletClient | None = bullet_client.BulletClient(
            connection_mode=pybullet.DIRECT)
        self._build()
        self.reset(0.0, leg.neutral_pose())

    # World construction ---------------------------------------------------------------
    def _build(self) -> None:
        pb = self._bc
        cfg = self.config
        pb.resetSimulation()
        pb.setGravity(0.0, 0.0, -GRAVITY_MPS2)
        pb.setTimeStep(self._dt)
        pb.setPhysicsEngineParameter(
            numSolverIterations=cfg.solver_iterations,
            numSubSteps=0,
            solverResidualThreshold=cfg.solver_residual_threshold,
            erp=cfg.erp,
            deterministicOverlappingPairs=1,
        )
        leg_urdf, platform_urdf = self.urdf_texts()
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_MAINTAIN_LINK_ORDER
        with tempfile.TemporaryDirectory(prefix="naza_leg_") as tmp:
            leg_path = os.path.join(tmp, "leg.urdf")
            platform_path = os.path.join(tmp, "platform.urdf")
            with open(leg_path, "w", encoding="utf-8") as fh:
                fh.write(leg_urdf)
            with open(platform_path, "w", encoding="utf-8") as fh:
                fh.write(platform_urdf)
            self._leg_id = pb.loadURDF(leg_path, basePosition=self._origin.tolist(), useFixedBase=True, flags=flags)
            self._platform_id = pb.loadURDF(platform_path, basePosition=(self._origin + self.leg.neutral_pose()[:3]
                                                                          ).tolist(), useFixedBase=False, flags=flags)
        names = {pb.getJointInfo(self._leg_id, j)[1].decode(): j for j in range(pb.getNumJoints(self._leg_id))}
        n = self._n
        self._u1 = [names[f"u{i}_x"] for i in range(n)]
        self._u2 = [names[f"u{i}_y"] for i in range(n)]
        self._pr = [names[f"p{i}"] for i in range(n)]
        self._all_joints = list(range(pb.getNumJoints(self._leg_id)))
        # no damping, no sleeping, no default velocity motors
        for link in [-1, *self._all_joints]:
            pb.changeDynamics(self._leg_id, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                              activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING)
        pb.changeDynamics(self._platform_id, -1, linearDamping=0.0, angularDamping=0.0,
                          activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING)
        pb.setJointMotorControlArray(self._leg_id, self._all_joints, pybullet.VELOCITY_CONTROL,
                                     forces=[0.0] * len(self._all_joints))
        self._read_back_geometry()
        # closures: piston tip (its link frame origin) to platform joint b_i, both in COM frames
        self._constraints = []
        for i in range(n):
            cid = pb.createConstraint(self._leg_id, self._pr[i], self._platform_id, -1, pybullet.JOINT_POINT2POINT,
                                      [0.0, 0.0, 0.0], self._tip_in_com[i].tolist(), self._b_m[i].tolist())
            pb.changeConstraint(cid, maxForce=1e9, erp=cfg.erp)
            self._constraints.append(cid)

    def _read_back_geometry(self) -> None:
        """Take the chains' geometry as PyBullet stores it (its URDF import rounds to float).

        With all joints at zero: a_i and Q_i from the cross link frames, the length offset
        from the piston tip, and the tip in the piston's centre-of-mass frame. Inverse
        kinematics of the joints then uses these, so the loops close to double precision.
        """
        pb = self._bc
        for j in self._all_joints:
            pb.resetJointState(self._leg_id, j, 0.0, 0.0)
        cross = pb.getLinkStates(self._leg_id, self._u1, computeForwardKinematics=1)
        piston = pb.getLinkStates(self._leg_id, self._pr, computeForwardKinematics=1)
        self._a_sim_m = np.array([s[4] for s in cross]) - self._origin
        self._chain_rot_sim = [np.array(pb.getMatrixFromQuaternion(s[5])).reshape(3, 3) for s in cross]
        tips = np.array([s[4] for s in piston]) - self._origin
        self.length_offsets_m = np.linalg.norm(tips - self._a_sim_m, axis=1)
        """Joint-to-joint length at prismatic position 0 ``(6,)`` (m): l_i = q_i + offset_i."""
        self._tip_in_com = np.empty((self._n, 3))
        for i, s in enumerate(piston):
            rot_com = np.array(pb.getMatrixFromQuaternion(s[1])).reshape(3, 3)
            self._tip_in_com[i] = rot_com.T @ (np.array(s[4]) - np.array(s[0]))

    def urdf_texts(self) -> tuple[str, str]:
        """URDF of the open chains (base + 6 actuators) and of the platform."""
        leg, cfg, act = self.leg, self.config, self.actuator
        stroke = leg.length_max_m - leg.length_min_m
        lower, upper = (0.0, stroke) if cfg.stroke_limits else (1.0, -1.0)
        parts = ['<?xml version="1.0"?>', '<robot name="naza_leg_chains">',
                 '  <link name="base">',
                 '    <inertial><origin xyz="0 0 0"/><mass value="0"/>'
                 '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>',
                 '  </link>']
        for i in range(self._n):
            rpy = matrix_to_rpy(self._chain_rot[i])
            parts += [
                f'  <joint name="u{i}_x" type="continuous">',
                '    <parent link="base"/>', f'    <child link="cross{i}"/>',
                f'    <origin xyz="{_fmt(self._a_m[i])}" rpy="{_fmt(rpy)}"/>',
                '    <axis xyz="1 0 0"/>', '  </joint>',
                f'  <link name="cross{i}">',
                _inertial(_TINY_MASS_KG, 0.0, (_TINY_INERTIA_KGM2, _TINY_INERTIA_KGM2)),
                '  </link>',
                f'  <joint name="u{i}_y" type="continuous">',
                f'    <parent link="cross{i}"/>', f'    <child link="cylinder{i}"/>',
                '    <origin xyz="0 0 0" rpy="0 0 0"/>', '    <axis xyz="0 1 0"/>', '  </joint>',
                f'  <link name="cylinder{i}">',
                _inertial(act.cylinder_mass_kg, act.cylinder_com_m, act.cylinder_inertia_kgm2),
                f'    <visual><origin xyz="0 0 {act.cylinder_com_m!r}"/><geometry><cylinder '
                f'radius="{cfg.cylinder_radius_m!r}" length="{cfg.cylinder_length_m!r}"/></geometry></visual>',
                '  </link>',
                f'  <joint name="p{i}" type="prismatic">',
                f'    <parent link="cylinder{i}"/>', f'    <child link="piston{i}"/>',
                f'    <origin xyz="0 0 {leg.length_min_m!r}" rpy="0 0 0"/>', '    <axis xyz="0 0 1"/>',
                f'    <limit lower="{lower!r}" upper="{upper!r}" effort="{leg.thrust_limit_n!r}" '
                f'velocity="{leg.leg_speed_limit_mps!r}"/>',
                '  </joint>',
                f'  <link name="piston{i}">',
                _inertial(act.piston_mass_kg, -act.piston_com_m, act.piston_inertia_kgm2),
                f'    <visual><origin xyz="0 0 {-act.piston_com_m!r}"/><geometry><cylinder '
                f'radius="{cfg.piston_radius_m!r}" length="{cfg.piston_length_m!r}"/></geometry></visual>',
                '  </link>',
            ]
        parts.append('</robot>')
        ixx, iyy, izz = leg.platform_inertia_kgm2
        mass = leg.platform_mass_kg + cfg.payload_kg
        platform = "\n".join([
            '<?xml version="1.0"?>', '<robot name="naza_leg_platform">', '  <link name="platform">',
            f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass!r}"/>'
            f'<inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" izz="{izz!r}"/></inertial>',
            f'    <visual><geometry><cylinder radius="{0.5 * leg.platform_diameter_m!r}" length="0.02"/>'
            '</geometry></visual>',
            '  </link>', '</robot>', ''])
        return "\n".join(parts) + "\n", platform

    # Lifecycle ------------------------------------------------------------------------
    @property
    def _bc(self) -> bullet_client.BulletClient:
        if self._client is None:
            raise RuntimeError("PyBulletLegPlant is closed")
        return self._client

    def close(self) -> None:
        """Disconnect the PyBullet world (idempotent)."""
        if self._client is not None:
            self._client.disconnect()
            self._client = None

    def __enter__(self) -> "PyBulletLegPlant":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown may have torn pybullet down
            pass

    # State ----------------------------------------------------------------------------
    def reset(self, t_s: float, pose: np.ndarray, twist: np.ndarray | None = None) -> LegSensors:
        """Place the platform at ``pose`` ``(6,)`` with every chain closed by inverse kinematics.

        Args:
            t_s: plant time after the reset (s).
            pose: platform pose [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad] in N.
            twist: platform twist [rdot; omega] ``(6,)`` in N (m/s, rad/s); at rest when None.
                Joint velocities are set consistently with it.

        Raises:
            WorkspaceError: the pose violates stroke, joint cone or conditioning limits.
        """
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (6,):
            raise ValueError(f"pose must have shape (6,), got {pose.shape}")
        ik = self.kin.inverse_checked(pose)
        tw = np.zeros(6) if twist is None else np.asarray(twist, dtype=float)
        if tw.shape != (6,):
            raise ValueError(f"twist must have shape (6,), got {tw.shape}")
        require_finite("pybullet leg reset twist", tw)
        pb = self._bc
        # chains from PyBullet's own base joints (equal to a_i up to float rounding)
        legs = ik.position_m + ik.rho_m - self._a_sim_m
        lengths = np.linalg.norm(legs, axis=1)
        units = legs / lengths[:, None]
        tip_vel = tw[:3] + np.cross(tw[3:], ik.rho_m)       # v_b = rdot + omega x rho, (6, 3)
        for i in range(self._n):
            q1, q2, dq1, dq2 = self._u_joint(i, units[i], tip_vel[i], lengths[i])
            pb.resetJointState(self._leg_id, self._u1[i], q1, dq1)
            pb.resetJointState(self._leg_id, self._u2[i], q2, dq2)
            pb.resetJointState(self._leg_id, self._pr[i], lengths[i] - self.length_offsets_m[i],
                               float(units[i] @ tip_vel[i]))
        quat = _matrix_to_quaternion(ik.rotation)
        pb.resetBasePositionAndOrientation(self._platform_id, (self._origin + pose[:3]).tolist(), quat)
        pb.resetBaseVelocity(self._platform_id, tw[:3].tolist(), tw[3:].tolist())
        self.t_s = float(t_s)
        self._thrust = np.zeros(self._n)
        self.last_friction_n = np.zeros(self._n)
        return self.sensors()

    def _u_joint(self, i: int, unit: np.ndarray, tip_vel: np.ndarray, length_m: float
                 ) -> tuple[float, float, float, float]:
        """U-joint angles and rates of chain i pointing along ``unit`` with tip velocity ``tip_vel``."""
        q_rot = self._chain_rot_sim[i]
        d = q_rot.T @ unit                      # = Rx(q1) Ry(q2) e_z = [s2, -s1 c2, c1 c2]
        q2 = math.asin(max(-1.0, min(1.0, d[0])))
        q1 = math.atan2(-d[1], d[2])
        # angular velocity dq1 x1 + dq2 y2 with (w x n) l = tangential tip velocity
        x1 = q_rot[:, 0]
        c1, s1 = math.cos(q1), math.sin(q1)
        y2 = q_rot @ np.array([0.0, c1, s1])
        v_t = tip_vel - (tip_vel @ unit) * unit
        cols = np.column_stack([np.cross(x1, unit), np.cross(y2, unit)]) * length_m
        (dq1, dq2), *_ = np.linalg.lstsq(cols, v_t, rcond=None)
        return q1, q2, float(dq1), float(dq2)

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Prismatic joint positions ``(6,)`` (m, 0 at length_min_m) and velocities ``(6,)`` (m/s)."""
        states = self._bc.getJointStates(self._leg_id, self._pr)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def platform_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Platform position ``(3,)`` in N, rotation ``(3, 3)``, velocity ``(3,)`` and omega ``(3,)`` in N."""
        pb = self._bc
        pos, quat = pb.getBasePositionAndOrientation(self._platform_id)
        lin, ang = pb.getBaseVelocity(self._platform_id)
        rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
        return np.array(pos) - self._origin, rot, np.array(lin), np.array(ang)

    def sensors(self) -> LegSensors:
        """Encoder reading (lengths and rates from the prismatic joints) plus ground truth."""
        q, dq = self.joint_states()
        pos, rot, lin, ang = self.platform_state()
        pose = np.concatenate([pos, matrix_to_rpy(rot)])
        return LegSensors(self.t_s, q + self.length_offsets_m, dq, pose, np.concatenate([lin, ang]))

    def pose_rate(self) -> np.ndarray:
        """Time derivative of the platform pose ``(6,)`` (m/s and Euler-angle rates in rad/s)."""
        _, rot, lin, ang = self.platform_state()
        rpy = matrix_to_rpy(rot)
        return np.concatenate([lin, np.linalg.solve(rpy_rate_matrix(*rpy), ang)])

    def closure_error_m(self) -> float:
        """Largest distance between a piston tip and its platform joint (m): the loop drift."""
        pb = self._bc
        states = pb.getLinkStates(self._leg_id, self._pr, computeForwardKinematics=1)
        tips = np.array([s[4] for s in states]) - self._origin      # link frame origin = tip
        pos, rot, _, _ = self.platform_state()
        joints = pos + self._b_m @ rot.T
        return float(np.max(np.linalg.norm(tips - joints, axis=1)))

    def ik(self) -> LegIK:
        """Inverse kinematics at the true platform pose (for reference models in tests)."""
        pos, rot, _, _ = self.platform_state()
        return self.kin.inverse_rt(pos, rot)

    # Dynamics -------------------------------------------------------------------------
    def friction_n(self, rates_mps: np.ndarray, thrust_n: np.ndarray) -> np.ndarray:
        """Actuator friction ``(6,)`` (N), the numpy plant's law.

        F = -(F_preload + mu(v) |f|) tanh(v / v_eps), mu(v) = mu_d + (mu_s - mu_d) exp(-(v / v_s)^2).
        """
        leg = self.leg
        mu = leg.dynamic_friction_coeff + (leg.static_friction_coeff - leg.dynamic_friction_coeff) * np.exp(
            -((rates_mps / self.config.stribeck_velocity_mps) ** 2))
        return -(leg.friction_preload_n + mu * np.abs(thrust_n)) * np.tanh(rates_mps / leg.friction_velocity_mps)

    def step(self, thrust_n: np.ndarray) -> LegSensors:
        """Apply thrusts ``(6,)`` (N, positive extends) for one sample period; return the reading."""
        thrust = np.asarray(thrust_n, dtype=float)
        if thrust.shape != (self._n,):
            raise ValueError(f"thrust_n must have shape ({self._n},), got {thrust.shape}")
        require_finite("pybullet leg thrust_n", thrust)
        pb = self._bc
        self._thrust = thrust
        for _ in range(self.config.substeps):
            force = thrust
            if self.config.friction:
                _, dq = self.joint_states()
                self.last_friction_n = self.friction_n(dq, thrust)
                force = thrust + self.last_friction_n
            pb.setJointMotorControlArray(self._leg_id, self._pr, pybullet.TORQUE_CONTROL, forces=force.tolist())
            pb.stepSimulation()
        self.t_s += self.sample_time_s
        return self.sensors()

    # Export ---------------------------------------------------------------------------
    def export_urdf(self, path: str | os.PathLike[str]) -> tuple[str, str, str]:
        """Write the open chains to ``path``, the platform and the closures beside it.

        Files: ``<stem>.urdf`` (base and six chains), ``<stem>_platform.urdf`` and
        ``<stem>_closures.json`` (the six spherical joints: piston link, point in its link
        frame, platform point in B, and the same pivots in the centre-of-mass frames that
        ``createConstraint`` takes).

        Returns:
            The three paths written.
        """
        leg_path = os.fspath(path)
        stem = leg_path[:-5] if leg_path.endswith(".urdf") else leg_path
        platform_path = stem + "_platform.urdf"
        closures_path = stem + "_closures.json"
        leg_urdf, platform_urdf = self.urdf_texts()
        closures = {
            "base_height_m": self.config.base_height_m,
            "length_offsets_m": self.length_offsets_m.tolist(),
            "neutral_pose": self.leg.neutral_pose().tolist(),
            "closures": [
                {"type": "point2point", "parent_urdf": os.path.basename(leg_path), "parent_link": f"piston{i}",
                 "parent_point_link_frame_m": [0.0, 0.0, 0.0],
                 "parent_point_com_frame_m": [0.0, 0.0, self.actuator.piston_com_m],
                 "child_urdf": os.path.basename(platform_path), "child_link": "platform",
                 "child_point_link_frame_m": self._b_m[i].tolist(),
                 "child_point_com_frame_m": self._b_m[i].tolist()}
                for i in range(self._n)
            ],
        }
        with open(leg_path, "w", encoding="utf-8") as fh:
            fh.write(leg_urdf)
        with open(platform_path, "w", encoding="utf-8") as fh:
            fh.write(platform_urdf)
        with open(closures_path, "w", encoding="utf-8") as fh:
            json.dump(closures, fh, indent=2)
        return leg_path, platform_path, closures_path


# Helpers ------------------------------------------------------------------------------
def _chain_frames(leg: LegConfig) -> list[np.ndarray]:
    """Chain frames Q_i ``(3, 3)``: z along the neutral actuator direction, x horizontal."""
    ik = Kinematics(leg).inverse(leg.neutral_pose())
    frames = []
    for n in ik.unit:
        x = np.cross(np.array([0.0, 0.0, 1.0]), n)
        x /= np.linalg.norm(x)
        frames.append(np.column_stack([x, np.cross(n, x), n]))
    return frames


def _matrix_to_quaternion(rot: np.ndarray) -> list[float]:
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


def _fmt(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)


def _inertial(mass_kg: float, com_z_m: float, inertia: tuple[float, float]) -> str:
    """URDF inertial element: mass on the link's z axis, (transverse, axial) inertia."""
    it, ia = inertia
    return (f'    <inertial><origin xyz="0 0 {com_z_m!r}" rpy="0 0 0"/><mass value="{mass_kg!r}"/>'
            f'<inertia ixx="{it!r}" ixy="0" ixz="0" iyy="{it!r}" iyz="0" izz="{ia!r}"/></inertial>')


__all__ = ["ActuatorBody", "PyBulletLegConfig", "PyBulletLegPlant"]
