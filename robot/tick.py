"""The robot's control cycle, written once: the plant contract, the records that cross a tick, one tick.

One tick k of the robot (0.5 ms)::

    sensors = plant.read()            every leg's encoders, stamped with the plant's clock
    before  = plant.state()           contacts, body pose and twist, wheel loads (None: no body)
    out     = control.step(k, before, sensors)
                 host:  host_step(host, before)              -> HostStep (targets, wheels, mode)
                 legs:  leg_step(controller_i, target_i, s_i) -> LegCommand (thrusts)
    plant.set_wheels(out.host.wheels)  (robots with a host)
    plant.apply(out.thrust_n)
    plant.advance()
    after   = plant.state()            (the true state where the plant has sensor models)
    -> TickRecord(k, sensors, before, out, after)

:func:`run_tick` is that sequence, the only place it is written. Who computes ``out`` is the
:class:`Control` given to it: :class:`LocalControl` runs the host and the six leg controllers
in this process (``sim.robot_run.RobotRun``); the plant node of ``comms`` sends ``before`` and
the sensors over Zenoh and waits for the answers of a host node and the leg nodes, which call
:func:`host_step` and :func:`leg_step` themselves. The arithmetic is the same function in every
case, so a distributed run steps through the in-process run's states bit for bit.

Arrays follow docs/conventions.md: poses and twists ``(6,)`` [x, y, z, roll, pitch, yaw], per-leg
arrays ``(n_legs, ...)`` with the leg index first.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from operator import attrgetter
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

from legs.interfaces import LegCommand, LegReference, LegSensors

R = TypeVar("R")


def record_builder(cls: type[R]) -> Callable[..., R]:
    """A function ``build(*values) -> cls(*values)`` for a plain frozen dataclass, built for the hot loop.

    The object is the constructor's (every field given positionally, in order; the same
    ``__dict__``, equal, hashable and frozen as one built by ``cls(...)``), without the frozen
    dataclass's per-field ``object.__setattr__`` and the generic per-call work of
    :func:`legs.interfaces.record` (zip and length check): one dictionary store per field. Like the
    dataclass's own ``__init__``, its source is generated from the fields (``exec``).

    Raises:
        TypeError: ``cls`` is not a dataclass, or has a ``__post_init__`` or ``__slots__``.
    """
    if hasattr(cls, "__post_init__") or hasattr(cls, "__slots__"):
        raise TypeError(f"record_builder() builds plain frozen dataclasses only; {cls.__name__} has a "
                        "__post_init__ or __slots__")
    names = tuple(f.name for f in fields(cls))  # type: ignore[arg-type]
    args = ", ".join(f"v{i}" for i in range(len(names)))
    stores = "".join(f"    d[{name!r}] = v{i}\n" for i, name in enumerate(names))
    src = f"def build({args}):\n    o = new(cls)\n    d = o.__dict__\n{stores}    return o\n"
    scope: dict[str, Any] = {"new": object.__new__, "cls": cls}
    exec(src, scope)  # noqa: S102 - generated from the dataclass's own field names, as dataclasses does
    build = scope["build"]
    build.__name__ = build.__qualname__ = f"build_{cls.__name__}"
    build.__doc__ = f"``{cls.__name__}({', '.join(names)})``, built without the frozen dataclass's setattr."
    return build


# ------------------------------------------------------------------------------------
# records
@dataclass(frozen=True)
class PlantState:
    """What the plant measures of the whole robot at one instant (what the host reads).

    Attributes:
        t_s: plant time (s).
        contacts: per leg, the wheel touches the ground ``(n_legs,)`` bool.
        body_pose: body pose ``(6,)`` in the world (stands for the IMU attitude and odometry).
        body_twist: body twist ``(6,)`` in the world (m/s, rad/s).
        wheel_loads_n: per leg, the wheel's ground normal force ``(n_legs,)`` (N; load cells).
        legs_answering: per leg, its command for the previous tick came in time (lockstep runs;
            None in process, where every leg always answers).
        fault: the plant's own fault (a leg missing ticks in a row); empty when none.
    """

    t_s: float
    contacts: np.ndarray
    body_pose: np.ndarray
    body_twist: np.ndarray
    wheel_loads_n: np.ndarray
    legs_answering: tuple[bool, ...] | None = None
    fault: str = ""


@dataclass(frozen=True)
class WheelCommand:
    """Every wheel's command for one tick.

    Attributes:
        modes: per wheel ``locked`` or ``velocity``.
        speeds_radps: per wheel, speed relative to its platform (rad/s; 0 when locked).
    """

    modes: tuple[str, ...]
    speeds_radps: tuple[float, ...]


@dataclass(frozen=True)
class HostStep:
    """What the host decides for one tick (what it sends to the legs and the plant).

    Attributes:
        targets: every leg's reference, index = leg.
        wheels: the wheel commands.
        mode: the robot mode (``standing``, ``walking``, ``wheel``, ``safe_stop``).
        body_ref: the body pose reference ``(6,)`` of the tick (world).
        stance_w: per leg, its stance weight in [0, 1] ``(n_legs,)`` (1: carrying, 0: swinging).
    """

    targets: tuple[LegReference, ...]
    wheels: WheelCommand
    mode: str
    body_ref: np.ndarray
    stance_w: np.ndarray


@dataclass(frozen=True)
class ControlOutput:
    """What a :class:`Control` answers for one tick.

    Attributes:
        host: the host's decisions (None: no host, legs on a bench).
        thrust_n: thrusts to apply ``(n_legs, n_actuators)`` (N).
        solve_us: wall time of every leg's control step ``(n_legs,)`` (us; NaN when not known).
        ok: per leg, its control step needed no fallback ``(n_legs,)`` bool.
        status: per leg, its velocity loop's status text.
        missed: per leg, its command did not come and the last thrust was held ``(n_legs,)`` bool.
        commands: the legs' full commands where they were computed in this process (None over a
            transport, which carries the fields above only).
    """

    host: HostStep | None
    thrust_n: np.ndarray
    solve_us: np.ndarray
    ok: np.ndarray
    status: tuple[str, ...]
    missed: np.ndarray
    commands: tuple[LegCommand, ...] | None = None


@dataclass(frozen=True)
class TickRecord:
    """One tick, as it happened.

    Attributes:
        tick: tick number, from 0.
        t_s: plant time of the tick (s).
        sensors: every leg's reading (ground truth included where the plant knows it).
        before: the plant state the host read (None: no body).
        out: what the control answered.
        after: the plant's true state after the advance (:func:`true_state`; None: no body).
    """

    tick: int
    t_s: float
    sensors: tuple[LegSensors, ...]
    before: PlantState | None
    out: ControlOutput
    after: PlantState | None


_wheel_command = record_builder(WheelCommand)
_host_step = record_builder(HostStep)
_control_output = record_builder(ControlOutput)
_tick_record = record_builder(TickRecord)
_command_fields = attrgetter("thrust_n", "solve_time_us", "ok", "status")
"""The fields of a :class:`legs.interfaces.LegCommand` that :func:`control_output` gathers."""


# ------------------------------------------------------------------------------------
# contracts
@runtime_checkable
class RobotPlant(Protocol):
    """A robot stepped one control period at a time: numpy legs, PyBullet, hardware.

    A plant with a body answers :meth:`state` and takes wheel commands; legs on a bench answer
    None and are never sent wheel commands.
    """

    n_legs: int
    """Number of legs."""
    sample_time_s: float
    """Time one :meth:`advance` moves the plant on (s): the robot's control period."""

    def read(self) -> list[LegSensors]:
        """Every leg's encoder reading now, index = leg, stamped with the plant's clock."""
        ...

    def state(self) -> PlantState | None:
        """The body's state now (None: a plant without a body)."""
        ...

    def set_wheels(self, wheels: WheelCommand) -> None:
        """Command every wheel for the next :meth:`advance`."""
        ...

    def apply(self, thrusts: np.ndarray) -> None:
        """Set every leg's thrusts ``(n_legs, n_actuators)`` (N) for the next :meth:`advance`."""
        ...

    def advance(self) -> None:
        """Move on by one control period with the applied thrusts."""
        ...


