"""Closed-loop tracking on the numpy plant: the paper's cases, short runs, physical bounds.

The README's results table reports the full-length figures; these short runs assert bounds
that follow from the physics of the loop, not the ambitious targets:
* a sine is tracked with a delay far below one period and an amplitude error far below the
  amplitude; the PI with the paper's gains lags by about 1 / (P / m_eff) ~ 10-40 ms;
* a velocity step with the offset-free MPC settles to the reference (no bias), while the
  paper's MPC keeps the friction-induced bias of its Table 2.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.leg_track import TrackCase, run_case


@pytest.mark.parametrize("freq_hz", [1.0, 2.0, 4.0])
def test_mpc_tracks_table3_pitch_sine(freq_hz: float) -> None:
    res = run_case(TrackCase(name="t3", freq_hz=freq_hz, amp=0.0873, duration_s=max(0.75, 3.0 / freq_hz)))
    m = res.metrics
    # delay: the loop closes every 0.5 ms and the feedforward cancels the lag; allow 2 samples
    assert abs(m["delay_s"]) <= 1e-3
    # amplitude: well under 1 % of the 0.0873 rad input
    assert abs(m["amplitude_error"]) <= 5e-4
    assert np.all(np.abs(res.thrust_n) <= 700.0)


def test_paper_pi_lags_and_mpc_does_not() -> None:
    pi = run_case(TrackCase(name="pi", controller="pi", freq_hz=2.0, duration_s=1.5)).metrics
    mpc = run_case(TrackCase(name="mpc", controller="mpc", freq_hz=2.0, duration_s=1.5)).metrics
    # paper gains: velocity loop bandwidth P / m_eff ~ 25 / 2.6 ~ 10 rad/s -> tens of ms of lag
    assert 5e-3 < pi["delay_s"] < 60e-3
    assert abs(mpc["delay_s"]) < 0.1 * pi["delay_s"]
    assert mpc["rms_error"] < 0.01 * pi["rms_error"]


def test_offset_free_step_has_no_bias_and_the_papers_mpc_has() -> None:
    ours = run_case(TrackCase(name="s", signal="step", duration_s=0.1)).metrics
    paper = run_case(TrackCase(name="s", signal="step", duration_s=0.1, offset_free=False,
                               model_actuator_masses=False)).metrics
    assert abs(ours["steady_state_error_pct"]) <= 0.5
    assert ours["overshoot_pct"] <= 1.0
    # friction (10 N preload + 5 % of the load) with no integral action leaves a bias
    assert abs(paper["steady_state_error_pct"]) > 0.5
    # rise time: one or two samples; bounded below by the thrust limit (700 N on ~15 kg)
    assert ours["rise_time_s"] <= 1.0e-3


def test_cycloid_arch_is_tracked() -> None:
    m = run_case(TrackCase(name="c", signal="cycloid", arch_period_s=1.0, duration_s=1.0)).metrics
    assert m["rms_error"] <= 0.5e-3 and m["max_abs_error"] <= 2e-3


def test_payload_unknown_to_the_model_is_rejected_as_bias() -> None:
    """20 kg the model does not know: the disturbance estimate absorbs it."""
    m = run_case(TrackCase(name="p", freq_hz=2.0, duration_s=1.0, payload_kg=20.0)).metrics
    assert abs(m["amplitude_error"]) <= 1e-3 and abs(m["delay_s"]) <= 1e-3


def test_determinism() -> None:
    a = run_case(TrackCase(name="d", freq_hz=4.0, duration_s=0.5))
    b = run_case(TrackCase(name="d", freq_hz=4.0, duration_s=0.5))
    assert np.array_equal(a.act_pose, b.act_pose) and np.array_equal(a.thrust_n, b.thrust_n)
    assert a.status == b.status
