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
import os
import tempfile
from dataclasses import dataclass
from typing import Any

import numpy as np

from legs.config import CONTROL_PERIOD_S, DEFAULT_LEG, GRAVITY_MPS2, LegConfig
from legs.errors import require_finite
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics, LegIK
from legs.rotation import matrix_to_rpy, rpy_rate_matrix, skew
from sim._quiet import pybullet
from sim.bullet_common import (
    ActuatorBody,
    BulletSettings,
    BulletWorld,
    actuator_friction_n,
    check_number,
    free_joints,
    friction_slope_dt,
    matrix_to_quaternion,
    read_back_chains,
    u_joint_state,
    with_overrides,
    write_text,
)
from sim.urdf import chain_frames, chain_urdf, visual_xml


@dataclass(frozen=True)
class PyBulletLegConfig(BulletSettings):
    """Options of the PyBullet leg plant (geometry, masses, friction coefficients: LegConfig).

    The actuator and solver settings it shares with the robot are those of
    :class:`sim.bullet_common.BulletSettings`.
    """

    sample_time_s: float = CONTROL_PERIOD_S
    """Control period per :meth:`PyBulletLegPlant.step` (s)."""
    payload_kg: float = 0.0
    """Extra point mass carried at the platform centroid (kg)."""
    base_height_m: float = 1.5
    """World height of frame N (the base plate); the platform hangs about 1 m below it (m)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("sample_time_s", "base_height_m"):
            check_number(name, getattr(self, name), 0.0, strict=True)
        check_number("payload_kg", self.payload_kg, 0.0, strict=False)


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
        cfg = with_overrides(PyBulletLegConfig() if config is None else config, overrides, "PyBulletLegPlant")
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
        self._connect(pybullet.DIRECT)
        try:
            self._build()
            self.reset(0.0, leg.neutral_pose())
        except BaseException:
            self.close()
            raise

    # World construction ---------------------------------------------------------------
    def _build(self) -> None:
        cfg = self.config
        pb = self._start_physics(cfg, self._dt_s)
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
            self._close_loop(self._leg_id, self._pr[i], self._platform_id, self._tip_in_com[i].tolist(),
                             self._b_m[i].tolist(), cfg.erp)
        self._bind_hot_loop()

    def _read_back_geometry(self, all_joints: list[int]) -> None:
        """Take the chains' geometry as PyBullet stores it (:func:`read_back_chains`)."""
        chains = read_back_chains(self.client, self._leg_id, all_joints, self._u1, self._pr, self._origin, np.eye(3))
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
        pb = self.client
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
        self._friction_slope_dt = friction_slope_dt(self.mechanism.actuator_inverse_mass(ik), self._dt_s)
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
        states = self.client.getLinkStates(self._leg_id, self._pr, computeForwardKinematics=1)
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


__all__ = ["LegMechanism", "PyBulletLegConfig", "PyBulletLegPlant"]
