"""The robot with lumped legs: each foot only its platform and wheel, the actuators force elements.

The ``lumped`` physics profile (sim/world_config.py) builds this world;
``PyBulletRobot(robot, config)`` returns a :class:`LumpedRobot` when the config's profile has
``legs = "lumped"``. It is :class:`sim.pybullet_robot.PyBulletRobot` (the same plant interface,
reset, body, contacts, wheels, statics and diagnostics) with another leg model:

* multibody ``body`` as in the articulated world, plus a fixed link ``housings`` that holds
  the cylinders' share of the actuator masses (below) as point masses at the 36 body joints
  a_i = hip_k + R_hip_k a_i;
* six multibodies ``foot{k}`` (7 DoF each): the platform (base) and the wheel (revolute), no
  chains and no loop closures;
* the six actuators of each leg as force elements along the line from a_i (on the body) to
  b_i (on the platform): the thrust plus the actuator friction of the articulated world (the
  law of :func:`sim.bullet_common.actuator_friction_n`, on the actuator's rate and thrust) push
  the platform along n_i = (b_i - a_i) / l_i and the body along -n_i. Per physics step they are
  summed, per foot, to one force at its centre of mass and one torque about it and, for the
  body, to one force and one torque (``applyExternalForce`` / ``applyExternalTorque`` in the
  world frame, 14 calls; Bullet clears them after every step).

Masses, lumped as the leg model lumps them (legs/config.py
:meth:`~legs.config.LegConfig.lumped_actuator_mass_kg`, docs/leg-model.md): each actuator's
piston plus a third of its cylinder (a rod pivoting at its body end moves, for its swing, like
a third of its mass at the far end) at the platform joint b_i, in the platform's mass and
inertia (:meth:`~legs.config.LegConfig.moving_inertia_kgm2`); the other two thirds of the
cylinder at the body joint a_i, on the body. The robot weighs what the articulated one weighs
less the universal-joint crosses (6 x 1e-4 kg per leg). What the lumping leaves out: the
actuators' own rotational dynamics beyond these point masses, the axial spin, and the stroke's
end stops (no force element limits the length; the controller keeps the legs in their
workspace and :meth:`reset` checks it).

Everything the world needs of a physics state, the rotations, lengths and rates read by
:meth:`read`, the friction and the wrench sums, comes from one compiled kernel
(:func:`sim.lumped_kernels.lumped_step`) on the 14 base queries of the state; no joint query.
The kernel also hands back the wrenches with their points of application as one nested list
(``tolist``), and the body's pose and twist that :meth:`body_state` returns.
The loops are closed by construction: :meth:`closure_error_m` is 0.
"""

from __future__ import annotations

from itertools import repeat

import numpy as np

from legs.config import GRAVITY_MPS2
from legs.interfaces import LegSensors
from legs.kinematics import LegIK
from legs.rotation import rpy_to_matrix
from sim._quiet import pybullet
from sim.bullet_common import ActuatorBody, matrix_to_quaternion
from sim.lumped_kernels import const_offsets, lumped_step, out_offsets
from sim.pybullet_leg import LegMechanism
from sim.pybullet_robot import PyBulletRobot, _leg_sensors, _read_only
from sim.render import colour_robot
from sim.urdf import lumped_body_share_kg


