"""Conformance checks of plants and leg controllers, in the spirit of Gymnasium's ``check_env``.

Every implementation of a contract of :mod:`legs.interfaces` or :mod:`robot.tick` is run through
the same short, deterministic drive and held to what the contract promises:

* :func:`check_leg_plant`: a :class:`legs.interfaces.LegPlant` (numpy leg, PyBullet leg, hardware);
* :func:`check_robot_plant`: a :class:`robot.tick.RobotPlant` (the PyBullet robot, legs on a bench);
* :func:`check_leg_controller`: a :class:`legs.interfaces.LegControllerProtocol` (MPC, PI, ...).

What is checked: shapes (``(n_actuators,)`` readings, ``(n_legs, ...)`` arrays, the fields of
:class:`robot.tick.PlantState` and :class:`legs.interfaces.LegCommand`), units and sanity
(``sample_time_s`` finite and > 0, readings finite, actuator lengths within the stroke of the
:class:`legs.config.LegConfig`, ``t_s`` advancing by one ``sample_time_s`` per step), determinism
(two fresh instances driven by the same inputs answer identically, ``np.array_equal`` with NaN matching NaN), reset
semantics (after a reset the same inputs give what a fresh instance gives, and ``t_s`` is the
reset time) and finite outputs (thrusts finite and within ``thrust_limit_n``, ``status`` a str,
``ok`` a bool).

The checker builds what it checks through the factories it is given, so it knows no
implementation (nothing here imports ``sim`` or ``comms``). Each check drives a few tens of
control periods. Every failure raises :class:`ConformanceError`, whose message names the
implementation, the method, the value found and what was expected. Instances with a
``close()`` method (PyBullet worlds), or the ``close`` function given, are closed before
the check returns.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

import numpy as np

from legs.config import LegConfig
from legs.interfaces import LegCommand, LegControllerProtocol, LegPlant, LegReference, LegSensors
from robot.tick import PlantState, RobotPlant, WheelCommand

T = TypeVar("T")

DEFAULT_STEPS = 20
"""Control periods each drive runs (10 ms at 0.5 ms)."""
RESET_TIME_S = 1.25
"""Plant time the checks reset to (s): not 0, so a reset that ignores ``t_s`` is caught."""
THRUST_FRACTION = 0.1
"""Amplitude of the default test thrusts, as a fraction of ``thrust_limit_n``."""


class ConformanceError(AssertionError):
    """An implementation breaks its contract; the message names it, the method, the value and the expectation."""


# ------------------------------------------------------------------------------------
# helpers
def _fail(name: str, method: str, what: str, value: Any, expected: str) -> ConformanceError:
    return ConformanceError(f"{name}.{method}: {what} is {value!r}, expected {expected}")


@contextlib.contextmanager
def _calling(name: str, method: str) -> Iterator[None]:
    """Turn an exception of the implementation into a :class:`ConformanceError` naming the call."""
    try:
        yield
    except ConformanceError:
        raise
    except Exception as exc:  # noqa: BLE001 - any exception of the implementation is a finding
        raise ConformanceError(f"{name}.{method} raised {type(exc).__name__}: {exc}") from exc


def _close(obj: object, close: Callable[[Any], None] | None = None) -> None:
    if close is not None:
        close(obj)
        return
    method = getattr(obj, "close", None)
    if callable(method):
        method()


@contextlib.contextmanager
def _made(make: Callable[[], T], name: str, close: Callable[[Any], None] | None = None) -> Iterator[T]:
    """A fresh instance from ``make``, closed on exit (by ``close``, else its own ``close()``)."""
    with _calling(name, "__init__"):
        obj = make()
    try:
        yield obj
    finally:
        _close(obj, close)


def _name(obj: object, name: str | None) -> str:
    return name if name is not None else type(obj).__name__


def _array(name: str, method: str, what: str, value: Any, shape: tuple[int, ...], finite: bool = True,
           when: str = "") -> np.ndarray:
    """``value``, a numpy array of ``shape`` (finite when asked); else a :class:`ConformanceError`.

    ``when`` ends the quantity's name in the message (`` at step 3``).
    """
    if not isinstance(value, np.ndarray):
        raise _fail(name, method, f"{what} type{when}", _type_name(value), "a numpy array")
    if value.shape != shape:
        raise _fail(name, method, f"{what} shape{when}", value.shape, str(shape))
    if finite and not np.all(np.isfinite(value)):
        i = np.unravel_index(int(np.argmin(np.isfinite(value))), shape)
        raise _fail(name, method, f"{what}{_index(i)}{when}", float(value[i]), "finite values")
    return value


def _index(i: tuple[Any, ...]) -> str:
    return "[" + ", ".join(str(int(v)) for v in i) + "]"


def _type_name(value: Any) -> str:
    t = type(value)
    return t.__qualname__ if t.__module__ == "builtins" else f"{t.__module__}.{t.__qualname__}"


def _finite_time(name: str, method: str, t_s: Any) -> float:
    if isinstance(t_s, bool) or not isinstance(t_s, (int, float, np.floating)):
        raise _fail(name, method, "t_s type", type(t_s).__name__, "a float (s)")
    if not math.isfinite(float(t_s)):
        raise _fail(name, method, "t_s", t_s, "a finite time (s)")
    return float(t_s)


def _sample_time(name: str, obj: object) -> float:
    dt = getattr(obj, "sample_time_s", None)
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)):
        raise _fail(name, "sample_time_s", "sample_time_s", dt, "a float (s)")
    if not (math.isfinite(float(dt)) and dt > 0):
        raise _fail(name, "sample_time_s", "sample_time_s", dt, "a finite period > 0 (s)")
    return float(dt)


def _check_advance(name: str, method: str, t_prev: float, t_now: float, t0: float, k: int, dt: float) -> None:
    """``t_now`` is one period after ``t_prev``: ``t_prev + dt`` or ``t0 + k dt``, to the last bit."""
    if t_now != t_prev + dt and t_now != t0 + k * dt:
        raise _fail(name, method, f"t_s after step {k}", t_now,
                    f"{t_prev + dt!r} (the previous {t_prev!r} + sample_time_s {dt!r})")


def _check_reading(name: str, method: str, s: Any, leg: LegConfig, where: str = "") -> LegSensors:
    """One leg's reading: type, shapes, finite, lengths in the stroke, ground truth ``(6,)`` when given."""
    n = leg.n_actuators
    if not isinstance(s, LegSensors):
        raise _fail(name, method, f"{where}return type", type(s).__name__, "LegSensors")
    _finite_time(name, method, s.t_s)
    lengths = _array(name, method, f"{where}lengths_m", s.lengths_m, (n,))
    _array(name, method, f"{where}rates_mps", s.rates_mps, (n,))
    for field in ("true_pose", "true_twist"):
        value = getattr(s, field)
        if value is not None:
            _array(name, method, f"{where}{field}", value, (6,))
    lo, hi = leg.length_min_m, leg.length_max_m
    out = (lengths < lo) | (lengths > hi)
    if np.any(out):
        i = int(np.argmax(out))
        raise _fail(name, method, f"{where}lengths_m[{i}]", float(lengths[i]),
                    f"within the stroke [{lo}, {hi}] m of the LegConfig")
    return s