class HostLike(Protocol):
    """What :func:`host_step` needs of a host (:class:`robot.host.HostController` fits)."""

    mode: Any
    """The robot mode: an enum whose ``value`` is its name (``robot.host.RobotMode``)."""

    def tick(self, t_s: float, contacts: np.ndarray | None = None, body_pose: np.ndarray | None = None,
             wheel_loads_n: np.ndarray | None = None):  # noqa: ANN201 - a robot.host.HostOutput
        """One host cycle at host time ``t_s``."""
        ...

    def body_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Body pose reference and its rate at ``t_s``."""
        ...

    def stance_mask(self, t_s: float) -> np.ndarray:
        """Per-leg stance weights at ``t_s``."""
        ...


class LegControllerLike(Protocol):
    """What :func:`leg_step` needs of a leg controller (:class:`legs.controller.LegController` fits)."""

    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> LegCommand:
        """One control cycle at plant time ``t_s``."""
        ...


class Control(Protocol):
    """Whoever answers a tick: the host and the legs in process, or nodes over a transport."""

    def step(self, tick: int, state: PlantState | None, sensors: Sequence[LegSensors]) -> ControlOutput:
        """The host's decisions and every leg's thrusts for tick ``tick``."""
        ...


# ------------------------------------------------------------------------------------
# the stages and the tick
def host_step(host: HostLike, state: PlantState, t_host_s: float | None = None) -> HostStep:
    """The host's cycle on a plant state (what a host node runs per tick).

    Args:
        host: the host.
        state: what the plant measured.
        t_host_s: the host's clock (default the plant's: a supervisor pauses it while stopped).
    """
    t = state.t_s if t_host_s is None else t_host_s
    out = host.tick(t, state.contacts, state.body_pose, state.wheel_loads_n)
    return _host_step(tuple(out.references),
                      _wheel_command(tuple(out.wheel_modes), tuple([float(v) for v in out.wheel_speeds_radps])),
                      str(host.mode.value), host.body_reference(t)[0], np.asarray(host.stance_mask(t), dtype=float))


def leg_step(controller: LegControllerLike, target: LegReference, sensors: LegSensors) -> LegCommand:
    """One leg's control cycle on its reading and target (what a leg node runs per tick)."""
    return controller.update(sensors.t_s, target, sensors)


