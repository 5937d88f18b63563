"""The tick contract (robot/tick.py, robot/trace.py) and the messages that carry it: what it refuses.

The tick itself is exercised by every runner's tests (in process, lockstep, distributed); here
are the bad inputs of its pieces, each refused with a message that names the value.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from comms.messages import hold_host_step, host_cmd_message, host_step_from_message
from robot.config import RobotConfig
from robot.tick import LocalControl, run_tick
from robot.trace import RobotTrace, trace_difference
from tests.rigs import sine_reference, standin_controllers, standin_robot


def test_local_control_needs_a_host_or_targets() -> None:
    with pytest.raises(ValueError, match="needs a host or a targets function"):
        LocalControl(None, standin_controllers(2))


def test_a_host_needs_a_plant_with_a_body() -> None:
    class Host:
        def step(self, state):  # noqa: ANN001, ANN202 - never reached
            raise AssertionError("a host must not be ticked without a plant state")

    control = LocalControl(Host(), standin_controllers(2))
    with pytest.raises(ValueError, match=r"plant.state\(\) returned None"):
        run_tick(0, standin_robot(2), control)


def test_a_robot_trace_refuses_a_tick_without_body_or_host() -> None:
    rec = run_tick(0, standin_robot(2), LocalControl(None, standin_controllers(2), sine_reference()))
    assert rec.before is None and rec.after is None and rec.out.host is None
    with pytest.raises(ValueError, match="tick 0: a robot trace needs a plant with a body and a host"):
        RobotTrace().append(rec)


def test_host_command_round_trip_and_wrong_leg_counts() -> None:
    n = RobotConfig().n_legs
    step = hold_host_step(n)
    back = host_step_from_message(host_cmd_message(7, 0.0035, step), n)
    assert back.wheels == step.wheels and back.mode == "unknown"
    assert np.all(np.isnan(back.body_ref)) and len(back.targets) == n
    msg = "host command for 6 wheels, 6 stance weights and 6 feet; the robot has 4 legs"
    with pytest.raises(ValueError, match=msg):
        host_step_from_message(host_cmd_message(7, 0.0035, step), 4)


def test_trace_difference_counts_shared_nans_as_equal_and_refuses_other_lengths() -> None:
    a = {"t_s": np.array([0.0, 0.5e-3]), "body_ref": np.array([[math.nan], [1.0]])}
    b = {"t_s": np.array([0.0, 0.5e-3]), "body_ref": np.array([[math.nan], [1.25]])}
    assert trace_difference(a, b, ("t_s", "body_ref")) == {"t_s": 0.0, "body_ref": 0.25}
    one_unknown = {"t_s": a["t_s"], "body_ref": np.array([[0.0], [1.0]])}
    assert trace_difference(a, one_unknown, ("body_ref",)) == {"body_ref": math.inf}
    with pytest.raises(ValueError, match="traces differ in length: 2 vs 1 ticks"):
        trace_difference(a, {"t_s": np.array([0.0]), "body_ref": np.array([[0.0]])}, ("t_s",))


def test_the_pybullet_plant_refuses_a_control_period_other_than_the_worlds() -> None:
    from sim.bullet_plant import BulletPlant
    from sim.pybullet_robot import PyBulletRobot

    robot = RobotConfig()
    world = PyBulletRobot(robot)
    try:
        with pytest.raises(ValueError, match=r"control period 0.001 s differs from the world's sample_time_s 0.0005 s"):
            BulletPlant(world, robot, sample_time_s=1e-3)
    finally:
        world.close()


def test_record_builds_the_constructors_object_and_refuses_what_it_cannot() -> None:
    from legs.config import LegConfig
    from legs.interfaces import LegCommand, record

    values = (np.ones(6), "dense", True, 12.5, 0, 1, np.zeros(6), np.ones(6), np.full(6, 2.0))
    fast, slow = record(LegCommand, *values), LegCommand(*values)
    assert type(fast) is LegCommand and fast.__dict__.keys() == slow.__dict__.keys()
    assert all(a is b for a, b in zip(fast.__dict__.values(), slow.__dict__.values(), strict=True))
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.status = "solved"  # type: ignore[misc]
    assert dataclasses.replace(fast, status="solved").status == "solved"
    with pytest.raises(TypeError, match="LegCommand has 9 fields, got 8 values"):
        record(LegCommand, *values[:8])
    with pytest.raises(TypeError, match="__post_init__"):
        record(LegConfig)


def test_local_control_refuses_fewer_readings_than_legs() -> None:
    control = LocalControl(None, standin_controllers(2), sine_reference())
    with pytest.raises(ValueError, match="2 leg controllers, but 1 targets and 1 readings"):
        control.step(0, None, standin_robot(2).read()[:1])


def test_record_builder_builds_the_constructors_object_and_refuses_what_it_cannot() -> None:
    from legs.config import LegConfig
    from legs.interfaces import LegSensors
    from robot.tick import PlantState, TickRecord, WheelCommand, record_builder

    values = (0.25, np.ones(6), np.zeros(6), np.full(6, 2.0), None)
    fast, slow = record_builder(LegSensors)(*values), LegSensors(*values)
    assert type(fast) is LegSensors and list(fast.__dict__) == list(slow.__dict__)
    assert all(a is b for a, b in zip(fast.__dict__.values(), slow.__dict__.values(), strict=True))
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.t_s = 1.0  # type: ignore[misc]
    assert dataclasses.replace(fast, t_s=1.0).t_s == 1.0
    wheels = record_builder(WheelCommand)(("locked", "velocity"), (0.0, 2.5))
    assert wheels == WheelCommand(("locked", "velocity"), (0.0, 2.5))     # equal and hashable as the constructor's
    assert hash(wheels) == hash(WheelCommand(("locked", "velocity"), (0.0, 2.5)))
    state = record_builder(PlantState)(0.0, np.ones(2, bool), np.zeros(6), np.zeros(6), np.ones(2), None, "")
    assert state.legs_answering is None and state.fault == ""
    with pytest.raises(TypeError, match="missing 1 required positional argument"):
        record_builder(TickRecord)(0, 0.0, (), None, None)
    with pytest.raises(TypeError, match="__post_init__"):
        record_builder(LegConfig)


def test_control_output_stacks_the_commands_and_refuses_none() -> None:
    from legs.interfaces import LegCommand
    from robot.tick import control_output

    cmds = [LegCommand(np.full(6, float(i)), f"s{i}", i != 1, 10.0 + i, 0, 0, np.zeros(6), np.zeros(6), np.zeros(6))
            for i in range(3)]
    out = control_output(None, cmds)
    assert out.thrust_n.shape == (3, 6) and out.thrust_n.dtype == float
    assert np.array_equal(out.thrust_n[:, 0], [0, 1, 2])
    assert out.solve_us.tolist() == [10.0, 11.0, 12.0] and out.ok.tolist() == [True, False, True]
    assert out.status == ("s0", "s1", "s2") and not out.missed.any() and out.commands == tuple(cmds)
    with pytest.raises(ValueError, match="at least one leg command"):
        control_output(None, [])