def _reading_arrays(s: LegSensors) -> list[Any]:
    return [s.t_s, s.lengths_m, s.rates_mps, s.true_pose, s.true_twist]


def _same(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, (str, bool, tuple)) and not isinstance(a, np.ndarray):
        return bool(a == b)
    a, b = np.asarray(a), np.asarray(b)
    nan_ok = a.dtype.kind == "f" and b.dtype.kind == "f"  # a held cycle's NaN estimates agree
    return bool(np.array_equal(a, b, equal_nan=nan_ok))


def _compare(name: str, method: str, fields: Sequence[str], first: Sequence[Sequence[Any]],
             second: Sequence[Sequence[Any]], why: str) -> None:
    """Every step's values of ``first`` equal ``second``'s (``why``: which two runs)."""
    for k, (a_row, b_row) in enumerate(zip(first, second, strict=True)):
        for field, a, b in zip(fields, a_row, b_row, strict=True):
            if _same(a, b):
                continue
            what, found, expected = f"{field} at step {k}", b, a
            if isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape:
                i = np.unravel_index(int(np.argmax(~((a == b) | (np.isnan(a) & np.isnan(b))))), a.shape)
                what, found, expected = f"{field}{_index(i)} at step {k}", b[i].item(), a[i].item()
            raise ConformanceError(f"{name}.{method}: {what} is {found!r}, expected {expected!r} ({why})")


