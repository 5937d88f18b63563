"""What the two PyBullet worlds share: actuator and solver settings, actuator bodies, world setup.

:class:`sim.pybullet_leg.PyBulletLegPlant` (one leg) and :class:`sim.pybullet_robot.PyBulletRobot`
(the whole robot) model the same actuators with the same friction law and drive PyBullet the
same way. This module is the one home of what they share:

* :class:`BulletSettings`, the configuration fields of both (physics sub-steps, the solver,
  the loop-closure ERP, actuator friction, actuator sizes and end stops), inherited by
  :class:`sim.pybullet_leg.PyBulletLegConfig` and :class:`sim.world_config.PyBulletRobotConfig`;
* the actuators' mass distribution (:class:`ActuatorBody`) and the tiny universal-joint crosses;
* the friction law (:func:`actuator_friction_n`) and its explicit-integration slope
  (:func:`friction_slope_dt`);
* :class:`BulletWorld`: the per-instance client, its connect, physics set-up, loop closures,
  hot-loop bindings, close and ``with``;
* the chain helpers both worlds build and reset their chains with (:func:`read_back_chains`,
  :func:`u_joint_state`, :func:`free_joints`, :func:`matrix_to_quaternion`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields, replace
from types import TracebackType
from typing import Any, Self, TypeVar

import numpy as np

from legs.config import GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError
from sim._quiet import bullet_client, pybullet, quiet_stdout

TINY_MASS_KG = 1e-4
"""Mass of each universal-joint cross link (a multibody link needs a mass)."""
TINY_INERTIA_KGM2 = 1e-8
"""Principal inertia of each cross link (kg m^2)."""
FRICTION_MODE_MARGIN = 1.2
"""Margin on the lightest actuator mode's inverse mass (it varies by < 1 % over the workspace)."""
CONSTRAINT_MAX_FORCE_N = 1e9
"""Force limit of every loop closure (N): in effect none."""

_Settings = TypeVar("_Settings", bound="BulletSettings")


