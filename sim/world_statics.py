"""Statics of the PyBullet robot's world: masses, centre of mass, ground reactions, static thrusts.

:class:`WorldStatics` is the part of :class:`sim.pybullet_robot.PyBulletRobot` that reads the
world's masses and contact points and balances them: the least-norm ground reaction is
solved by :func:`robot.statics.least_norm_ground_forces_n` (the one solver of the project),
each leg's thrusts by :meth:`sim.pybullet_leg.LegMechanism.static_thrust_n`
(derivations in docs/pybullet-robot.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from legs.config import GRAVITY_MPS2, LegConfig
from legs.errors import require_finite
from robot.config import RobotConfig
from robot.statics import least_norm_ground_forces_n
from sim._quiet import bullet_client
from sim.bullet_common import ActuatorBody
from sim.pybullet_leg import LegMechanism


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


class WorldStatics:
    """Masses, centre of mass and statics of the world (a base of :class:`sim.pybullet_robot.PyBulletRobot`).

    Reads what the world's constructor builds (the attributes below) and its state queries.
    """

    robot: RobotConfig
    leg: LegConfig
    n_legs: int
    n_actuators: int
    actuator: ActuatorBody
    mechanism: LegMechanism
    client: bullet_client.BulletClient
    _body_id: int
    _payload_link: int | None
    _body_masses: np.ndarray
    _foot_ids: list[int]
    _foot_links: list[int]
    _foot_link_masses: np.ndarray
    _foot_base_mass: float
    _cross_mass_kg: float
    _axle_m: float
    _hip_rot: list[np.ndarray]
    _thrust: np.ndarray
    _body_frame: Any
    _feet: Any
    leg_iks: Any
    foot_contacts: Any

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
        pb = self.client
        p_b, _, _, _ = self._body_frame()
        moment = self._body_masses[0] * p_b
        for link, mass in enumerate(self._body_masses[1:]):          # the payload, the lumped legs' housings
            moment = moment + mass * np.array(pb.getLinkState(self._body_id, link, computeForwardKinematics=1)[0])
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
        return least_norm_ground_forces_n(self.wheel_contact_points_m(), self.centre_of_mass_m(),
                                          self.masses_kg()["total"] * GRAVITY_MPS2, np.ones(self.n_legs))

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

    def _actuator_hang_n(self, lengths_m: np.ndarray, nz: np.ndarray) -> float:
        """The weight (N) one leg's actuators hang on their body joints, at lengths ``(6,)`` and world n_z ``(6,)``.

        Articulated: per actuator (derivation in docs/pybullet-robot.md)
        (m_c + m_p) g - m_p g n_z^2 - g (1 - n_z^2) (m_c d_c + m_p (l - d_p)) / l.
        """
        act, g = self.actuator, GRAVITY_MPS2
        k_t = (act.cylinder_mass_kg * act.cylinder_com_m
               + act.piston_mass_kg * (lengths_m - act.piston_com_m)) / lengths_m
        return float(((act.cylinder_mass_kg + act.piston_mass_kg) * g - act.piston_mass_kg * g * nz**2
                      - k_t * g * (1.0 - nz**2)).sum())

    def weight_carried_n(self) -> WeightBalance:
        """Vertical balance of the body under the last applied thrusts at the current state."""
        leg = self.leg
        _, r_b, _, _ = self._body_frame()
        g = GRAVITY_MPS2
        vertical = hang = 0.0
        for k, ik in enumerate(self.leg_iks()):
            units_w = ik.unit @ (r_b @ self._hip_rot[k]).T             # (6, 3) world
            nz = units_w[:, 2]
            vertical += float(-(self._thrust[k] * nz).sum())
            hang += self._actuator_hang_n(ik.lengths_m, nz)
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


__all__ = ["WeightBalance", "WorldStatics"]
