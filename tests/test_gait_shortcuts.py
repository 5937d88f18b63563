"""The smoother's shortcuts (gait.kernels.reach_class, segment_shortcuts) against Ruckig itself.

A one-period segment whose outcome ``reach_class`` calls certain is not handed to Ruckig: the
foot's state becomes the target Ruckig's segment would end on. These tests run Ruckig on the
same inputs: a "reachable" verdict must be a segment of exactly one period ending on the target
(to Ruckig's own precision: ROUND_OFF_M), an "unreachable" one a segment longer than the
smoother's limited threshold; and a whole walk of the smoother with the shortcuts gives the
references of the smoother without them (every segment to Ruckig) to the same round-off.
"""

from __future__ import annotations

import numpy as np
import pytest
from ruckig import InputParameter, OutputParameter, Result, Ruckig

from gait import kernels
from gait.config import GaitConfig, SmoothingConfig
from gait.footholds import make_planner
from gait.smoothing import FootSmoother
from robot.config import RobotConfig
from tests.conftest import random_count

T = 5e-4
V_MAX, A_MAX, J_MAX = 0.5, 1.0, 4.0
ROUND_OFF_M = 1e-10
"""Ruckig's end state against its target (m): it accepts a profile whose end misses the target
by up to its precision (``p_precision`` 1e-8 m, ``v_precision`` 1e-8 m/s, ``a_precision``
1e-10 m/s^2 in ruckig/profile.hpp); measured on 20000 draws here it misses by up to 2.2e-11 m,
2.1e-11 m/s and 1.0e-10 m/s^2, so: 1e-10 m, 1e-10 m/s, and a_precision plus round-off."""
ROUND_OFF_MPS = 1e-10
ROUND_OFF_MPS2 = 2e-10


def _ruckig(p0: float, v0: float, a0: float, p1: float, v1: float, a1: float) -> tuple[float, float, float, float]:
    """One DoF through Ruckig as the smoother runs it: (duration, p, v, a) one period in."""
    otg, inp, out = Ruckig(1, T), InputParameter(1), OutputParameter(1)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [V_MAX], [A_MAX], [J_MAX]
    inp.current_position, inp.current_velocity, inp.current_acceleration = [p0], [v0], [a0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [p1], [v1], [a1]
    inp.minimum_duration = T
    result = otg.update(inp, out)
    assert result in (Result.Working, Result.Finished)
    return out.trajectory.duration, out.new_position[0], out.new_velocity[0], out.new_acceleration[0]


def _draw(rng: np.random.Generator) -> tuple[float, ...]:
    """A state within the limits and a target one period later: a random-jerk segment, perturbed."""
    v0 = rng.uniform(-0.4, 0.4)
    a0 = rng.uniform(-0.8, 0.8)
    p0 = rng.uniform(-1.0, 1.0)
    j = rng.uniform(-6.0, 6.0)                    # beyond the limit too
    p1 = p0 + T * (v0 + T * (0.5 * a0 + T * j / 6.0))
    v1 = v0 + T * (a0 + 0.5 * T * j)
    a1 = a0 + T * j
    scale = 10.0 ** rng.uniform(-14, -6)          # from round-off to a recovering foot's offset
    p1 += scale * rng.standard_normal()
    v1 += scale / T * rng.standard_normal() * rng.choice([0.0, 1.0])
    v1, a1, _ = kernels.clip_target_state(v1, a1, V_MAX, A_MAX, J_MAX)
    return p0, v0, a0, p1, v1, a1


def test_reach_class_agrees_with_ruckig(rng: np.random.Generator) -> None:
    counts = {-1: 0, 0: 0, 1: 0}
    for _ in range(random_count(3000)):
        p0, v0, a0, p1, v1, a1 = _draw(rng)
        c = kernels.reach_class(p0, v0, a0, p1, v1, a1, T, V_MAX, A_MAX, J_MAX)
        counts[c] += 1
        duration, p, v, a = _ruckig(p0, v0, a0, p1, v1, a1)
        if c == 1:
            assert duration == pytest.approx(T, rel=1e-9)
            assert abs(p - p1) <= ROUND_OFF_M and abs(v - v1) <= ROUND_OFF_MPS and abs(a - a1) <= ROUND_OFF_MPS2
        elif c == -1:
            assert duration > T * (1.0 + 1e-6)          # what FootSmoother counts as limited
    assert counts[1] > 100 and counts[-1] > 100        # both verdicts drawn


def test_reach_class_is_the_plain_maths(rng: np.random.Generator) -> None:
    for _ in range(random_count(500)):
        args = (*_draw(rng), T, V_MAX, A_MAX, J_MAX)
        assert kernels.reach_class(*args) == kernels.reach_class.py_func(*args)


def _walk(monkeypatch: pytest.MonkeyPatch | None, seconds: float) -> tuple[np.ndarray, list[int]]:
    """Feet of a tripod walk through the smoother (without shortcuts when monkeypatch is given)."""
    if monkeypatch is not None:
        # the compiled kernels bind the kernels they call when they are compiled: run the smoother's
        # one_period_tick as plain Python (its py_func looks one_period_segments up at each call) and
        # patch that call, keeping its targets and clips, every segment's code set to Ruckig
        one_period = kernels.one_period_segments

        def ask_ruckig(*args: object) -> tuple[int, int, int, int]:
            state = args[0]                        # the feet's states, which a shortcut moves in place
            before = state.copy()                  # type: ignore[attr-defined]
            _, _, n_clipped, _ = one_period(*args)
            state[:] = before                      # type: ignore[index]
            codes = args[-1][1]                    # type: ignore[index]
            codes[:] = kernels.ASK_RUCKIG
            return int(codes.shape[0]), 0, n_clipped, 0
        monkeypatch.setattr(kernels, "one_period_segments", ask_ruckig)
        monkeypatch.setattr(kernels, "one_period_tick", kernels.one_period_tick.py_func)
    robot = RobotConfig()
    gait = GaitConfig()
    planner = make_planner(gait, robot.hips_m(), robot.leg, robot.hip_yaw_rad)
    first = planner.reset(0.0)
    sm = FootSmoother(robot.n_legs, SmoothingConfig())
    sm.reset(-T, first.positions_m + 2e-4, None, None)     # off the plan: Ruckig's own segments first
    planner.start(0.0, np.array([0.05, 0.0, 0.0]))
    out = []
    for k in range(int(round(seconds / T))):
        nom = planner.update(k * T)
        out.append(sm.update(k * T, nom.positions_m, nom.velocities_mps, nom.accelerations_mps2).copy().positions_m)
    s = sm.stats
    return np.array(out), [s.segments, s.limited_segments, s.recovery_segments, s.clipped_targets, s.fallbacks,
                           s.ruckig_segments]


def test_smoother_with_shortcuts_is_the_smoother_without(monkeypatch: pytest.MonkeyPatch) -> None:
    fast, fast_stats = _walk(None, 1.5)
    slow, slow_stats = _walk(monkeypatch, 1.5)
    assert slow_stats[5] == slow_stats[0]                       # without shortcuts Ruckig computed every segment
    assert 0 < fast_stats[5] < fast_stats[0]                    # with them, some went to Ruckig and most did not
    assert fast_stats[:5] == slow_stats[:5]
    assert fast_stats[2] > 0                                    # recovery segments were drawn
    assert np.max(np.abs(fast - slow)) <= 1e-11                 # round-off of Ruckig's end states, not grown
