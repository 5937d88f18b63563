"""Statics of the robot on a tripod: what the actuators must carry (docs/robot.md).

Legs 1, 3, 5 in stance (one tripod), feet straight under their hips or displaced by +-8 cm
along x: with the paper's arch the body advances 0.32 m per 6 s cycle, so a stance foot moves
0.16 m relative to its hip over its 3 s stance, +-0.08 m about the hip. The figures follow
from the least-norm ground forces of robot/statics.py and the leg Jacobian alone.
"""

from __future__ import annotations

import numpy as np
import pytest

from legs.kinematics import Kinematics
from robot.config import RobotConfig
from robot.frames import foot_world_from_leg
from robot.statics import foot_wrench_in_leg_n, ground_reactions_n

TRIPOD = np.array([False, True, False, True, False, True])


def tripod_figures(payload_kg: float, dx_m: float, robot: RobotConfig | None = None) -> tuple[np.ndarray, float]:
    """Vertical ground forces on legs 1, 3, 5 (N) and the largest actuator thrust (N)."""
    robot = robot or RobotConfig(payload_kg=payload_kg)
    kin = Kinematics(robot.leg)
    body = np.array([0.0, 0.0, robot.standing_height_m(), 0.0, 0.0, 0.0])
    feet = np.tile(robot.leg.neutral_pose(), (robot.n_legs, 1))
    feet[TRIPOD, 0] += dx_m
    world = np.array([foot_world_from_leg(robot, i, body, feet[i]) for i in range(robot.n_legs)])
    ground = ground_reactions_n(robot, body, world, TRIPOD)
    worst = 0.0
    for i in np.flatnonzero(TRIPOD):
        wrench = foot_wrench_in_leg_n(robot, int(i), body, world, ground[i])
        jac = kin.jacobian(kin.inverse(feet[i]))
        worst = max(worst, float(np.max(np.abs(np.linalg.solve(jac, -wrench)))))
    # the stance wheels carry the whole weight
    assert ground[:, 2].sum() == pytest.approx(robot.weight_n(), rel=1e-9)
    return ground[TRIPOD, 2], worst


def test_lone_leg_of_a_tripod_side_carries_most() -> None:
    loads, _ = tripod_figures(400.0, 0.0)
    weight = RobotConfig(payload_kg=400.0).weight_n()
    # leg 1 (middle-left, y = 0.70 m) alone against legs 3 and 5 (y = -0.55 m): 0.55 / 1.25 = 44 %
    assert loads[0] / weight == pytest.approx(0.55 / 1.25, rel=1e-6)


def test_empty_tripod_stays_within_the_thrust_limit_and_400_kg_does_not() -> None:
    limit = RobotConfig().leg.thrust_limit_n
    for dx in (0.0, -0.08, 0.08):
        assert tripod_figures(0.0, dx)[1] < limit
    assert tripod_figures(400.0, 0.0)[1] < limit          # feet under the hips: 611 N
    assert tripod_figures(400.0, -0.08)[1] > limit        # at the stride's ends: 1058-1136 N
    assert tripod_figures(400.0, 0.08)[1] > limit


def test_a_lighter_body_on_wider_hips_still_needs_more_than_700_n() -> None:
    """docs/walking.md: a 100 kg body with the middle hips at +-0.95 m (corners at +-0.45 m)."""
    hips = ((0.8, 0.45, -0.1), (0.0, 0.95, -0.1), (-0.8, 0.45, -0.1), (-0.8, -0.45, -0.1), (0.0, -0.95, -0.1),
            (0.8, -0.45, -0.1))
    robot = RobotConfig(payload_kg=400.0, body_mass_kg=100.0, hip_positions_m=hips)
    # the lone middle leg (y = 0.95 m) against the corners (y = -0.45 m), the centre of mass on
    # the x axis (payload and hips symmetric about it): the lever rule gives it 0.45 / 1.40 of
    # the weight, whatever the masses; the +-8 cm stride shifts load only between legs 3 and 5
    for dx in (0.0, -0.08, 0.08):
        loads, _ = tripod_figures(400.0, dx, robot)
        assert loads[0] / robot.weight_n() == pytest.approx(0.45 / 1.40, rel=1e-6)
    worst = max(tripod_figures(400.0, dx, robot)[1] for dx in (-0.08, 0.08))
    assert worst > robot.leg.thrust_limit_n               # docs/walking.md quotes this figure, 825 N