def _default_thrusts(leg: LegConfig) -> Callable[[int], np.ndarray]:
    n = leg.n_actuators
    amp = THRUST_FRACTION * leg.thrust_limit_n

    def thrust(k: int) -> np.ndarray:
        return amp * np.sin(0.7 * k + np.arange(n))
    return thrust


# ------------------------------------------------------------------------------------
# leg plants
def _drive_leg_plant(plant: LegPlant, name: str, leg: LegConfig, pose: np.ndarray, t0: float,
                     thrusts: Callable[[int], np.ndarray], steps: int) -> list[list[Any]]:
    with _calling(name, "reset"):
        s = plant.reset(t0, pose.copy())
    _check_reading(name, "reset", s, leg)
    if s.t_s != t0:
        raise _fail(name, "reset", "t_s after reset", s.t_s, f"the reset time {t0!r}")
    dt = _sample_time(name, plant)
    rows = [_reading_arrays(s)]
    for k in range(1, steps + 1):
        with _calling(name, "step"):
            s_new = plant.step(np.array(thrusts(k - 1), dtype=float))
        _check_reading(name, "step", s_new, leg)
        _check_advance(name, "step", float(s.t_s), float(s_new.t_s), t0, k, dt)
        s = s_new
        rows.append(_reading_arrays(s))
    return rows


def check_leg_plant(make_plant: Callable[[], LegPlant], leg: LegConfig, *, name: str | None = None,
                    pose: np.ndarray | None = None, thrusts: Callable[[int], np.ndarray] | None = None,
                    steps: int = DEFAULT_STEPS, close: Callable[[Any], None] | None = None) -> None:
    """Check a :class:`legs.interfaces.LegPlant`: contract, shapes, stroke, clock, determinism, reset.

    Two fresh plants are reset to ``pose`` at :data:`RESET_TIME_S` and stepped with the same
    thrusts; their readings must be identical. The first is then reset again and stepped the
    same way: its readings must again be the fresh plant's.

    Args:
        make_plant: builds a fresh plant (called twice).
        leg: the leg the plant plays (actuator count, stroke).
        name: the implementation's name in messages (default its class name).
        pose: platform pose ``(6,)`` to reset to (default the neutral pose).
        thrusts: thrusts ``(n_actuators,)`` (N) of step k (default a sine of a tenth of the limit).
        steps: control periods per drive.
        close: releases a plant the check built (default its ``close()`` method, if any).

    Raises:
        ConformanceError: the plant breaks its contract.
    """
    pose = leg.neutral_pose() if pose is None else np.asarray(pose, dtype=float)
    thrusts = _default_thrusts(leg) if thrusts is None else thrusts
    fields = ("t_s", "lengths_m", "rates_mps", "true_pose", "true_twist")
    with _made(make_plant, name or "leg plant", close) as a:
        label = _name(a, name)
        if not isinstance(a, LegPlant):
            raise _fail(label, "__init__", "type", type(a).__name__, "a LegPlant (sample_time_s, reset, step)")
        _sample_time(label, a)
        first = _drive_leg_plant(a, label, leg, pose, RESET_TIME_S, thrusts, steps)
        with _made(make_plant, label, close) as b:
            second = _drive_leg_plant(b, label, leg, pose, RESET_TIME_S, thrusts, steps)
        _compare(label, "step", fields, first, second, "two fresh instances, same inputs: not deterministic")
        again = _drive_leg_plant(a, label, leg, pose, RESET_TIME_S, thrusts, steps)
        _compare(label, "reset", fields, first, again, "after reset, the same inputs as a fresh instance")


