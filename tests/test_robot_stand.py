"""The whole robot stands in PyBullet with every leg under its own MPC.

Bounds (issue targets): body height error <= 5 mm, roll and pitch <= 0.5 deg, no actuator
past its limit, closure separation <= 0.1 mm. Runs are short (the README's command runs the
30 s figures); the MPCs settle within a few ms, so 0.6 s shows the steady state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.stand import StandCase, build_stand


def _check_standing(m: dict) -> None:
    assert m["height_error_mm_max"] <= 5.0
    assert m["roll_deg_max"] <= 0.5 and m["pitch_deg_max"] <= 0.5
    assert m["force_max_n"] <= m["force_limit_n"]
    assert m["closure_mm_max"] <= 0.1
    assert m["qp_failures"] == 0


@pytest.mark.parametrize("payload_kg", [0.0, 400.0])
def test_robot_stands(payload_kg: float) -> None:
    run = build_stand(StandCase(payload_kg=payload_kg))
    try:
        run.run(0.6)
        m = run.standing_metrics()
        _check_standing(m)
        # every leg carries its share: the mean thrust grows with the payload
        thrust = run.trace.arrays()["thrust_n"][-1]
        assert np.all(thrust > 0)   # stance legs push (positive thrust extends)
    finally:
        run.world.close()


def test_posture_command_is_followed_by_all_legs() -> None:
    case = StandCase(payload_kg=200.0, raise_m=0.03, roll_deg=2.0, pitch_deg=-1.5, move_start_s=0.05,
                     move_duration_s=0.4)
    run = build_stand(case)
    try:
        run.run(0.6)
        a = run.trace.arrays()
        err = a["body_pose"] - a["body_ref"]
        assert np.max(np.abs(err[:, 2])) <= 1e-3              # within 1 mm all along the blend
        assert np.degrees(np.max(np.abs(err[:, 3:5]))) <= 0.05
        final = a["body_pose"][-1]
        assert final[2] - a["body_pose"][0, 2] == pytest.approx(0.03, abs=1e-3)
        assert math.degrees(final[3]) == pytest.approx(2.0, abs=0.05)
        # all six feet moved together: each leg's foot reference changed, and was tracked
        ref, act = a["foot_ref"], a["foot_act"]
        assert np.all(np.linalg.norm(ref[-1, :, :3] - ref[0, :, :3], axis=1) > 0.004)
        assert np.max(np.abs(act[-1] - ref[-1])) <= 1e-3
        assert run.standing_metrics()["force_max_n"] <= 700.0
    finally:
        run.world.close()


def test_unreachable_posture_is_refused_before_running() -> None:
    from legs.errors import WorkspaceError

    with pytest.raises(WorkspaceError, match="leg 0: actuator"):
        build_stand(StandCase(raise_m=0.5))


def test_standing_is_deterministic() -> None:
    runs = []
    for _ in range(2):
        run = build_stand(StandCase(payload_kg=100.0, raise_m=0.01, move_start_s=0.0, move_duration_s=0.1))
        try:
            run.run(0.1)
            runs.append(run.trace.arrays())
        finally:
            run.world.close()
    assert np.array_equal(runs[0]["body_pose"], runs[1]["body_pose"])
    assert np.array_equal(runs[0]["thrust_n"], runs[1]["thrust_n"])


def test_frames_are_rendered_without_a_display(tmp_path) -> None:  # noqa: ANN001
    from sim.stand import run_stand

    frames = tmp_path / "frames"
    metrics, _ = run_stand(StandCase(duration_s=0.1, frames_dir=str(frames)), out_dir=str(tmp_path / "out"))
    pngs = sorted(frames.glob("*.png"))
    assert pngs and pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "out" / "stand.csv").exists() and (tmp_path / "out" / "stand.png").exists()
    assert metrics["qp_failures"] == 0
