"""The robot's leg controllers, fed by the host.

One :class:`legs.controller.LegController` per leg, each with its own MPC and OSQP
workspace (the slave CPUs of the real robot).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from legs.controller import ControllerConfig, LegController
from legs.interfaces import LegCommand, LegReference, LegSensors
from legs.mpc import MpcConfig
from robot.config import RobotConfig

ROBOT_LEG_CONTROLLER = ControllerConfig(mpc=MpcConfig(disturbance_observer=False, input_rate_weight=1e-3))
"""A robot leg's controller: the single-leg defaults without the integrating disturbance
estimate, and with ten times the single leg's input-rate weight. On the robot, Coulomb
friction at standstill plus integral action gives a hunting limit cycle, and in stance an
integrator winds up internal forces between legs; the ground reaction enters as a measured
disturbance instead (docs/robot.md).

The input-rate weight: with the single leg's R = 1e-4 (against Q = 1) the MPC all but inverts
its model every sample, which leaves almost no margin at the Nyquist frequency (1 kHz) for what
the model leaves out. A swing foot that has just left the ground responds to thrust 1.3 to 2.1
times as strongly as its model says (measured in PyBullet at lift-off; likely causes: the
wheel's centre of mass sits 7 cm below the platform centroid, unmodelled, and the lumped
cylinder masses do not all move with the platform along the legs), and it creeps at 3 to 5
mm/s, inside the steep part of the actuator friction law; a tripod stance foot sits on a stiff
unilateral contact. Both grew a period-two oscillation (residual of the one-step prediction x
1.3 per sample) that saturated the thrusts and made OSQP hit its iteration cap. R = 1e-3
removes it (the first 1.5 s of tripod walking at 0 and 400 kg: no saturation, every QP solved,
tracking within 0.02 mm; later, at 400 kg, the lone leg of a tripod's side saturates statically
once its foot is 2 cm off centre); R = 1e-2 is too soft for the 240 1/s position loop (a 100 Hz
oscillation of the swing feet instead)."""


@dataclass(frozen=True)
class RobotControllerConfig:
    """Settings shared by every leg controller of the robot."""

    leg: ControllerConfig = ROBOT_LEG_CONTROLLER
    """The per-leg controller settings (sample time, loops, MPC)."""


def swing_mass_kg(robot: RobotConfig) -> float:
    """Mass a leg moves in swing: platform, lumped actuators and the wheel (kg)."""
    return robot.leg.moving_mass_kg(actuators=True) + robot.wheel_mass_kg


def swing_inertia_kgm2(robot: RobotConfig) -> np.ndarray:
    """Inertia ``(3, 3)`` of a foot in swing about its centroid.

    Platform, lumped actuators and the wheel (axle along y, centre ``wheel_offset_m +
    wheel_radius_m`` below the centroid).
    """
    inertia = robot.leg.moving_inertia_kgm2(actuators=True)
    m, r, w = robot.wheel_mass_kg, robot.wheel_radius_m, robot.wheel_width_m
    d = robot.wheel_offset_m + r
    own = np.diag([m * (3 * r * r + w * w) / 12.0, 0.5 * m * r * r, m * (3 * r * r + w * w) / 12.0])
    return inertia + own + m * d * d * np.diag([1.0, 1.0, 0.0])


def supported_mass_kg(robot: RobotConfig) -> float:
    """Mass the stance legs carry: everything but the feet (platforms and wheels) (kg)."""
    feet = robot.n_legs * (robot.leg.platform_mass_kg + robot.wheel_mass_kg)
    return robot.total_mass_kg() - feet


class RobotLegControllers:
    """n leg controllers, updated together on the plant's clock.

    Args:
        robot: the robot model (number of legs, leg config, masses).
        config: per-leg controller settings; the model's swing mass includes the wheel.
    """

    def __init__(self, robot: RobotConfig, config: RobotControllerConfig = RobotControllerConfig()) -> None:
        self.robot = robot
        inertia = swing_inertia_kgm2(robot)
        leg_cfg = replace(config.leg, model_mass_kg=swing_mass_kg(robot),
                          model_inertia_kgm2=tuple(tuple(float(v) for v in row) for row in inertia))
        self.legs = [LegController(robot.leg, leg_cfg, f"leg {i}") for i in range(robot.n_legs)]

    def reset(self, t_s: float, sensors: list[LegSensors], stance_thrust_n: np.ndarray | None = None) -> None:
        """Reset every leg; ``stance_thrust_n`` ``(n_legs, 6)`` seeds each MPC's last thrust."""
        for i, leg in enumerate(self.legs):
            leg.reset(t_s, sensors[i])
            if stance_thrust_n is not None:
                leg.seed_thrust(stance_thrust_n[i])

    def update(self, t_s: float, references: list[LegReference], sensors: list[LegSensors]) -> list[LegCommand]:
        """One control cycle of every leg."""
        return [leg.update(t_s, references[i], sensors[i]) for i, leg in enumerate(self.legs)]

    @property
    def failures(self) -> list[int]:
        """Fallback cycles per leg."""
        return [leg.failures for leg in self.legs]

    @property
    def qp_steps(self) -> list[tuple[int, int]]:
        """Per leg, MPC cycles answered by the dense path and by OSQP since the last reset."""
        return [leg.qp_steps for leg in self.legs]