def check_number(name: str, value: object, low: float, strict: bool) -> None:
    """Raise ConfigError unless ``value`` is a finite number above ``low`` (``>=`` when not strict)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (value <= low if strict else value < low):                  # type: ignore[operator]
        relation = ">" if strict else ">="
        raise ConfigError(f"{name} must be a finite number {relation} {low}, got {value!r}")


@dataclass(frozen=True)
class BulletSettings:
    """Actuator and solver settings of both PyBullet worlds (the leg and the robot)."""

    substeps: int = 2
    """Physics steps per control period, each of sample_time_s / substeps."""
    friction: bool = True
    """Actuator friction after Table 1 (the numpy plant's law, :func:`actuator_friction_n`) as a
    prismatic joint force."""
    stribeck_velocity_mps: float = 0.01
    """Velocity scale of the static-to-dynamic friction transition (m/s)."""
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
    """Error reduction parameter of the loop closures (fraction of their drift corrected per step)."""
    stroke_limits: bool = True
    """End stops at length_min_m and length_max_m (limits of the prismatic joints)."""

    def __post_init__(self) -> None:
        for name in ("substeps", "solver_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("stribeck_velocity_mps", "solver_residual_threshold", "cylinder_length_m", "cylinder_radius_m",
                     "piston_length_m", "piston_radius_m"):
            check_number(name, getattr(self, name), 0.0, strict=True)
        check_unit_interval("erp", self.erp)


def check_unit_interval(name: str, value: object) -> None:
    """Raise ConfigError unless ``value`` is a number in [0, 1]."""
    if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
        raise ConfigError(f"{name} must lie in [0, 1], got {value!r}")


def with_overrides(config: _Settings, overrides: dict[str, Any], owner: str) -> _Settings:
    """``config`` with single fields replaced; an unknown name raises ConfigError naming ``owner``."""
    if not overrides:
        return config
    known = {f.name for f in fields(config)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ConfigError(f"unknown {owner} options {unknown}; known: {sorted(known)}")
    return replace(config, **overrides)


# Actuators ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ActuatorBody:
    """Mass distribution of one actuator, shared by the URDF and :class:`sim.pybullet_leg.LegMechanism`.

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
    def from_configs(cls, leg: LegConfig, config: BulletSettings) -> "ActuatorBody":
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


def solid_cylinder(mass_kg: float, radius_m: float, length_m: float) -> tuple[float, float]:
    """(transverse, axial) principal inertia of a uniform solid cylinder about its centroid."""
    return (mass_kg * (3.0 * radius_m**2 + length_m**2) / 12.0, 0.5 * mass_kg * radius_m**2)


# The world -------------------------------------------------------------------------------
class BulletWorld:
    """Lifecycle shared by the PyBullet worlds: the per-instance client, set-up, close, ``with``.

    Subclasses call :meth:`_connect` in their constructor, then :meth:`_start_physics`,
    :meth:`_close_loop` per spherical joint and :meth:`_bind_hot_loop` while building.
    """

    _client: bullet_client.BulletClient | None = None

    @property
    def client(self) -> bullet_client.BulletClient:
        """The world's own PyBullet client (RuntimeError once closed)."""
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


    def _connect(self, mode: int) -> None:
        """Open this world's own PyBullet server (``pybullet.DIRECT`` or ``pybullet.GUI``)."""
        with quiet_stdout():                  # PyBullet prints "argv[0]=" on C stdout at connect
            self._client = bullet_client.BulletClient(connection_mode=mode)

    def _start_physics(self, settings: BulletSettings, dt_s: float, **contact: float) -> bullet_client.BulletClient:
        """Empty the world, set gravity, the physics step ``dt_s`` (s) and the solver; return the client.

        Args:
            settings: the solver settings.
            dt_s: physics step (s).
            **contact: further ``setPhysicsEngineParameter`` keywords (the robot's contact ERPs).
        """
        pb = self.client
        pb.resetSimulation()
        pb.setGravity(0.0, 0.0, -GRAVITY_MPS2)
        pb.setTimeStep(dt_s)
        pb.setPhysicsEngineParameter(numSolverIterations=settings.solver_iterations, numSubSteps=0,
                                     solverResidualThreshold=settings.solver_residual_threshold, erp=settings.erp,
                                     deterministicOverlappingPairs=1, **contact)
        return pb

    def _close_loop(self, parent: int, parent_link: int, child: int, parent_pivot_m: list[float],
                    child_pivot_m: list[float], erp: float) -> int:
        """A spherical joint (``JOINT_POINT2POINT``, pivots in the centre-of-mass frames); its id."""
        pb = self.client
        cid = pb.createConstraint(parent, parent_link, child, -1, pybullet.JOINT_POINT2POINT, [0.0, 0.0, 0.0],
                                  parent_pivot_m, child_pivot_m)
        pb.changeConstraint(cid, maxForce=CONSTRAINT_MAX_FORCE_N, erp=erp)
        return int(cid)

    def _bind_hot_loop(self) -> None:
        """Bind the per-tick calls once: the hot loop skips BulletClient's per-call attribute lookup."""
        pb = self.client
        # positional: the client's own functools.partial passes physicsClientId by keyword, parsed per call
        self._step_simulation = functools.partial(pybullet.stepSimulation, pb._client)
        self._set_joint_forces = pb.setJointMotorControlArray
        self._get_joint_states = pb.getJointStates
        self._get_base_pose = pb.getBasePositionAndOrientation
        self._get_base_velocity = pb.getBaseVelocity
        self._matrix_from_quaternion = pb.getMatrixFromQuaternion
        self._client_id = pb._client
        """The client id, for PyBullet's module functions called positionally (no keyword parsing)."""


# Chains ----------------------------------------------------------------------------------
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


def friction_slope_dt(inverse_mass: np.ndarray, dt_s: float) -> float:
    """Sub-step time times the lightest actuator mode's inverse mass, with margin (s/kg).

    Explicit friction stays stable if dt * slope * (lightest mode's 1/mass) <= 1; where it
    would not, :func:`actuator_friction_n` widens its velocity scale.

    Args:
        inverse_mass: J_p^T M^-1 J_p ``(6, 6)`` (1/kg) at the pose
            (:meth:`sim.pybullet_leg.LegMechanism.actuator_inverse_mass`).
        dt_s: physics sub-step (s).
    """
    lightest = float(np.linalg.eigvalsh(inverse_mass)[-1])
    return dt_s * lightest * FRICTION_MODE_MARGIN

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


__all__ = ["CONSTRAINT_MAX_FORCE_N", "FRICTION_MODE_MARGIN", "TINY_INERTIA_KGM2", "TINY_MASS_KG", "ActuatorBody",
           "BulletSettings", "BulletWorld", "ChainGeometry", "actuator_friction_n", "check_number",
           "check_unit_interval", "free_joints", "friction_slope_dt", "matrix_to_quaternion", "read_back_chains",
           "solid_cylinder", "u_joint_state", "with_overrides", "write_text"]
