"""Timing wrappers for the stages of :func:`robot.tick.run_tick`, and the machine a figure came from.

The tick is not copied: the bench hands the real ``run_tick`` (through ``sim.robot_run.RobotRun``)
a plant and a control that delegate every call and record its duration (wall time by default):

* :class:`TimedPlant` around the plant: ``read``, ``state``, ``set_wheels``, ``apply``, ``advance``
  (and ``closure_error_m``, the runner's closure sample);
* :class:`TimedHost` around the host stage (``step``: supervisor, host and gait) and
  :class:`TimedLeg` around each leg controller (``update``), given to a real
  :class:`robot.tick.LocalControl`, itself inside a :class:`TimedControl` (``step``), so the
  control's own glue (the ``leg_step`` loop, ``ControlOutput``) is the difference;
* :class:`TimedTrace` around the run's trace (``append``);
* :func:`timed_attribute` on one object's attribute, for the world's ``advance`` and its bound
  ``stepSimulation`` (the split between the physics and the plant's state measurement).

Each record carries the tick it fell in (the count of ``read`` calls so far, ``read`` being the
first call of a tick), and a tick's wall time runs from one ``read`` start to the next, so the
residual (``run_tick``'s own lines: the sensor tuple, ``TickRecord``; the runner's loop) is
measured per tick too.
"""

from __future__ import annotations

import contextlib
import os
import platform
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np


