"""The conformance checker (robot/conformance.py) run over every plant and leg controller.

Each implementation passes :func:`check_leg_plant`, :func:`check_robot_plant` or
:func:`check_leg_controller`; and each check is shown to fail on a broken implementation (a
wrapper that breaks one promise), with a message naming it, the method and the value.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from legs.config import LegConfig
from legs.controller import VELOCITY_LOOPS, ControllerConfig, LegController
from legs.interfaces import LegCommand, LegReference, LegSensors
from robot.config import RobotConfig
from robot.conformance import (
    RESET_TIME_S,
    ConformanceError,
    check_leg_controller,
    check_leg_plant,
    check_robot_plant,
)
from robot.controller import RobotLegControllers
from robot.tick import PlantState, WheelCommand
from sim.leg_plant import NumpyLegPlant
from tests.rigs import standin_robot

LEG = LegConfig()
ROBOT = RobotConfig()


def numpy_leg() -> NumpyLegPlant:
    """A fresh numpy leg plant of the default leg."""
    return NumpyLegPlant(LEG)


# ------------------------------------------------------------------------------------
# every implementation conforms
def test_numpy_leg_plant_conforms() -> None:
    """NumpyLegPlant: shapes, stroke, clock, determinism and reset."""
    check_leg_plant(numpy_leg, LEG)


def test_numpy_leg_plant_conforms_off_neutral() -> None:
    """NumpyLegPlant reset to a pose off neutral, with its friction and actuator masses off."""
    from sim.leg_plant import LegPlantConfig

    pose = LEG.neutral_pose() + np.array([0.02, -0.01, 0.03, 0.02, -0.03, 0.05])
    check_leg_plant(lambda: NumpyLegPlant(LEG, LegPlantConfig(friction=False, actuator_masses=False)), LEG, pose=pose)


def test_pybullet_leg_plant_conforms() -> None:
    """PyBulletLegPlant (its world closed by the checker)."""
    from sim.pybullet_leg import PyBulletLegPlant

    check_leg_plant(lambda: PyBulletLegPlant(LEG), LEG)


@pytest.fixture
def bullet_plants() -> Iterator[Callable[[], Any]]:
    """A factory of BulletPlants over fresh PyBullet robot worlds; every world closed at the end."""
    from sim.bullet_plant import BulletPlant
    from sim.pybullet_robot import PyBulletRobot

    worlds: list[Any] = []

    def make() -> BulletPlant:
        world = PyBulletRobot(ROBOT)
        worlds.append(world)
        return BulletPlant(world, ROBOT)

    try:
        yield make
    finally:
        for world in worlds:
            world.close()


def test_bullet_plant_conforms_standing(bullet_plants: Callable[[], Any]) -> None:
    """The PyBullet robot as a BulletPlant, held by its standing thrusts, wheels locked."""
    probe = bullet_plants()
    hold = np.array(probe.start.stance_thrust_n, dtype=float)
    check_robot_plant(bullet_plants, ROBOT.leg, thrusts=hold, close=lambda p: p.world.close())


def test_bullet_plant_conforms_rolling(bullet_plants: Callable[[], Any]) -> None:
    """The BulletPlant with every wheel commanded in velocity mode and varying thrusts."""
    probe = bullet_plants()
    hold = np.array(probe.start.stance_thrust_n, dtype=float)
    wheels = WheelCommand(("velocity",) * ROBOT.n_legs, (1.0,) * ROBOT.n_legs)
    check_robot_plant(bullet_plants, ROBOT.leg, thrusts=lambda k: hold * (1.0 + 0.01 * np.sin(k)), wheels=wheels,
                      close=lambda p: p.world.close())


def test_lockstep_standin_robot_conforms() -> None:
    """LegPlantsRobot of numpy legs (the lockstep stand-in): no body, one clock for every leg."""
    check_robot_plant(lambda: standin_robot(3, LEG), LEG, thrusts=lambda k: np.full((3, 6), -17.6 + np.sin(k)))


@pytest.mark.parametrize("loop", VELOCITY_LOOPS)
def test_leg_controller_conforms(loop: str) -> None:
    """LegController with every velocity loop, closing the loop on the numpy leg."""
    check_leg_controller(lambda: LegController(LEG, ControllerConfig(velocity_loop=loop)), numpy_leg, LEG)


def test_mpc_leg_controller_conforms_on_pybullet_leg() -> None:
    """The MPC leg controller closing the loop on the PyBullet leg."""
    from sim.pybullet_leg import PyBulletLegPlant

    check_leg_controller(lambda: LegController(LEG), lambda: PyBulletLegPlant(LEG), LEG)


def test_leg_controller_conforms_with_velocity_and_stance_references() -> None:
    """Direct velocity references, then a stance wrench (the MPC's disturbance switch) mid-drive."""
    neutral = LEG.neutral_pose()

    def reference(t_s: float) -> LegReference:
        if t_s < RESET_TIME_S + 0.004:
            return LegReference(neutral, leg_velocity_mps=np.full(6, 0.01))
        return LegReference(neutral, external_wrench_n=np.array([0.0, 0.0, 50.0, 0.0, 0.0, 0.0]))

    check_leg_controller(lambda: LegController(LEG), numpy_leg, LEG, reference=reference)


@pytest.mark.parametrize("leg_index", [0, ROBOT.n_legs - 1])
def test_robot_leg_controller_conforms(leg_index: int) -> None:
    """A robot leg's controller (ROBOT_LEG_CONTROLLER, swing mass with the wheel) from RobotLegControllers."""
    check_leg_controller(lambda: RobotLegControllers(ROBOT).legs[leg_index], numpy_leg, ROBOT.leg)


# ------------------------------------------------------------------------------------
# the checker catches broken leg plants
class WrappedLegPlant:
    """A numpy leg plant whose readings pass through :meth:`edit` (override to break a promise)."""

    def __init__(self) -> None:
        self.inner = NumpyLegPlant(LEG)
        self.sample_time_s = self.inner.sample_time_s

    def edit(self, s: LegSensors) -> LegSensors:
        """The reading handed out."""
        return s

    def reset(self, t_s: float, pose: np.ndarray) -> LegSensors:
        """The inner plant's reset, edited."""
        return self.edit(self.inner.reset(t_s, pose))

    def step(self, thrust_n: np.ndarray) -> LegSensors:
        """The inner plant's step, edited."""
        return self.edit(self.inner.step(thrust_n))


class FiveActuators(WrappedLegPlant):
    def edit(self, s: LegSensors) -> LegSensors:
        return dataclasses.replace(s, lengths_m=s.lengths_m[:5])


class NoisyLengths(WrappedLegPlant):
    def __init__(self) -> None:
        super().__init__()
        self.rng = np.random.default_rng()

    def edit(self, s: LegSensors) -> LegSensors:
        return dataclasses.replace(s, lengths_m=s.lengths_m + 1e-9 * self.rng.standard_normal(6))


class ResetIgnoresTime(WrappedLegPlant):
    def reset(self, t_s: float, pose: np.ndarray) -> LegSensors:
        return self.inner.reset(0.0, pose)


class ClockTwiceAsFast(WrappedLegPlant):
    def step(self, thrust_n: np.ndarray) -> LegSensors:
        self.inner.step(thrust_n)
        self.inner.t_s += self.sample_time_s
        return self.inner.sensors()


class ResetKeepsDrift(WrappedLegPlant):
    def __init__(self) -> None:
        super().__init__()
        self.drift_m = 0.0

    def step(self, thrust_n: np.ndarray) -> LegSensors:
        self.drift_m += 1e-6
        s = self.inner.step(thrust_n)
        return dataclasses.replace(s, lengths_m=s.lengths_m + self.drift_m)


class OutOfStroke(WrappedLegPlant):
    def edit(self, s: LegSensors) -> LegSensors:
        return dataclasses.replace(s, lengths_m=s.lengths_m + 0.5)


class NanRate(WrappedLegPlant):
    def step(self, thrust_n: np.ndarray) -> LegSensors:
        s = self.inner.step(thrust_n)
        rates = s.rates_mps.copy()
        rates[2] = np.nan
        return dataclasses.replace(s, rates_mps=rates)


class NoPeriod(WrappedLegPlant):
    def __init__(self) -> None:
        super().__init__()
        self.sample_time_s = 0.0


class ListLengths(WrappedLegPlant):
    def edit(self, s: LegSensors) -> LegSensors:
        return dataclasses.replace(s, lengths_m=s.lengths_m.tolist())


class ShortTruth(WrappedLegPlant):
    def edit(self, s: LegSensors) -> LegSensors:
        return dataclasses.replace(s, true_pose=s.true_pose[:5])


class NanClock(WrappedLegPlant):
    def step(self, thrust_n: np.ndarray) -> LegSensors:
        return dataclasses.replace(self.inner.step(thrust_n), t_s=float("nan"))


class TupleReading(WrappedLegPlant):
    def edit(self, s: LegSensors) -> Any:
        return (s.t_s, s.lengths_m, s.rates_mps)


@pytest.mark.parametrize(("plant", "match"), [
    (ShortTruth, r"ShortTruth\.reset: true_pose shape is \(5,\), expected \(6,\)"),
    (NanClock, r"NanClock\.step: t_s is nan, expected a finite time \(s\)"),
    (TupleReading, r"TupleReading\.reset: return type is 'tuple', expected LegSensors"),
    (FiveActuators, r"FiveActuators\.reset: lengths_m shape is \(5,\), expected \(6,\)"),
    (NoisyLengths, r"NoisyLengths\.step: lengths_m\[0\] at step 0 is 0\.99\d*, expected 0\.99\d* \(.*deterministic"),
    (ResetIgnoresTime, r"ResetIgnoresTime\.reset: t_s after reset is 0\.0, expected the reset time 1\.25"),
    (ClockTwiceAsFast, r"ClockTwiceAsFast\.step: t_s after step 1 is 1\.251, expected 1\.2505"),
    (ResetKeepsDrift, r"ResetKeepsDrift\.reset: lengths_m\[0\] at step 1 is 0\.99\d*, expected 0\.99\d* \(after reset"),
    (OutOfStroke, r"OutOfStroke\.reset: lengths_m\[0\] is 1\.4\d*, expected within the stroke \[0\.85, 1\.25\] m"),
    (NanRate, r"NanRate\.step: rates_mps\[2\] is nan, expected finite values"),
    (NoPeriod, r"NoPeriod\.sample_time_s: sample_time_s is 0\.0, expected a finite period > 0"),
    (ListLengths, r"ListLengths\.reset: lengths_m type is 'list', expected a numpy array"),
])
def test_broken_leg_plant_is_caught(plant: Callable[[], Any], match: str) -> None:
    """Each broken promise of a leg plant raises a ConformanceError naming plant, method and value."""
    with pytest.raises(ConformanceError, match=match):
        check_leg_plant(plant, LEG)


def test_not_a_leg_plant_is_caught() -> None:
    """An object without reset/step is refused before it is driven."""
    with pytest.raises(ConformanceError, match=r"object\.__init__: type is 'object', expected a LegPlant"):
        check_leg_plant(object, LEG)


def test_plant_exception_is_reported_with_its_call() -> None:
    """An exception of the plant becomes a ConformanceError naming the method."""
    class Raises(WrappedLegPlant):
        def step(self, thrust_n: np.ndarray) -> LegSensors:
            raise RuntimeError("encoder bus down")

    with pytest.raises(ConformanceError, match=r"Raises\.step raised RuntimeError: encoder bus down"):
        check_leg_plant(Raises, LEG)


def test_checker_closes_what_it_builds() -> None:
    """Every plant built is closed, also when a check fails."""
    closed: list[int] = []

    class Closing(FiveActuators):
        def close(self) -> None:
            closed.append(1)

    with pytest.raises(ConformanceError):
        check_leg_plant(Closing, LEG)
    assert closed == [1]


# ------------------------------------------------------------------------------------
# the checker catches broken robot plants
class WrappedRobot:
    """Three numpy legs on a bench (LegPlantsRobot); override a method to break a promise."""

    def __init__(self) -> None:
        self.inner = standin_robot(3, LEG)
        self.n_legs = self.inner.n_legs
        self.sample_time_s = self.inner.sample_time_s
        self.ticks = 0

    def read(self) -> list[LegSensors]:
        """The inner robot's readings."""
        return self.inner.read()

    def state(self) -> PlantState | None:
        """No body."""
        return None

    def set_wheels(self, wheels: WheelCommand) -> None:
        """No wheels."""

    def apply(self, thrusts: np.ndarray) -> None:
        """The inner robot's apply."""
        self.inner.apply(thrusts)

    def advance(self) -> None:
        """The inner robot's advance."""
        self.inner.advance()
        self.ticks += 1


class WithBody(WrappedRobot):
    """A body standing still on all its wheels; ``contacts`` and ``loads`` as given."""

    contacts = np.ones(3, dtype=bool)

    def loads(self) -> np.ndarray:
        return np.full(3, 100.0)

    def state(self) -> PlantState:
        t = self.inner.read()[0].t_s
        return PlantState(t, self.contacts, np.zeros(6), np.zeros(6), self.loads())


class ReadsFiveActuators(WrappedRobot):
    def read(self) -> list[LegSensors]:
        return [dataclasses.replace(s, lengths_m=s.lengths_m[:5]) for s in self.inner.read()]


class ReadsTwoLegs(WrappedRobot):
    def read(self) -> list[LegSensors]:
        return self.inner.read()[:2]


class FrozenClock(WrappedRobot):
    def read(self) -> list[LegSensors]:
        return [dataclasses.replace(s, t_s=0.0) for s in self.inner.read()]


class TwoClocks(WrappedRobot):
    def read(self) -> list[LegSensors]:
        out = self.inner.read()
        out[1] = dataclasses.replace(out[1], t_s=out[1].t_s + 1e-3)
        return out


class FiveContacts(WithBody):
    contacts = np.ones(5, dtype=bool)


class IntContacts(WithBody):
    contacts = np.ones(3, dtype=int)


class NoisyLoads(WithBody):
    def loads(self) -> np.ndarray:
        return 100.0 + np.random.default_rng().standard_normal(3)


class PullingWheels(WithBody):
    def loads(self) -> np.ndarray:
        return np.array([100.0, -5.0, 100.0])


class BodyComesAndGoes(WithBody):
    def state(self) -> PlantState | None:
        return None if self.ticks == 3 else super().state()


class LateState(WithBody):
    def state(self) -> PlantState:
        return dataclasses.replace(super().state(), t_s=-1.0)


class NanBody(WithBody):
    def state(self) -> PlantState:
        return dataclasses.replace(super().state(), body_twist=np.array([0.0, 0.0, np.nan, 0.0, 0.0, 0.0]))


class ShortAnswering(WithBody):
    def state(self) -> PlantState:
        return dataclasses.replace(super().state(), legs_answering=(True, True))


class FaultCode(WithBody):
    def state(self) -> PlantState:
        return dataclasses.replace(super().state(), fault=None)


class DictState(WithBody):
    def state(self) -> Any:
        return {"t_s": 0.0}


class NoLegs(WrappedRobot):
    def __init__(self) -> None:
        super().__init__()
        self.n_legs = 0


class NoAdvance:
    n_legs = 3
    sample_time_s = 5e-4

    def read(self) -> list[LegSensors]:
        return []


def test_wrapped_robot_with_body_conforms() -> None:
    """The base of the broken robots below passes: the failures are theirs alone."""
    check_robot_plant(WithBody, LEG)
    check_robot_plant(WrappedRobot, LEG)


@pytest.mark.parametrize(("plant", "match"), [
    (LateState, r"LateState\.state: t_s is -1\.0, expected the readings' t_s 0\.0"),
    (NanBody, r"NanBody\.state: body_twist\[2\] is nan, expected finite values"),
    (ShortAnswering, r"ShortAnswering\.state: legs_answering is \(True, True\), expected None or a tuple of 3"),
    (FaultCode, r"FaultCode\.state: fault is None, expected a str"),
    (DictState, r"DictState\.state: return type is 'dict', expected PlantState or None"),
    (NoLegs, r"NoLegs\.n_legs: n_legs is 0, expected an int >= 1"),
    (NoAdvance, r"NoAdvance\.__init__: type is 'NoAdvance', expected a RobotPlant"),
    (ReadsFiveActuators, r"ReadsFiveActuators\.read: leg 0 lengths_m shape is \(5,\), expected \(6,\)"),
    (ReadsTwoLegs, r"ReadsTwoLegs\.read: number of readings is 2, expected n_legs = 3"),
    (FrozenClock, r"FrozenClock\.advance: t_s after step 1 is 0\.0, expected 0\.0005"),
    (TwoClocks, r"TwoClocks\.read: leg 1 t_s is 0\.001, expected leg 0's t_s 0\.0"),
    (FiveContacts, r"FiveContacts\.state: contacts shape is \(5,\), expected \(3,\)"),
    (IntContacts, r"IntContacts\.state: contacts dtype is 'int64', expected bool"),
    (NoisyLoads, r"NoisyLoads\.advance: wheel_loads_n\[0\] at step 0 is \d+\.\d*, expected \d+\.\d* \(.*deterministic"),
    (PullingWheels, r"PullingWheels\.state: wheel_loads_n\[1\] is -5\.0, expected a normal force >= 0 \(N\)"),
    (BodyComesAndGoes, r"BodyComesAndGoes\.state: state\(\) at step 3 is None, expected always None or always"),
])
def test_broken_robot_plant_is_caught(plant: Callable[[], Any], match: str) -> None:
    """Each broken promise of a robot plant raises a ConformanceError naming plant, method and value."""
    with pytest.raises(ConformanceError, match=match):
        check_robot_plant(plant, LEG)


# ------------------------------------------------------------------------------------
# the checker catches broken leg controllers
class WrappedController:
    """The MPC leg controller whose commands pass through :meth:`edit` (override to break a promise)."""

    name = "wrapped"

    def __init__(self) -> None:
        self.inner = LegController(LEG)

    def edit(self, cmd: LegCommand) -> LegCommand:
        """The command handed out."""
        return cmd

    def reset(self, t_s: float, sensors: LegSensors) -> None:
        """The inner controller's reset."""
        self.inner.reset(t_s, sensors)

    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> LegCommand:
        """The inner controller's command, edited."""
        return self.edit(self.inner.update(t_s, reference, sensors))


class NanThrust(WrappedController):
    def edit(self, cmd: LegCommand) -> LegCommand:
        thrust = cmd.thrust_n.copy()
        thrust[4] = np.nan
        return dataclasses.replace(cmd, thrust_n=thrust)


class OverLimit(WrappedController):
    def edit(self, cmd: LegCommand) -> LegCommand:
        return dataclasses.replace(cmd, thrust_n=np.full(6, 1.5 * LEG.thrust_limit_n))


class NumpyOk(WrappedController):
    def edit(self, cmd: LegCommand) -> LegCommand:
        return dataclasses.replace(cmd, ok=np.bool_(cmd.ok))


class CodeStatus(WrappedController):
    def edit(self, cmd: LegCommand) -> LegCommand:
        return dataclasses.replace(cmd, status=0)


class NoisyThrust(WrappedController):
    def edit(self, cmd: LegCommand) -> LegCommand:
        return dataclasses.replace(cmd, thrust_n=cmd.thrust_n + 1e-6 * np.random.default_rng().standard_normal(6))


class ResetRemembers(WrappedController):
    def __init__(self) -> None:
        super().__init__()
        self.cycles = 0

    def edit(self, cmd: LegCommand) -> LegCommand:
        self.cycles += 1
        return dataclasses.replace(cmd, thrust_n=cmd.thrust_n + 0.01 * self.cycles)


class ShortReference(WrappedController):
    def edit(self, cmd: LegCommand) -> LegCommand:
        return dataclasses.replace(cmd, length_ref_m=cmd.length_ref_m[:3])


class Refuses(WrappedController):
    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> LegCommand:
        raise RuntimeError("QP workspace lost")


class NoCommand(WrappedController):
    def edit(self, cmd: LegCommand) -> Any:
        return cmd.thrust_n


class NegativeTime(WrappedController):
    def edit(self, cmd: LegCommand) -> LegCommand:
        return dataclasses.replace(cmd, solve_time_us=-1.0)


class FloatIterations(WrappedController):
    def edit(self, cmd: LegCommand) -> LegCommand:
        return dataclasses.replace(cmd, qp_iterations=2.0)


class Nameless(WrappedController):
    name = None


class NoUpdate:
    name = "no update"

    def reset(self, t_s: float, sensors: LegSensors) -> None:
        """Nothing to reset."""


def test_wrapped_controller_conforms() -> None:
    """The base of the broken controllers below passes: the failures are theirs alone."""
    check_leg_controller(WrappedController, numpy_leg, LEG)


@pytest.mark.parametrize(("controller", "match"), [
    (NoCommand, r"NoCommand\.update: return type is 'ndarray', expected LegCommand"),
    (NegativeTime, r"NegativeTime\.update: solve_time_us is -1\.0, expected a finite time >= 0 \(us\)"),
    (FloatIterations, r"FloatIterations\.update: qp_iterations is 2\.0, expected an int >= 0"),
    (Nameless, r"Nameless\.name: name is None, expected a str"),
    (NoUpdate, r"NoUpdate\.__init__: type is 'NoUpdate', expected a LegControllerProtocol"),
    (NanThrust, r"NanThrust\.update: thrust_n\[4\] at step 0 is nan, expected finite values"),
    (OverLimit, r"OverLimit\.update: thrust_n\[0\] at step 0 is 1050\.0, expected within the thrust limit \+-700\.0 N"),
    (NumpyOk, r"NumpyOk\.update: ok type is 'numpy\.bool_?', expected bool"),
    (CodeStatus, r"CodeStatus\.update: status type is 'int', expected str"),
    (NoisyThrust, r"NoisyThrust\.update: thrust_n\[0\] at step 0 is -?\d+\.\d*, expected -?\d+\.\d* \(.*deterministic"),
    (ResetRemembers, r"ResetRemembers\.reset: thrust_n\[0\] at step 0 is -?\d+\.\d*, expected -?\d+\.\d* \(after"),
    (ShortReference, r"ShortReference\.update: length_ref_m shape is \(3,\), expected \(6,\)"),
    (Refuses, r"Refuses\.update raised RuntimeError: QP workspace lost"),
])
def test_broken_leg_controller_is_caught(controller: Callable[[], Any], match: str) -> None:
    """Each broken promise of a leg controller raises a ConformanceError naming it, the method and the value."""
    with pytest.raises(ConformanceError, match=match):
        check_leg_controller(controller, numpy_leg, LEG, name=controller.__name__)


def test_controller_default_name_is_class_and_loop() -> None:
    """Without a name, messages call a controller by its class and its ``name``."""
    with pytest.raises(ConformanceError, match=r"^NanThrust\(wrapped\)\.update: thrust_n"):
        check_leg_controller(NanThrust, numpy_leg, LEG)
