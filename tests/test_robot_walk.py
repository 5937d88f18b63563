"""The robot starts a tripod walk in PyBullet with every leg under its own MPC (no payload).

A short run (the first swing and the load transfers on both sides of it): forward progress
along the plan, the body level, every QP solved, no actuator at its limit. Walking scenarios
and their targets are issue 4's, not yet met in full (docs/robot.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from gait.config import GaitConfig
from gait.patterns import speed_for_stride
from legs.mpc import QP_PATH_DENSE, QP_PATH_OSQP
from robot.config import RobotConfig
from sim.robot_run import RobotRun


@pytest.mark.slow
def test_tripod_walk_starts_cleanly() -> None:
    from sim.pybullet_robot import PyBulletRobot

    robot = RobotConfig(payload_kg=0.0)
    world = PyBulletRobot(robot)
    try:
        run = RobotRun(robot, world)
        run.reset(world.standing_body_pose(), world.standing_foot_poses())
        run.run(0.2)
        speed = speed_for_stride(0.32, 3.0, 0.5)   # the paper's arch: 0.32 m per 6 s tripod cycle
        run.host.start_walking(run.t_s, GaitConfig(), np.array([speed, 0.0, 0.0]))
        run.run(1.3)
        a = run.trace.arrays()
        assert np.all(a["ok"])                                    # every QP solved
        # every leg cycle went to the dense path or to OSQP, counted alike by the trace and the controllers
        dense, solved = (sum(c[j] for c in run.legs.qp_steps) for j in (0, 1))
        assert np.sum(a["qp_path"] == QP_PATH_DENSE) == dense and np.sum(a["qp_path"] == QP_PATH_OSQP) == solved
        assert dense + solved == a["ok"].size and dense > 0
        assert np.max(np.abs(a["thrust_n"])) < robot.leg.thrust_limit_n
        pose, plan = a["body_pose"][-1], run.host.walk_body_pose()
        assert pose[0] > 0.005                                    # it advances (the twist ramps up over 3 s)
        assert abs(pose[0] - plan[0]) < 1e-3 and abs(pose[1]) < 1e-3
        assert np.degrees(np.max(np.abs(a["body_pose"][:, 3:5]))) < 0.1
        # the first tripod has lifted off: some feet out of contact at the end
        assert not np.all(a["contact"][-1])
    finally:
        world.close()