# ------------------------------------------------------------------------------------
# robot plants
def _check_state(name: str, method: str, st: Any, n_legs: int, t_expected: float) -> list[Any]:
    if not isinstance(st, PlantState):
        raise _fail(name, method, "return type", type(st).__name__, "PlantState or None")
    t = _finite_time(name, method, st.t_s)
    if t != t_expected:
        raise _fail(name, method, "t_s", t, f"the readings' t_s {t_expected!r}")
    contacts = _array(name, method, "contacts", st.contacts, (n_legs,), finite=False)
    if contacts.dtype != np.bool_:
        raise _fail(name, method, "contacts dtype", str(contacts.dtype), "bool")
    _array(name, method, "body_pose", st.body_pose, (6,))
    _array(name, method, "body_twist", st.body_twist, (6,))
    loads = _array(name, method, "wheel_loads_n", st.wheel_loads_n, (n_legs,))
    if np.any(loads < 0):
        i = int(np.argmin(loads))
        raise _fail(name, method, f"wheel_loads_n[{i}]", float(loads[i]), "a normal force >= 0 (N)")
    if st.legs_answering is not None and (not isinstance(st.legs_answering, tuple) or len(st.legs_answering) != n_legs
                                          or not all(isinstance(v, bool) for v in st.legs_answering)):
        raise _fail(name, method, "legs_answering", st.legs_answering, f"None or a tuple of {n_legs} bools")
    if not isinstance(st.fault, str):
        raise _fail(name, method, "fault", st.fault, "a str")
    return [st.t_s, st.contacts, st.body_pose, st.body_twist, st.wheel_loads_n, st.legs_answering, st.fault]


def _check_readings(name: str, readings: Any, n_legs: int, leg: LegConfig) -> tuple[float, list[Any]]:
    if not isinstance(readings, (list, tuple)) or len(readings) != n_legs:
        size = len(readings) if isinstance(readings, (list, tuple)) else type(readings).__name__
        raise _fail(name, "read", "number of readings", size, f"n_legs = {n_legs}")
    row: list[Any] = []
    for i, s in enumerate(readings):
        _check_reading(name, "read", s, leg, f"leg {i} ")
        row.extend(_reading_arrays(s))
    t = float(readings[0].t_s)
    for i, s in enumerate(readings):
        if s.t_s != t:
            raise _fail(name, "read", f"leg {i} t_s", s.t_s, f"leg 0's t_s {t!r} (one clock for every leg)")
    return t, row


def _drive_robot_plant(plant: RobotPlant, name: str, leg: LegConfig, thrusts: Callable[[int], np.ndarray],
                       wheels: WheelCommand | None, steps: int) -> list[list[Any]]:
    n_legs = plant.n_legs
    dt = _sample_time(name, plant)
    rows: list[list[Any]] = []
    t0 = t_prev = 0.0
    body: bool | None = None
    for k in range(steps + 1):
        with _calling(name, "read"):
            readings = plant.read()
        t, row = _check_readings(name, readings, n_legs, leg)
        if k == 0:
            t0 = t
        else:
            _check_advance(name, "advance", t_prev, t, t0, k, dt)
        with _calling(name, "state"):
            st = plant.state()
        if body is None:
            body = st is not None
        elif body != (st is not None):
            raise _fail(name, "state", f"state() at step {k}", st, "always None or always a PlantState")
        if st is not None:
            row.extend(_check_state(name, "state", st, n_legs, t))
        rows.append(row)
        if k == steps:
            break
        if st is not None:
            cmd = wheels or WheelCommand(("locked",) * n_legs, (0.0,) * n_legs)
            with _calling(name, "set_wheels"):
                plant.set_wheels(cmd)
        th = np.array(thrusts(k), dtype=float)
        if th.shape != (n_legs, leg.n_actuators):
            raise ConformanceError(f"{name}: the test thrusts have shape {th.shape}, "
                                   f"expected {(n_legs, leg.n_actuators)}")
        with _calling(name, "apply"):
            plant.apply(th)
        with _calling(name, "advance"):
            plant.advance()
        t_prev = t
    return rows


