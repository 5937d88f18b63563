"""bench/stage_timing.py: the timed wrappers hand every call through and record it under its key."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest

from bench import stage_timing as st


class _Plant:
    n_legs = 2
    sample_time_s = 0.5e-3

    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple[Any, ...]]] = []
        self.extra = "forwarded"

    def read(self) -> list[str]:
        self.calls.append(("read", ()))
        return ["s0", "s1"]

    def state(self) -> str:
        self.calls.append(("state", ()))
        return "state"

    def set_wheels(self, wheels: Any) -> None:
        self.calls.append(("set_wheels", (wheels,)))

    def apply(self, thrusts: Any) -> None:
        self.calls.append(("apply", (thrusts,)))

    def advance(self) -> None:
        self.calls.append(("advance", ()))

    def closure_error_m(self) -> float:
        return 1e-9


def _clock() -> st.StageClock:
    """A clock that counts 1 s per read: every duration and tick is a whole number."""
    ticks = itertools.count()
    return st.StageClock(lambda: float(next(ticks)))


def test_the_timed_plant_passes_every_call_and_records_it_under_its_key() -> None:
    clock = _clock()
    inner = _Plant()
    plant = st.TimedPlant(inner, clock)
    assert plant.true_state is None and plant.extra == "forwarded" and plant.n_legs == 2
    for _ in range(2):
        assert plant.read() == ["s0", "s1"]
        assert plant.state() == "state"
        plant.set_wheels("w")
        plant.apply("f")
        plant.advance()
    assert plant.closure_error_m() == 1e-9
    clock.end_s = clock.now()
    assert inner.calls == [("read", ()), ("state", ()), ("set_wheels", ("w",)), ("apply", ("f",)),
                           ("advance", ())] * 2
    keys = [k for k, _, _ in clock.log]
    assert keys == ["plant.read", "plant.state", "plant.set_wheels", "plant.apply", "plant.advance"] * 2 + [
        "plant.closure_error_m"]
    # each call took one clock step; the second tick holds the closure sample too
    per = clock.per_tick()
    assert len(clock.tick_starts) == 2
    for key in ("plant.read", "plant.state", "plant.set_wheels", "plant.apply", "plant.advance"):
        np.testing.assert_array_equal(per[key], [1.0, 1.0])
    np.testing.assert_array_equal(per["plant.closure_error_m"], [0.0, 1.0])
    np.testing.assert_array_equal(per["tick"], [10.0, 12.0])


def test_the_host_leg_control_and_trace_wrappers_time_their_one_method() -> None:
    clock = _clock()

    class _Inner:
        def step(self, *args: Any) -> tuple[Any, ...]:
            return args

        def update(self, t_s: float, reference: Any, sensors: Any) -> tuple[Any, ...]:
            return t_s, reference, sensors

        def append(self, rec: Any) -> Any:
            return rec

    inner = _Inner()
    assert st.TimedHost(inner, clock).step("s") == ("s",)
    assert st.TimedLeg(inner, clock).update(1.0, "r", "s") == (1.0, "r", "s")
    assert st.TimedControl(inner, clock).step(3, "state", "sensors") == (3, "state", "sensors")
    assert st.TimedTrace(inner, clock).append("rec") == "rec"
    assert [k for k, _, _ in clock.log] == ["host.step", "leg.update", "control.step", "trace.append"]
    with pytest.raises(ValueError, match="arity 2"):
        st.TimedHost(inner, clock)._time("step", "x", 2)


def test_timed_attribute_times_an_instance_call_and_puts_it_back() -> None:
    clock = _clock()
    inner = _Plant()
    original = inner.advance
    with st.timed_attribute(inner, "advance", clock, "world.advance"):
        inner.advance()
    assert "advance" not in vars(inner) and inner.advance == original
    assert [k for k, _, _ in clock.log] == ["world.advance"] and inner.calls == [("advance", ())]