class LumpedRobot(PyBulletRobot):
    """The whole robot with lumped legs (module docstring); built by ``PyBulletRobot`` for the ``lumped`` profile.

    Attributes (beyond :class:`sim.pybullet_robot.PyBulletRobot`'s):
        body_share_kg: the mass of one actuator lumped at its body joint (kg).
        platform_share_kg: the mass of one actuator lumped at its platform joint (kg).
    """

    # World construction ---------------------------------------------------------------
    def _leg_mechanism(self) -> LegMechanism:
        # the platform with the six lumped masses: their weight acts at the centroid (sum b_i = 0)
        massless = ActuatorBody(0.0, self.actuator.cylinder_com_m, (0.0, 0.0), 0.0, self.actuator.piston_com_m,
                                (0.0, 0.0))
        self.platform_share_kg = self.leg.lumped_actuator_mass_kg()
        self.body_share_kg = lumped_body_share_kg(self.leg)
        return LegMechanism(self.leg, massless, self.n_actuators * self.platform_share_kg)

    def _build(self) -> None:
        pb = self._load_world()
        self.length_offsets_m = np.full((self.n_legs, self.n_actuators), self.leg.length_min_m)
        """Length at "prismatic position" 0 of :meth:`joint_states` ``(n_legs, 6)``: the closed length (m)."""
        self._b_sim_m = self._b_m.copy()
        self._foot_links = [self._wheel]
        self._foot_link_masses = np.array([pb.getDynamicsInfo(self._foot_ids[0], self._wheel)[0]])
        self._foot_base_mass = float(pb.getDynamicsInfo(self._foot_ids[0], -1)[0])
        self._cross_mass_kg = 0.0
        self._constraint_ids: list[int] = []
        n, m = self.n_legs, self.n_actuators
        leg = self.leg
        # the kernel's constants in one flat buffer (sim/lumped_kernels.py const_offsets)
        c = const_offsets(n, m)
        self._consts = np.concatenate([self.body_joints_m.ravel(), self._b_m.ravel(), self._hip_rot_arr.ravel(),
                                       self._hip_in_leg.ravel(),
                                       [leg.static_friction_coeff, leg.dynamic_friction_coeff, leg.friction_preload_n,
                                        leg.friction_velocity_mps, self.config.stribeck_velocity_mps],
                                       np.zeros(n), [1.0 if self.config.friction else 0.0]])
        self._slope = self._consts[c[5]:c[6]]
        """Per leg the friction law's slope_dt (s/kg), a view into the constants, set by :meth:`reset`."""
        self._out_at = out_offsets(n, m)
        colour_robot(pb, self._body_id, self._payload_link, self._foot_ids, self._wheel, [], [])
        self._bind_hot_loop()
        # the kernel's outputs inside advance(), reused: the wrenches to apply, the last friction
        o = self._out_at
        self._advance_out = np.empty(o[7])
        self._loads = self._advance_out[o[5]:o[6]].reshape(n + 1, 3, 3)
        self._friction = self._advance_out[o[4]:o[5]].reshape(n, m)
        self._friction[:] = 0.0
        self._apply_force = pybullet.applyExternalForce             # called with the client id, positional
        self._apply_torque = pybullet.applyExternalTorque

    def _place(self, body_pose: np.ndarray, iks: list[LegIK]) -> None:
        pb = self.client
        r_b = rpy_to_matrix(*body_pose[3:])
        p_b = body_pose[:3]
        pb.resetBasePositionAndOrientation(self._body_id, p_b.tolist(), matrix_to_quaternion(r_b))
        pb.resetBaseVelocity(self._body_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        for k, ik in enumerate(iks):
            foot = self._foot_ids[k]
            r_n = r_b @ self._hip_rot[k]
            p_foot = p_b + r_b @ self._hips[k] + r_n @ ik.position_m
            pb.resetBasePositionAndOrientation(foot, p_foot.tolist(), matrix_to_quaternion(r_n @ ik.rotation))
            pb.resetBaseVelocity(foot, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
            pb.resetJointState(foot, self._wheel, 0.0, 0.0)

    def reset(self, t_s: float = 0.0, body_pose: np.ndarray | None = None,
              foot_poses_leg: np.ndarray | None = None) -> list[LegSensors]:
        """As :meth:`sim.pybullet_robot.PyBulletRobot.reset` (no chains to close)."""
        out = super().reset(t_s, body_pose, foot_poses_leg)
        self._slope[:] = self._slope_dt[:, 0]
        return out

    # State: one kernel per physics state ----------------------------------------------
    def _geometry(self) -> np.ndarray:
        """:func:`sim.lumped_kernels.lumped_step`'s flat outputs at the current state (cached read-only).

        The geometry, the leg frames and the body's state; not the friction nor the wrenches (parts 4
        and 5 are not written: no reader needs them at a measured state, and :meth:`advance` works
        them out for the thrusts it applies). :meth:`_out` cuts the named parts.
        """
        got = self._state_cache.get("geometry")
        if got is None:
            got = np.empty(self._out_at[7])
            lumped_step(self._raw_state(), self._consts, self._thrust, got, True, False)   # frames, no wrenches
            got.flags.writeable = False
            self._state_cache["geometry"] = got
        return got

    def _out(self, flat: np.ndarray, part: int, shape: tuple[int, ...]) -> np.ndarray:
        """Part ``part`` (an index of :func:`sim.lumped_kernels.out_offsets`) of the flat outputs as ``shape``."""
        o = self._out_at
        return flat[o[part]:o[part + 1]].reshape(shape)

    def _rotations(self) -> np.ndarray:
        return self._out(self._geometry(), 0, (self.n_legs + 1, 3, 3))

    def _joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        got = self._state_cache.get("joints")
        if got is None:
            geo, shape = self._geometry(), (self.n_legs, self.n_actuators)
            got = _read_only(self._out(geo, 1, shape) - self.length_offsets_m, self._out(geo, 2, shape))
            self._state_cache["joints"] = got
        return got

    # RobotPlant -----------------------------------------------------------------------
    def read(self) -> list[LegSensors]:
        """As :meth:`sim.pybullet_robot.PyBulletRobot.read`: lengths and rates from the closed-form geometry."""
        self._require_open()
        o, n = self._out_at, self.n_legs
        # lengths (n, 6), rates (n, 6) and leg frames (n, 12) lie side by side in the outputs: one
        # copy, cut into (6,) rows in one go (six actuators, six pose axes): the lengths, the rates,
        # then per leg its pose and twist
        rows = list(self._geometry()[o[1]:o[4]].copy().reshape(4 * n, 6))
        return list(map(_leg_sensors, repeat(self.t_s, n), rows[:n], rows[n:2 * n], rows[2 * n::2], rows[2 * n + 1::2]))

    def body_state(self) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`sim.pybullet_robot.PyBulletRobot.body_state`, from the kernel's outputs."""
        self._require_open()
        o = self._out_at
        got = self._geometry()[o[6]:o[7]].copy()       # one fresh buffer: the pose and the twist are its halves
        return got[:6], got[6:]

    def advance(self) -> None:
        """Advance one control period: ``substeps`` physics steps, the actuators' wrenches applied before each."""
        self._require_open()
        force, torque, world, cid = self._apply_force, self._apply_torque, pybullet.WORLD_FRAME, self._client_id
        consts, thrust, out, loads, bases = self._consts, self._thrust, self._advance_out, self._loads, self._bases
        for _ in range(self.config.substeps):
            lumped_step(self._raw_state(), consts, thrust, out, False, True)   # the wrenches; no leg frames
            for mb, (f, t, com) in zip(bases, loads.tolist(), strict=True):
                force(mb, -1, f, com, world, cid)
                torque(mb, -1, t, world, cid)
            self._step_simulation()
            self._state_cache.clear()
        self.t_s += self.sample_time_s
        if self._frames is not None and self._frames.due(self.t_s):
            self._frames.record(self)

    # Diagnostics ----------------------------------------------------------------------
    def closure_errors_m(self) -> np.ndarray:
        """Zeros ``(n_legs, 6)``: the force elements join the body and the platform joints by construction."""
        return np.zeros((self.n_legs, self.n_actuators))

    def masses_kg(self) -> dict[str, float]:
        """Masses (kg) by part, as the articulated world's (the lumped shares counted as cylinders and pistons)."""
        n, m = self.n_legs, self.n_actuators
        leg, robot = self.leg, self.robot
        payload = float(self._body_masses[1]) if self._payload_link is not None else 0.0
        out = {"body": float(self._body_masses[0]), "payload": payload, "crosses": 0.0,
               "cylinders": n * m * leg.cylinder_mass_kg, "pistons": n * m * leg.piston_mass_kg,
               "platforms": n * leg.platform_mass_kg, "wheels": n * robot.wheel_mass_kg}
        out["total"] = sum(out.values())
        return out

    def _actuator_hang_n(self, lengths_m: np.ndarray, nz: np.ndarray) -> float:
        # the cylinders' share at the body joints is the body's own mass: it hangs there at any pose
        return float(lengths_m.shape[0] * self.body_share_kg * GRAVITY_MPS2)


__all__ = ["LumpedRobot"]