def control_output(host: HostStep | None, commands: Sequence[LegCommand]) -> ControlOutput:
    """The :class:`ControlOutput` of a host step and every leg's command (none missed)."""
    if not commands:
        raise ValueError("control_output needs at least one leg command, got none")
    thrust, solve_us, ok, status = zip(*map(_command_fields, commands), strict=True)    # per field, leg by leg
    return _control_output(host, np.array(thrust, dtype=float), np.array(solve_us, dtype=float),
                           np.array(ok, dtype=bool), status, np.zeros(len(commands), dtype=bool), tuple(commands))


class HostStage(Protocol):
    """A host that answers a plant state (:class:`robot.supervisor.HostSupervisor` fits)."""

    def step(self, state: PlantState) -> HostStep:
        """The host's decisions for the tick of ``state``."""
        ...


class LocalControl:
    """The host and every leg controller in this process (:class:`Control`).

    Args:
        host: the host stage (a :class:`robot.supervisor.HostSupervisor`), or None for legs without
            a host: then ``targets(t_s, leg) -> LegReference`` gives the references.
        controllers: one leg controller per leg, index = leg.
        targets: the references without a host.

    Raises:
        ValueError: neither a host nor targets.
    """

    def __init__(self, host: HostStage | None, controllers: Sequence[LegControllerLike],
                 targets: Callable[[float, int], LegReference] | None = None) -> None:
        if host is None and targets is None:
            raise ValueError("LocalControl needs a host or a targets function")
        self.host = host
        self.controllers = list(controllers)
        self.targets = targets

    def step(self, tick: int, state: PlantState | None, sensors: Sequence[LegSensors]) -> ControlOutput:
        """Run the host, then every leg on its target."""
        hs: HostStep | None = None
        if self.host is not None:
            if state is None:
                raise ValueError("a host needs a plant with a body (plant.state() returned None)")
            hs = self.host.step(state)
            targets: Sequence[LegReference] = hs.targets
        elif self.targets is not None:
            targets = [self.targets(s.t_s, i) for i, s in enumerate(sensors)]
        n = len(self.controllers)
        if len(targets) < n or len(sensors) < n:
            raise ValueError(f"{n} leg controllers, but {len(targets)} targets and {len(sensors)} readings")
        # leg by leg as far as the controllers go (extra targets or readings: unused)
        return control_output(hs, list(map(leg_step, self.controllers, targets, sensors)))


def run_tick(tick: int, plant: RobotPlant, control: Control) -> TickRecord:
    """One control period of the robot: read, decide, apply, advance (see the module docstring)."""
    sensors = tuple(plant.read())
    before = plant.state()
    out = control.step(tick, before, sensors)
    if out.host is not None:
        plant.set_wheels(out.host.wheels)
    plant.apply(out.thrust_n)
    plant.advance()
    return _tick_record(tick, float(sensors[0].t_s), sensors, before, out, true_state(plant))


def true_state(plant: RobotPlant) -> PlantState | None:
    """The plant's true state (what a trace records).

    ``plant.true_state()`` where the plant measures through sensor models
    (:class:`robot.sensing.SensingPlant`), else ``plant.state()``.
    """
    truth = getattr(plant, "true_state", None)
    return plant.state() if truth is None else truth()