def check_robot_plant(make_plant: Callable[[], RobotPlant], leg: LegConfig, *, name: str | None = None,
                      thrusts: Callable[[int], np.ndarray] | np.ndarray | None = None,
                      wheels: WheelCommand | None = None, steps: int = DEFAULT_STEPS,
                      close: Callable[[Any], None] | None = None) -> None:
    """Check a :class:`robot.tick.RobotPlant`: contract, shapes, stroke, clock, body state, determinism.

    A robot plant has no reset: each fresh instance is its start. Two are driven through
    read, state, set_wheels (plants with a body), apply and advance with the same thrusts and
    wheel commands, and must read and measure identically.

    Args:
        make_plant: builds a fresh plant at its start (called twice).
        leg: every leg's model (actuator count, stroke).
        name: the implementation's name in messages (default its class name).
        thrusts: thrusts ``(n_legs, n_actuators)`` (N), held, or of tick k (default zeros).
        wheels: the wheel commands sent every tick to a plant with a body (default all locked).
        steps: control periods per drive.
        close: releases a plant the check built (default its ``close()`` method, if any).

    Raises:
        ConformanceError: the plant breaks its contract.
    """
    fields: list[str] = []
    with _made(make_plant, name or "robot plant", close) as a:
        label = _name(a, name)
        if not isinstance(a, RobotPlant):
            raise _fail(label, "__init__", "type", type(a).__name__,
                        "a RobotPlant (n_legs, sample_time_s, read, state, set_wheels, apply, advance)")
        n_legs = getattr(a, "n_legs", None)
        if isinstance(n_legs, bool) or not isinstance(n_legs, int) or n_legs < 1:
            raise _fail(label, "n_legs", "n_legs", n_legs, "an int >= 1")
        if callable(thrusts):
            drive = thrusts
        else:
            held = np.zeros((n_legs, leg.n_actuators)) if thrusts is None else np.asarray(thrusts, dtype=float)

            def drive(k: int) -> np.ndarray:
                return held
        first = _drive_robot_plant(a, label, leg, drive, wheels, steps)
        with _made(make_plant, label, close) as b:
            second = _drive_robot_plant(b, label, leg, drive, wheels, steps)
        for i in range(n_legs):
            fields.extend(f"leg {i} {f}" for f in ("t_s", "lengths_m", "rates_mps", "true_pose", "true_twist"))
        fields.extend(("state t_s", "contacts", "body_pose", "body_twist", "wheel_loads_n", "legs_answering", "fault"))
        _compare(label, "advance", fields[:len(first[0])], first, second,
                 "two fresh instances, same inputs: not deterministic")


# ------------------------------------------------------------------------------------
# leg controllers
def default_reference(leg: LegConfig, amplitude_m: float = 0.002, freq_hz: float = 5.0,
                      start_s: float = RESET_TIME_S) -> Callable[[float], LegReference]:
    """A reference of plant time: the neutral pose plus a z sine, ``amplitude_m`` (m) at ``freq_hz`` (Hz).

    The sine starts at ``start_s`` (s) from 0 (the pose the plant is reset to), so the drive
    tracks rather than saturates.
    """
    neutral = leg.neutral_pose()
    w = 2.0 * math.pi * freq_hz

    def reference(t_s: float) -> LegReference:
        pose = neutral.copy()
        rate = np.zeros(6)
        pose[2] += amplitude_m * math.sin(w * (t_s - start_s))
        rate[2] = amplitude_m * w * math.cos(w * (t_s - start_s))
        return LegReference(pose, rate)
    return reference


def _check_command(name: str, cmd: Any, leg: LegConfig, k: int) -> list[Any]:
    n = leg.n_actuators
    method = "update"
    if not isinstance(cmd, LegCommand):
        raise _fail(name, method, "return type", type(cmd).__name__, "LegCommand")
    thrust = _array(name, method, "thrust_n", cmd.thrust_n, (n,), when=f" at step {k}")
    lim = leg.thrust_limit_n
    if np.any(np.abs(thrust) > lim):
        i = int(np.argmax(np.abs(thrust)))
        raise _fail(name, method, f"thrust_n[{i}] at step {k}", float(thrust[i]),
                    f"within the thrust limit +-{lim} N of the LegConfig")
    if not isinstance(cmd.status, str):
        raise _fail(name, method, "status type", _type_name(cmd.status), "str")
    if not isinstance(cmd.ok, bool):
        raise _fail(name, method, "ok type", _type_name(cmd.ok), "bool")
    if isinstance(cmd.solve_time_us, bool) or not isinstance(cmd.solve_time_us, (int, float, np.floating)) \
            or not (math.isfinite(cmd.solve_time_us) and cmd.solve_time_us >= 0):
        raise _fail(name, method, "solve_time_us", cmd.solve_time_us, "a finite time >= 0 (us)")
    for field in ("qp_iterations", "fk_iterations"):
        value = getattr(cmd, field)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise _fail(name, method, field, value, "an int >= 0")
    # NaN is how a held cycle says "no estimate": only the shapes are promised
    _array(name, method, "pose_estimate", cmd.pose_estimate, (6,), finite=False)
    _array(name, method, "length_ref_m", cmd.length_ref_m, (n,), finite=False)
    _array(name, method, "velocity_ref_mps", cmd.velocity_ref_mps, (n,), finite=False)
    return [cmd.thrust_n, cmd.status, cmd.ok, cmd.qp_iterations, cmd.fk_iterations, cmd.pose_estimate,
            cmd.length_ref_m, cmd.velocity_ref_mps]


