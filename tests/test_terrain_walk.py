"""Short runs on the legs of a step up, a slope, a step down and rough ground (PyBullet, realistic sensors,
400 kg): the targets hold.

The step and slope runs last 7.6 s: the first tripod swings from 0.5 s to 3.5 s and lands short of the
step or the slope (its front left foot at x = 0.96 m), the second swings from 3.5 s to 6.5 s and its right feet land on
the step's top or on the slope (x = 1.12 m): the first touchdowns on the new ground, the footholds' plane
tilting, the body following it and the load transfer onto the raised feet are all inside the run (the
step down: onto the lower ground). The rough run ends after its first early touchdown (3.3 s).
Targets (docs/walking.md, "Walking on real ground"): no fall; roll and pitch within 2 deg of what the
host intends; stance slip <= 10 mm; no actuator at its limit; no QP fallback; the estimation errors
reported; thrust peaks within 90 % of the limit.
"""

from __future__ import annotations

import pytest

from sim.scenario import load_scenario
from sim.walk import run_walk

RUN_S = 7.6
"""Long enough for the second tripod to land on the new ground and take its load (6.5 s + 0.1 s on
the plan, plus the gait's holds for late feet: 0.55 s by 7 s, 0.80 s by 7.6 s on both scenarios)."""


CASES = [
    # (scenario, run (s), largest QP fallbacks): the target is no fallback, and with the gait held for late
    # feet (docs/walking.md, "Holding the gait for a landing foot") the runs have none on the default
    # lumped physics (the runs are seeded: deterministic). step-up-5 meets its step's top early, mid-descent:
    # its foot's reference stopped over the ground in one tick drove leg 0 to the 1500 N limit; it comes to
    # rest over 5 ms now (robot.terrain_gait.LAND_DECEL_MPS2): 1165 N measured over the run, slope-up 1157 N
    ("step-up-5", RUN_S, 0),
    ("slope-up", RUN_S, 0),
    # the late feet's reach at the second tripod's landing on the lower ground (7.07-7.10 s): a reach paused
    # and resumed stepped the feet's references (4 fallbacks); 1151 N measured over the run
    ("step-down-10", RUN_S, 0),
    # an early touchdown 5.9 mm above the aimed ground at 3.14 s, the wheel bouncing: OSQP needs 245 and 310
    # iterations on leg 0's two QPs there (beyond the former cap of 200: a fallback); 1287 N measured
    ("rough", 3.3, 0),
]
THRUST_PEAK_FRACTION = 0.9
"""The issue's target for thrust peaks: at most 90 % of the cylinders' limit (the MPC clips at the limit, so
reaching it would hide how far past it the leg asked)."""


@pytest.mark.slow
@pytest.mark.parametrize(("name", "run_s", "max_fallbacks"), CASES)
def test_a_short_walk_onto_new_ground_keeps_the_targets(name: str, run_s: float, max_fallbacks: int) -> None:
    scenario = load_scenario(name).with_overrides(duration_s=run_s)
    m, _ = run_walk(scenario)
    assert m["fell"] is False
    # the host's intent follows the ground; 2 deg is the target (the estimate's own attitude error is
    # 0.1-0.4 deg, docs/sensors.md)
    assert m["roll_error_deg_max"] <= 2.0 and m["pitch_error_deg_max"] <= 2.0
    # target 10 mm; measured 0.1-1 mm (a foot that lands is held where it touched, so no drag)
    assert m["stance_slip_mm_max"] <= 10.0
    assert m["qp_failures"] <= max_fallbacks
    assert m["force_max_n"] <= THRUST_PEAK_FRACTION * m["force_limit_n"]
    est = m["estimation"]
    for key in ("roll_deg_max", "pitch_deg_max", "height_mm_max", "velocity_mmps_rms"):
        assert key in est and est[key] >= 0.0
    assert m["touchdowns"]["missed_steps"] == 0