class StageClock:
    """Durations of the wrapped calls: per call its key, its tick and its duration (s).

    Args:
        now: the clock: ``time.perf_counter`` (wall, the default) or ``time.thread_time`` (this
            thread's CPU time, which other processes on a loaded machine do not inflate).
    """

    def __init__(self, now: Callable[[], float] = time.perf_counter) -> None:
        self.now = now
        self.keys: list[str] = []
        self.ticks: list[int] = []
        self.durations: list[float] = []
        self.tick_starts: list[float] = []
        """The clock at the start of every tick (the start of its ``read``)."""
        self.end_s = float("nan")
        """The clock at the end of the timed run (closes the last tick)."""

    def record(self, key: str, t0: float, t1: float) -> None:
        self.keys.append(key)
        self.ticks.append(len(self.tick_starts) - 1)
        self.durations.append(t1 - t0)

    def timed(self, key: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` wrapped: every call recorded under ``key``."""
        rec, now = self.record, self.now

        def call(*args: Any, **kwargs: Any) -> Any:
            t0 = now()
            try:
                return fn(*args, **kwargs)
            finally:
                rec(key, t0, now())

        return call

    def per_tick(self) -> dict[str, np.ndarray]:
        """Per key, its time in every tick ``(n_ticks,)`` (s); ``tick`` the ticks' wall time."""
        n = len(self.tick_starts)
        if n == 0:
            return {"tick": np.zeros(0)}
        ticks = np.asarray(self.ticks)
        durs = np.asarray(self.durations)
        keys = np.asarray(self.keys)
        out = {}
        for key in dict.fromkeys(self.keys):
            m = (keys == key) & (ticks >= 0)
            out[key] = np.bincount(ticks[m], weights=durs[m], minlength=n)
        out["tick"] = np.diff(np.append(np.asarray(self.tick_starts), self.end_s))
        return out

    def calls_per_tick(self) -> float:
        """Wrapped calls per tick (mean; for the timer's overhead)."""
        return len(self.keys) / max(1, len(self.tick_starts))


class _Delegate:
    """Forwards every attribute not defined here to the wrapped object."""

    def __init__(self, inner: Any, clock: StageClock) -> None:
        self.__dict__["inner"] = inner
        self.__dict__["clock"] = clock

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["inner"], name)


class TimedPlant(_Delegate):
    """A :class:`robot.tick.RobotPlant` that times every call it delegates (keys ``plant.<method>``)."""

    def __init__(self, inner: Any, clock: StageClock) -> None:
        super().__init__(inner, clock)
        self.n_legs = inner.n_legs
        self.sample_time_s = inner.sample_time_s

    def read(self) -> Any:
        clock = self.clock
        t0 = clock.now()
        clock.tick_starts.append(t0)
        out = self.inner.read()
        clock.record("plant.read", t0, clock.now())
        return out

    def state(self) -> Any:
        t0 = self.clock.now()
        out = self.inner.state()
        self.clock.record("plant.state", t0, self.clock.now())
        return out

    def set_wheels(self, wheels: Any) -> None:
        t0 = self.clock.now()
        self.inner.set_wheels(wheels)
        self.clock.record("plant.set_wheels", t0, self.clock.now())

    def apply(self, thrusts: np.ndarray) -> None:
        t0 = self.clock.now()
        self.inner.apply(thrusts)
        self.clock.record("plant.apply", t0, self.clock.now())

    def advance(self) -> None:
        t0 = self.clock.now()
        self.inner.advance()
        self.clock.record("plant.advance", t0, self.clock.now())

    def closure_error_m(self) -> float:
        t0 = self.clock.now()
        out = self.inner.closure_error_m()
        self.clock.record("plant.closure_error_m", t0, self.clock.now())
        return out


class TimedHost(_Delegate):
    """A host stage (``step(state) -> HostStep``) timed under ``host.step``."""

    def step(self, state: Any) -> Any:
        t0 = self.clock.now()
        out = self.inner.step(state)
        self.clock.record("host.step", t0, self.clock.now())
        return out


class TimedLeg(_Delegate):
    """A leg controller (``update(t_s, reference, sensors)``) timed under ``leg.update``."""

    def update(self, t_s: float, reference: Any, sensors: Any) -> Any:
        t0 = self.clock.now()
        out = self.inner.update(t_s, reference, sensors)
        self.clock.record("leg.update", t0, self.clock.now())
        return out


class TimedControl(_Delegate):
    """A :class:`robot.tick.Control` timed under ``control.step`` (host, legs and its own glue)."""

    def step(self, tick: int, state: Any, sensors: Sequence[Any]) -> Any:
        t0 = self.clock.now()
        out = self.inner.step(tick, state, sensors)
        self.clock.record("control.step", t0, self.clock.now())
        return out


class TimedTrace(_Delegate):
    """A run's trace whose ``append`` is timed under ``trace.append``."""

    def append(self, rec: Any) -> None:
        t0 = self.clock.now()
        self.inner.append(rec)
        self.clock.record("trace.append", t0, self.clock.now())


@contextlib.contextmanager
def timed_attribute(obj: Any, name: str, clock: StageClock, key: str) -> Iterator[None]:
    """Time every call of ``obj.<name>`` (an instance attribute shadows it) until the block ends."""
    had = name in vars(obj)
    old = vars(obj).get(name)
    setattr(obj, name, clock.timed(key, getattr(obj, name)))
    try:
        yield
    finally:
        if had:
            setattr(obj, name, old)
        else:
            delattr(obj, name)


def timer_overhead_us(now: Callable[[], float] = time.perf_counter, n: int = 20000) -> float:
    """Cost of timing one call on clock ``now`` (us): a wrapped no-op against the bare one, median of 5 rounds."""
    clock = StageClock(now)
    clock.tick_starts.append(0.0)

    class _Nop:
        def step(self, state: Any) -> None:
            return None

    bare, wrapped = _Nop(), TimedHost(_Nop(), clock)
    rounds = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            bare.step(None)
        t1 = time.perf_counter()
        for _ in range(n):
            wrapped.step(None)
        t2 = time.perf_counter()
        rounds.append(((t2 - t1) - (t1 - t0)) / n * 1e6)
        clock.keys.clear(), clock.ticks.clear(), clock.durations.clear()
    return float(np.median(rounds))


def machine() -> dict[str, Any]:
    """The machine a figure came from: CPU model and clock (/proc/cpuinfo), cores, load, versions."""
    model, mhz, logical = platform.processor() or platform.machine(), None, 0
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                key, value = key.strip(), value.strip()
                if key == "processor":
                    logical += 1
                elif key == "model name" and logical == 1:
                    model = value
                elif key == "cpu MHz" and mhz is None:
                    mhz = float(value)
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 0
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    import numpy
    import pybullet

    return {"cpu": model, "cpu_mhz": mhz, "cores": logical or (os.cpu_count() or 0), "cores_usable": usable,
            "load_1min": load, "python": platform.python_version(), "numpy": numpy.__version__,
            "pybullet_api": int(pybullet.getAPIVersion()), "system": f"{platform.system()} {platform.release()}"}


def machine_line(m: dict[str, Any]) -> str:
    """One line naming the machine."""
    mhz = f" @ {m['cpu_mhz']:.0f} MHz" if m.get("cpu_mhz") else ""
    return (f"machine: {m['cpu']}{mhz}, {m['cores']} cores ({m['cores_usable']} usable), "
            f"load {m['load_1min']:.2f} (1 min) at start; {m['system']}, Python {m['python']}, "
            f"numpy {m['numpy']}")
