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

Each record is (key, start, end); it belongs to the tick whose ``read`` (the first call of a
tick) last started at or before it, and a tick's wall time runs from one ``read`` start to the
next, so the residual (``run_tick``'s own lines: the sensor tuple, ``TickRecord``; the runner's
loop) is measured per tick too. A timed call costs two clock reads and one list append
(:func:`timer_overhead_us` measures it), inside the tick it times.
"""

from __future__ import annotations

import contextlib
import os
import platform
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np


class StageClock:
    """Durations of the wrapped calls: per call its key, its start and its end on the clock.

    Args:
        now: the clock: ``time.perf_counter`` (wall, the default) or ``time.thread_time`` (this
            thread's CPU time, which other processes on a loaded machine do not inflate).

    A wrapped call costs two clock reads and one list append (``log``); which tick a call fell
    in (the count of ``read`` starts up to its own start) is worked out afterwards, in
    :meth:`per_tick`, so that the timers perturb the tick they measure as little as they can.
    """

    def __init__(self, now: Callable[[], float] = time.perf_counter) -> None:
        self.now = now
        self.log: list[tuple[str, float, float]] = []
        """Every wrapped call: (key, start, end) on the clock."""
        self.tick_starts: list[float] = []
        """The clock at the start of every tick (the start of its ``read``)."""
        self.end_s = float("nan")
        """The clock at the end of the timed run (closes the last tick)."""

    def record(self, key: str, t0: float, t1: float) -> None:
        self.log.append((key, t0, t1))

    def timed(self, key: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` wrapped: every call recorded under ``key``.

        Positional arguments only; a call that raises is not recorded (the timed run ends there).
        """
        log, now = self.log.append, self.now

        def call(*args: Any) -> Any:
            t0 = now()
            out = fn(*args)
            log((key, t0, now()))
            return out

        return call

    def per_tick(self) -> dict[str, np.ndarray]:
        """Per key, its time in every tick ``(n_ticks,)`` (s); ``tick`` the ticks' wall time.

        A call belongs to the last tick that started at or before its start (calls before the
        first tick are left out).
        """
        n = len(self.tick_starts)
        if n == 0:
            return {"tick": np.zeros(0)}
        keys = np.asarray([k for k, _, _ in self.log])
        starts = np.asarray([t0 for _, t0, _ in self.log], dtype=float)
        durs = np.asarray([t1 - t0 for _, t0, t1 in self.log], dtype=float)
        ticks = np.searchsorted(np.asarray(self.tick_starts, dtype=float), starts, side="right") - 1
        out = {}
        for key in dict.fromkeys(keys.tolist()):
            m = (keys == key) & (ticks >= 0)
            out[key] = np.bincount(ticks[m], weights=durs[m], minlength=n)
        out["tick"] = np.diff(np.append(np.asarray(self.tick_starts), self.end_s))
        return out

    def calls_per_tick(self) -> float:
        """Wrapped calls per tick (mean; for the timer's overhead)."""
        return len(self.log) / max(1, len(self.tick_starts))

    def clear(self) -> None:
        """Forget every record."""
        self.log.clear()
        self.tick_starts.clear()


class _Delegate:
    """Forwards every attribute not defined here to the wrapped object.

    The timed methods are closures set on the instance (:meth:`_time`): the wrapped method, the
    clock and the log's ``append`` are bound once, so that a timed call costs one Python frame,
    its two clock reads, one tuple and one append, and no attribute lookup.
    """

    def __init__(self, inner: Any, clock: StageClock) -> None:
        self.__dict__["inner"] = inner
        self.__dict__["clock"] = clock

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["inner"], name)

    def _time(self, name: str, key: str, arity: int) -> None:
        """Set ``self.<name>``: ``inner.<name>`` (``arity`` positional arguments) timed under ``key``."""
        clock = self.__dict__["clock"]
        fn, now, log = getattr(self.__dict__["inner"], name), clock.now, clock.log.append
        if arity == 0:
            def call() -> Any:
                t0 = now()
                out = fn()
                log((key, t0, now()))
                return out
        elif arity == 1:
            def call(a: Any) -> Any:  # type: ignore[misc]
                t0 = now()
                out = fn(a)
                log((key, t0, now()))
                return out
        elif arity == 3:
            def call(a: Any, b: Any, c: Any) -> Any:  # type: ignore[misc]
                t0 = now()
                out = fn(a, b, c)
                log((key, t0, now()))
                return out
        else:
            raise ValueError(f"timed methods take 0, 1 or 3 arguments, got arity {arity}")
        self.__dict__[name] = call


class TimedPlant(_Delegate):
    """A :class:`robot.tick.RobotPlant` that times every call it delegates (keys ``plant.<method>``).

    ``read`` (the first call of a tick) also marks the tick's start. A plant without
    ``true_state`` (what :func:`robot.tick.true_state` asks for) is answered None here, as a plain
    attribute: the delegate's ``__getattr__`` would otherwise raise and catch an AttributeError
    inside every timed tick.
    """

    def __init__(self, inner: Any, clock: StageClock) -> None:
        super().__init__(inner, clock)
        self.n_legs = inner.n_legs
        self.sample_time_s = inner.sample_time_s
        self.true_state = getattr(inner, "true_state", None)
        read, now, log, start = inner.read, clock.now, clock.log.append, clock.tick_starts.append

        def timed_read() -> Any:
            t0 = now()
            start(t0)
            out = read()
            log(("plant.read", t0, now()))
            return out

        self.read = timed_read
        for name in ("state", "advance", "closure_error_m"):
            self._time(name, f"plant.{name}", 0)
        for name in ("set_wheels", "apply"):
            self._time(name, f"plant.{name}", 1)


class TimedHost(_Delegate):
    """A host stage (``step(state) -> HostStep``) timed under ``host.step``."""

    def __init__(self, inner: Any, clock: StageClock) -> None:
        super().__init__(inner, clock)
        self._time("step", "host.step", 1)


class TimedLeg(_Delegate):
    """A leg controller (``update(t_s, reference, sensors)``) timed under ``leg.update``."""

    def __init__(self, inner: Any, clock: StageClock) -> None:
        super().__init__(inner, clock)
        self._time("update", "leg.update", 3)


class TimedControl(_Delegate):
    """A :class:`robot.tick.Control` timed under ``control.step`` (host, legs and its own glue)."""

    def __init__(self, inner: Any, clock: StageClock) -> None:
        super().__init__(inner, clock)
        self._time("step", "control.step", 3)


class TimedTrace(_Delegate):
    """A run's trace whose ``append`` is timed under ``trace.append``."""

    def __init__(self, inner: Any, clock: StageClock) -> None:
        super().__init__(inner, clock)
        self._time("append", "trace.append", 1)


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
        clock.clear()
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
