"""The walking targets on short runs of the whole robot in PyBullet (400 kg): tripod and wheel mode.

Apart from tests/test_walk.py so that the two longest runs of the suite can go to different
workers (``pytest -n 2 --dist loadfile``).
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.scenario import parse_scenario


def fast_tripod(duration_s: float, payload_kg: float = 400.0) -> dict:
    """The default scenario with a half-size, twice-as-fast arch (same body speed, 3 s cycle)."""
    return {
        "name": "fast-tripod", "duration_s": duration_s,
        "robot": {"payload_kg": payload_kg, "leg": {"thrust_limit_n": 1500.0}},
        "gait": {"gait": "tripod", "arch": {"stride_m": 0.16, "height_m": 0.03, "duration_s": 1.5},
                 "planner": {"twist_ramp_s": 1.0},
                 # the faster arch peaks at ~5.7 m/s^3 of jerk: the limit sits above it
                 "smoothing": {"max_jerk_mps3": [8.0, 8.0, 8.0]}},
        "timeline": [{"t_s": 0.3, "action": "walk", "gait": "tripod", "vx_mps": 0.053333}],
    }


@pytest.mark.slow
def test_short_tripod_walk_with_400_kg_meets_the_walking_targets() -> None:
    from sim.walk import run_walk

    sc = parse_scenario(fast_tripod(6.3), "fast-tripod")
    m, walk = run_walk(sc)
    assert not m["fell"]
    assert m["qp_failures"] == 0
    assert m["force_max_n"] < m["force_limit_n"]
    # it advances at the commanded speed: steady window = 1.3 s .. 6.3 s (5 s: one and two thirds cycles)
    assert m["mean_speed_mps"] == pytest.approx(0.053333, rel=0.10)
    assert m["distance_m"] > 0.18
    # targets of the issue: drift <= 2 % of distance, roll and pitch <= 1 deg, swing RMS <= 1 mm,
    # stance slip <= 5 mm per step
    assert m["lateral_drift_m"] <= 0.02 * m["distance_m"]
    assert m["roll_max_deg"] <= 1.0 and m["pitch_max_deg"] <= 1.0
    assert m["swing_rms_mm"] <= 1.0
    assert m["stance_slip_mm_max"] <= 5.0
    assert m["stance_periods"] >= 6
    # both tripods swung: every leg spent ticks in the air
    w = np.asarray(walk.run.trace.stance_w)
    assert np.all((w <= 0.0).any(axis=0))
    # never fewer than three legs carrying load
    assert np.min((w > 0).sum(axis=1)) >= 3


@pytest.mark.slow
def test_wheel_mode_drives_the_body_at_the_commanded_speed_and_keeps_it_level() -> None:
    from sim.walk import run_walk

    sc = parse_scenario({
        "name": "short-wheel", "duration_s": 3.0, "robot": {"payload_kg": 400.0, "leg": {"thrust_limit_n": 1500.0}},
        "timeline": [{"t_s": 0.2, "action": "wheel", "vx_mps": 0.3}],
    }, "short-wheel")
    m, walk = run_walk(sc)
    a = walk.run.trace.arrays()
    assert not m["fell"] and m["qp_failures"] == 0
    # the ramp ends at 0.2 + 0.3 / 0.25 = 1.4 s; the body then runs at 0.3 m/s. Rolling without
    # slip up to the wheels' velocity-loop lag: within 5 % of the command
    assert m["mean_speed_mps"] == pytest.approx(0.3, rel=0.05)
    assert m["roll_max_deg"] <= 1.0 and m["pitch_max_deg"] <= 1.0
    # the legs hold the body height while it rolls
    assert m["height_error_mm_max"] < 2.0
    assert a["body_pose"][-1, 0] > 0.5