_COMMAND_FIELDS = ("thrust_n", "status", "ok", "qp_iterations", "fk_iterations", "pose_estimate", "length_ref_m",
                   "velocity_ref_mps")


def _replay(controller: LegControllerProtocol, name: str, leg: LegConfig, sensors: Sequence[LegSensors],
            references: Sequence[LegReference]) -> list[list[Any]]:
    """Reset on the first reading, then update on every reading (open loop); the commands' fields."""
    with _calling(name, "reset"):
        controller.reset(sensors[0].t_s, sensors[0])
    rows = []
    for k, (s, ref) in enumerate(zip(sensors, references, strict=True)):
        with _calling(name, "update"):
            cmd = controller.update(s.t_s, ref, s)
        rows.append(_check_command(name, cmd, leg, k))
    return rows


def check_leg_controller(make_controller: Callable[[], LegControllerProtocol], make_plant: Callable[[], LegPlant],
                         leg: LegConfig, *, name: str | None = None, pose: np.ndarray | None = None,
                         reference: Callable[[float], LegReference] | None = None,
                         steps: int = DEFAULT_STEPS, close: Callable[[Any], None] | None = None) -> None:
    """Check a :class:`legs.interfaces.LegControllerProtocol`: outputs, determinism, reset semantics.

    A fresh controller closes the loop on a fresh plant (reset to ``pose`` at
    :data:`RESET_TIME_S`) for ``steps`` periods; every command must hold finite thrusts within
    the leg's limit, a str status and a bool ok. The recorded readings and references are then
    replayed (open loop, so the plant plays no part) into a second fresh controller and into the
    first one after its reset: both must answer every field of every command identically
    (``solve_time_us``, a wall time, aside).

    Args:
        make_controller: builds a fresh controller (called twice).
        make_plant: builds the plant of the closed-loop drive (called once).
        leg: the leg controlled (actuator count, thrust limit).
        name: the implementation's name in messages (default the controller's ``name``).
        pose: platform pose ``(6,)`` the plant starts at (default the neutral pose).
        reference: the reference at plant time t_s (default :func:`default_reference`).
        steps: control periods of the drive.
        close: releases a plant the check built (default its ``close()`` method, if any).

    Raises:
        ConformanceError: the controller breaks its contract.
    """
    pose = leg.neutral_pose() if pose is None else np.asarray(pose, dtype=float)
    reference = default_reference(leg) if reference is None else reference
    with _made(make_controller, name or "leg controller") as a:
        if not isinstance(a, LegControllerProtocol):
            raise _fail(_name(a, name), "__init__", "type", type(a).__name__,
                        "a LegControllerProtocol (name, reset, update)")
        if not isinstance(a.name, str):
            raise _fail(_name(a, name), "name", "name", a.name, "a str")
        label = name if name is not None else f"{type(a).__name__}({a.name})"
        with _made(make_plant, f"{label}'s plant", close) as plant:
            plant_name = f"{label}'s plant {type(plant).__name__}"
            with _calling(plant_name, "reset"):
                s = plant.reset(RESET_TIME_S, pose.copy())
            with _calling(label, "reset"):
                a.reset(s.t_s, s)
            sensors: list[LegSensors] = []
            refs: list[LegReference] = []
            first: list[list[Any]] = []
            for k in range(steps):
                ref = reference(s.t_s)
                with _calling(label, "update"):
                    cmd = a.update(s.t_s, ref, s)
                first.append(_check_command(label, cmd, leg, k))
                sensors.append(s)
                refs.append(ref)
                with _calling(plant_name, "step"):
                    s = plant.step(np.array(cmd.thrust_n, dtype=float))
        with _made(make_controller, label) as b:
            second = _replay(b, label, leg, sensors, refs)
        _compare(label, "update", _COMMAND_FIELDS, first, second,
                 "two fresh instances, same inputs: not deterministic")
        again = _replay(a, label, leg, sensors, refs)
        _compare(label, "reset", _COMMAND_FIELDS, first, again, "after reset, the same inputs as a fresh instance")
