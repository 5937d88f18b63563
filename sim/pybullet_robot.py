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

import math
import os
import sys
import tempfile
from typing import Any

import numpy as np

from legs.errors import ConfigError, NonFiniteInputError, WorkspaceError, require_finite
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics, LegIK
from legs.rotation import matrix_to_rpy, rpy_to_matrix
from robot.config import LEG_NAMES, RobotConfig
from robot.tick import record_builder
from sim._quiet import bullet_client, pybullet
from sim.bullet_common import (
    ActuatorBody,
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
from sim.pybullet_leg import LegMechanism
from sim.render import FrameRecorder, colour_robot
from sim.sensor_kernels import STATE_WIDTH, copy_finite, leg_frame_states, quaternion_matrices
from sim.terrain import build_terrain
from sim.urdf import urdf_texts, wheel_axle_m
from sim.world_config import PyBulletRobotConfig
from sim.world_statics import WorldStatics

WHEEL_MODES: tuple[str, ...] = ("locked", "velocity")
"""Wheel modes of :meth:`PyBulletRobot.set_wheel_mode`."""
PARK_M = np.array([0.0, 0.0, 20.0])
"""Where the feet wait for the first reset (m, world)."""
_leg_sensors = record_builder(LegSensors)
"""``LegSensors(t_s, lengths_m, rates_mps, true_pose, true_twist)`` for the per-tick readings."""


# The plant -------------------------------------------------------------------------------
class PyBulletRobot(WorldStatics, BulletWorld):
    """The whole robot in its own PyBullet world (DIRECT by default); a robot plant (read, apply, advance).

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

    def __new__(cls, robot: RobotConfig | None = None, config: PyBulletRobotConfig | None = None,
                **overrides: Any) -> "PyBulletRobot":
        """The world of the config's leg model: a :class:`sim.lumped_robot.LumpedRobot` for ``lumped``."""
        # the config's leg model picks the class: PyBulletRobot(robot, config) of the lumped
        # profile is a sim.lumped_robot.LumpedRobot (a subclass, as pathlib.Path gives a PosixPath)
        if cls is PyBulletRobot:
            cfg = with_overrides(PyBulletRobotConfig() if config is None else config, overrides, "PyBulletRobot")
            if cfg.leg_model == "lumped":
                from sim.lumped_robot import LumpedRobot

                cls = LumpedRobot
        return super().__new__(cls)

    def __init__(self, robot: RobotConfig | None = None, config: PyBulletRobotConfig | None = None,
                 **overrides: Any) -> None:
        cfg = with_overrides(PyBulletRobotConfig() if config is None else config, overrides, "PyBulletRobot")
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
        self.mechanism = self._leg_mechanism()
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
        self._axle_m = wheel_axle_m(robot)                             # platform centroid to axle (m)
        shape = (self.n_legs, self.n_actuators)
        self._thrust = np.zeros(shape)
        self._friction = np.zeros(shape)
        self._state_cache: dict[str, Any] = {}
        """Queries of the current physics state (read-only arrays), dropped by advance() and reset()."""
        self._slope_dt = np.zeros((self.n_legs, 1))
        self._wheel_modes = ["locked"] * self.n_legs
        self._wheel_targets = np.zeros(self.n_legs)
        self._rng = np.random.default_rng(cfg.imu_noise.seed)
        self._frames = FrameRecorder(cfg) if cfg.frames_dir is not None or cfg.gui else None
        self.t_s = 0.0
        self._connect(pybullet.GUI if cfg.gui else pybullet.DIRECT)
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
    def _leg_mechanism(self) -> LegMechanism:
        """The closed-form model of one leg's mechanism without its wheel, for the statics."""
        return LegMechanism(self.leg, self.actuator, 0.0)

    def _load_world(self) -> bullet_client.BulletClient:
        """Physics set-up, terrain, the body and the feet (``_body_id``, ``_foot_ids``, ``_wheel``)."""
        cfg, robot = self.config, self.robot
        pb = self._start_physics(cfg, self._dt_s, contactERP=cfg.contact_erp, frictionERP=cfg.friction_erp,
                                 contactSlop=cfg.contact_slop_m)
        if cfg.gui:
            pb.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
        self._terrain_ids = build_terrain(pb, cfg.terrain)
        body_urdf, foot_urdf = urdf_texts(robot, cfg)
        # implicit cylinders: without the flag PyBullet meshes a URDF cylinder and adds a 1 mm margin
        flags = (pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_MAINTAIN_LINK_ORDER
                 | pybullet.URDF_USE_IMPLICIT_CYLINDER)
        with tempfile.TemporaryDirectory(prefix="naza_robot_") as tmp:
            body_path = os.path.join(tmp, "body.urdf")
            foot_path = os.path.join(tmp, "foot.urdf")
            write_text(body_path, body_urdf)
            write_text(foot_path, foot_urdf)
            self._body_id = pb.loadURDF(body_path, basePosition=[0.0, 0.0, robot.standing_height_m()],
                                        useFixedBase=False, flags=flags)
            self._foot_ids = [pb.loadURDF(foot_path, basePosition=(PARK_M + [3.0 * k, 0.0, 0.0]).tolist(),
                                          useFixedBase=False, flags=flags) for k in range(self.n_legs)]
        foot0 = self._foot_ids[0]
        self._foot_joint_names = {pb.getJointInfo(foot0, j)[1].decode(): j for j in range(pb.getNumJoints(foot0))}
        self._wheel = self._foot_joint_names["wheel"]
        self._payload_link = 0 if robot.payload_kg > 0.0 else None
        free_joints(pb, self._body_id)
        for foot in self._foot_ids:
            free_joints(pb, foot)
            pb.changeDynamics(foot, self._wheel, lateralFriction=robot.ground_friction, rollingFriction=0.0,
                              spinningFriction=0.0, restitution=0.0)
            if cfg.wheel_contact_stiffness_npm > 0.0:          # a compliant tyre (rigid when 0)
                pb.changeDynamics(foot, self._wheel, contactStiffness=cfg.wheel_contact_stiffness_npm,
                                  contactDamping=cfg.wheel_contact_damping_nspm)
        pb.changeDynamics(self._body_id, -1, lateralFriction=robot.ground_friction, restitution=0.0)
        self._body_masses = np.array([pb.getDynamicsInfo(self._body_id, j)[0]
                                      for j in range(-1, pb.getNumJoints(self._body_id))])
        self._bases = [self._body_id, *self._foot_ids]
        self._foot_of = {foot: k for k, foot in enumerate(self._foot_ids)}
        self._terrain_set = frozenset(self._terrain_ids)
        self._get_contact_points = pybullet.getContactPoints    # called with the client id, positional
        self.body_joints_m = np.array([self._hips[k] + self._a_m @ self._hip_rot[k].T for k in range(self.n_legs)])
        """Body joints a_i of every leg ``(n_legs, 6, 3)`` in the body frame (about its centre of mass) (m)."""
        return pb

    def _build(self) -> None:
        pb = self._load_world()
        cfg = self.config
        m = self.n_actuators
        foot0 = self._foot_ids[0]
        n_joints = pb.getNumJoints(foot0)
        names = self._foot_joint_names
        park = PARK_M
        self._u1 = [names[f"u{i}_x"] for i in range(m)]
        self._u2 = [names[f"u{i}_y"] for i in range(m)]
        self._pr = [names[f"p{i}"] for i in range(m)]     # the prismatic joints; child links: the cylinders
        # the chains as PyBullet stores them (the same URDF for every foot), in the platform frame B
        chains = read_back_chains(pb, foot0, list(range(n_joints)), self._u1, self._pr, park, np.eye(3))
        self._b_sim_m = chains.base_joints_m
        self._chain_rot_sim = chains.frames
        self.length_offsets_m = np.tile(chains.length_offsets_m, (self.n_legs, 1))
        self._tip_in_com = chains.tip_in_com_m
        # closures: upper end of cylinder (k, i) to body point hip_k + R_hip_k a_i (body COM = frame origin)
        self._constraint_ids = [self._close_loop(foot, self._pr[i], self._body_id, self._tip_in_com[i].tolist(),
                                                 self.body_joints_m[k, i].tolist(), cfg.erp)
                                for k, foot in enumerate(self._foot_ids) for i in range(m)]
        self._foot_links = list(range(n_joints))
        self._foot_link_masses = np.array([pb.getDynamicsInfo(foot0, j)[0] for j in self._foot_links])
        self._foot_base_mass = float(pb.getDynamicsInfo(foot0, -1)[0])
        self._cross_mass_kg = float(self._foot_link_masses[self._u1[0]])
        colour_robot(pb, self._body_id, self._payload_link, self._foot_ids, self._wheel, self._u2, self._pr)
        self._bind_hot_loop()

    # Standing poses -------------------------------------------------------------------
    def standing_foot_poses(self, foot_z_leg: float | None = None) -> np.ndarray:
        """Feet straight below their bases, level, at ``foot_z_leg`` (neutral when None): ``(n_legs, 6)``."""
        poses = np.tile(self.leg.neutral_pose(), (self.n_legs, 1))
        if foot_z_leg is not None:
            check_number("foot_z_leg", foot_z_leg, -math.inf, strict=True)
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
        pb = self.client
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
            self._slope_dt[k, 0] = friction_slope_dt(self.mechanism.actuator_inverse_mass(ik), self._dt_s)
        self._thrust[:] = 0.0
        self._friction[:] = 0.0
        for k in range(self.n_legs):
            self.set_wheel_mode(k, "locked")
        self._rng = np.random.default_rng(self.config.imu_noise.seed)
        self.t_s = float(t_s)
        if self._frames is not None:
            self._frames.reset(self.t_s)
        return self.read()

    def _place(self, body_pose: np.ndarray, iks: list[LegIK]) -> None:
        pb = self.client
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
        pb = self.client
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
    # read-only arrays (the contacts as their sums) until the next physics step or reset; the
    # public methods return fresh arrays.
    def _raw_state(self) -> np.ndarray:
        """Body and feet base states ``(1 + n_legs, STATE_WIDTH)``: position, quaternion, velocity, omega (world).

        14 queries (pose and velocity of every base) into one array; read-only, cached.
        """
        got = self._state_cache.get("raw")
        if got is None:
            pose, vel, cid = pybullet.getBasePositionAndOrientation, pybullet.getBaseVelocity, self._client_id
            flat: list[float] = []
            for mb in self._bases:
                p, q = pose(mb, cid)
                v, w = vel(mb, cid)
                flat += p
                flat += q
                flat += v
                flat += w
            # every entry a float: fromiter skips the dtype discovery of np.array
            got = np.fromiter(flat, float, len(flat)).reshape(len(self._bases), STATE_WIDTH)
            got.flags.writeable = False
            self._state_cache["raw"] = got
        return got

    def _rotations(self) -> np.ndarray:
        """Rotations ``(1 + n_legs, 3, 3)`` of the body (row 0) and the feet (read-only, cached)."""
        got = self._state_cache.get("rot")
        if got is None:
            got = np.empty((len(self._bases), 3, 3))
            quaternion_matrices(self._raw_state(), got)
            got.flags.writeable = False
            self._state_cache["rot"] = got
        return got

    def _body_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Body position ``(3,)``, rotation ``(3, 3)``, velocity ``(3,)``, omega ``(3,)`` (world; read-only)."""
        raw = self._raw_state()
        return raw[0, 0:3], self._rotations()[0], raw[0, 7:10], raw[0, 10:13]

    def _feet(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Feet positions ``(n, 3)``, rotations ``(n, 3, 3)``, velocities and omegas ``(n, 3)`` (world; read-only)."""
        raw = self._raw_state()
        return raw[1:, 0:3], self._rotations()[1:], raw[1:, 7:10], raw[1:, 10:13]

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
        out = np.empty((self.n_legs, 12))                        # feet in their leg frames (sim/sensor_kernels.py)
        leg_frame_states(p_b, r_b, v_b, w_b, p_f, r_f, v_f, w_f, self._hip_rot_arr, self._hip_in_leg, out)
        frames = list(out.reshape(2 * self.n_legs, 6))            # per leg its pose, then its twist
        t_s, build = self.t_s, _leg_sensors
        return [build(t_s, length, rate, frames[2 * k], frames[2 * k + 1])
                for k, (length, rate) in enumerate(zip(lengths, dq, strict=True))]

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
        if copy_finite(arr, self._thrust) >= 0:      # the thrusts are kept only when every one is finite
            finite = np.isfinite(arr)
            k = int(np.flatnonzero(~finite.all(axis=1))[0])
            bad = np.flatnonzero(~finite[k])
            raise NonFiniteInputError(f"{self._names[k]} thrust holds non-finite values at actuators "
                                      f"{bad.tolist()}: {arr[k, bad].tolist()}")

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
        if self._frames is not None and self._frames.due(self.t_s):
            self._frames.record(self)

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
            # sums as one getContactPoints(bodyA=foot, linkIndexA=wheel) per foot, and cheaper);
            # a point counts when one side is the terrain and the other a foot's wheel link
            sums = [0.0] * self.n_legs
            foot_of, wheel, terrain = self._foot_of, self._wheel, self._terrain_set
            for p in self._get_contact_points(-1, -1, -2, -2, self._client_id):
                if p[1] in terrain:
                    k = foot_of.get(p[2])
                    if k is not None and p[4] == wheel:
                        sums[k] += p[9]
                elif p[2] in terrain:
                    k = foot_of.get(p[1])
                    if k is not None and p[3] == wheel:
                        sums[k] += p[9]
            got = sums
            self._state_cache["contacts"] = got
        forces = np.array(got)
        return forces > self.config.contact_force_threshold_n, forces

    def body_contact_n(self) -> float:
        """Normal force (N) of the body box on the terrain after the last step: > 0 means it fell."""
        pb = self.client
        terrain = set(self._terrain_ids)
        return float(sum(p[9] for p in pb.getContactPoints(bodyA=self._body_id, linkIndexA=-1) if p[2] in terrain))

    def wheel_clearance_m(self) -> np.ndarray:
        """Distance ``(n_legs,)`` (m) of each wheel from the terrain now (negative: penetration)."""
        pb = self.client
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
        self.client.setJointMotorControl2(self._foot_ids[leg], self._wheel, pybullet.VELOCITY_CONTROL,
                                       targetVelocity=speed, force=torque)
        self._wheel_modes[leg] = mode
        self._wheel_targets[leg] = speed

    def wheel_modes(self) -> list[tuple[str, float]]:
        """(mode, target speed rad/s) of every wheel."""
        return [(m, float(s)) for m, s in zip(self._wheel_modes, self._wheel_targets, strict=True)]

    def wheel_speeds(self) -> np.ndarray:
        """Wheel speeds ``(n_legs,)`` relative to their platforms (rad/s)."""
        pb = self.client
        return np.array([pb.getJointState(foot, self._wheel)[1] for foot in self._foot_ids])

    # Diagnostics ----------------------------------------------------------------------
    def closure_errors_m(self) -> np.ndarray:
        """Distance ``(n_legs, 6)`` (m) between every cylinder's upper end and its body joint."""
        pb = self.client
        tips = np.array([[s[4] for s in pb.getLinkStates(foot, self._pr, computeForwardKinematics=1)]
                         for foot in self._foot_ids])
        p_b, r_b, _, _ = self._body_frame()
        joints = p_b + self.body_joints_m @ r_b.T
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


# Helpers ----------------------------------------------------------------------------------
def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """The arrays, flagged read-only (cached state: a caller that writes into one fails loudly)."""
    for arr in arrays:
        arr.flags.writeable = False
    return arrays


__all__ = ["WHEEL_MODES", "PyBulletRobot"]
