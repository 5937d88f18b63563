"""Tests of the gait scheduler, the foot planner, the workspace checks and the whole pipeline.

Random cases are seeded; ``GAIT_TEST_CASES`` (default 4) sets how many. The hexagonal leg
layout below is a test fixture only: the robot model owns the real one.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import pytest

from gait.body_motion import TwistFilter, se2_compose, se2_step
from gait.config import CycloidConfig, GaitConfig, PlannerConfig, SmoothingConfig
from gait.cycloid import arch_profile
from gait.errors import GaitLimitError, GaitStateError, GaitTimeError, GaitWorkspaceError
from gait.footholds import FootPlanner, foot_poses, make_planner
from gait.patterns import GaitPattern, make_gait, speed_for_stride, stride_for_speed
from gait.scheduler import GaitMode, GaitScheduler
from gait.smoothing import FootSmoother
from gait.validation import WalkCommand, WorkspaceGuard, apply_command, validate_plan
from legs.config import DEFAULT_LEG
from legs.errors import ConfigError, WorkspaceError

N_CASES = int(os.environ.get("GAIT_TEST_CASES", "4"))
Z0 = -DEFAULT_LEG.joint_plane_height_m
SWING_S = 3.0
GAITS = ("tripod", "ripple", "wave")
MIN_STANCE = {"tripod": 3, "ripple": 4, "wave": 5}


def hex_layout(n_legs: int = 6, radius_m: float = 0.9) -> np.ndarray:
    """Test fixture: leg bases on a circle, leg 0 front-left, counter-clockwise ``(n_legs, 3)``."""
    ang = math.pi / n_legs + 2.0 * math.pi * np.arange(n_legs) / n_legs
    return np.column_stack([radius_m * np.cos(ang), radius_m * np.sin(ang), np.zeros(n_legs)])


def paper_speed(gait: str, n_legs: int = 6) -> float:
    """Body speed at which the paper's 0.32 m arch is the stride over the ground."""
    return speed_for_stride(0.32, SWING_S, make_gait(gait, n_legs).duty_factor)


def ramp_body_x_m(t_s: np.ndarray, speed_mps: float, ramp_s: float) -> np.ndarray:
    """Body x (m) at ``t_s`` when the twist blends from rest to ``speed_mps`` at t = 0 (quintic, ``ramp_s``).

    The speed is v q(u), q = 10u^3 - 15u^4 + 6u^5, u = t / ramp_s; its integral is
    v ramp_s (2.5u^4 - 3u^5 + u^6) over the ramp, then v (t - ramp_s / 2).
    """
    u = np.clip(t_s / ramp_s, 0.0, 1.0)
    return np.where(t_s < ramp_s, speed_mps * ramp_s * u**4 * (2.5 - 3.0 * u + u * u),
                    speed_mps * (t_s - 0.5 * ramp_s))


def forward_walk_reach_m(stride_m: float, gait: str = "tripod") -> float:
    """Largest leg-frame foot offset from the hip in a straight walk from rest, from the arch formula.

    In the leg frame a swing foot is at (lift-off point) + D c(tau) - (body advance), c the
    cycloid's horizontal progress. Two swings bound it:

    * steady walking: from -beta S / 2 to +beta S / 2 with D = S while the body advances
      (1 - beta) S tau: the foot overshoots beta S / 2 (it keeps moving back after lift-off
      and before touchdown);
    * the first swing, from under the hip at t = 0 during the twist ramp: its foothold is
      under the hip at mid-stance, D = x_body(T_swing + beta T_cycle / 2), while the body
      still lags behind its ramp.
    """
    beta = make_gait(gait, 6).duty_factor
    v = speed_for_stride(stride_m, SWING_S, beta)
    ramp = PlannerConfig().twist_ramp_s
    tau = np.linspace(0.0, 1.0, 30001)
    c = arch_profile(tau, SWING_S, jerk=False).c
    steady = -0.5 * beta * stride_m + stride_m * c - (1.0 - beta) * stride_m * tau
    t_mid = SWING_S + 0.5 * beta * SWING_S / (1.0 - beta)
    first = ramp_body_x_m(np.array(t_mid), v, ramp) * c - ramp_body_x_m(tau * SWING_S, v, ramp)
    return float(max(np.max(np.abs(steady)), np.max(np.abs(first))))


def sampled_peak_tolerance_m(peak_acceleration_mps2: float, sample_period_s: float) -> float:
    """How far a sampled peak of the reach may sit from the continuous one (m).

    Samples dt apart miss a smooth maximum by at most max|x''| dt^2 / 8 (the peak lies within
    dt / 2 of a sample, where x' = 0); the planner's midpoint-rule integration of the body
    pose and of the foothold prediction (steps of 0.02 s or the sample period over the 3 s
    ramp) adds below 1e-5 m.
    """
    return peak_acceleration_mps2 * sample_period_s**2 / 8.0 + 1e-5


@dataclass
class Run:
    """Samples of a nominal planner run (one row per sample)."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    swing: np.ndarray
    swing_phase: np.ndarray
    modes: list
    gaits: list
    body: np.ndarray
    world: np.ndarray
    planner: FootPlanner


def world_feet(positions_m: np.ndarray, body_pose: np.ndarray, bases: np.ndarray) -> np.ndarray:
    """World xy ``(n_legs, 2)`` of leg-frame foot positions for a body pose [x, y, yaw]."""
    fb = positions_m[:, :2] + bases[:, :2]
    c, s = math.cos(body_pose[2]), math.sin(body_pose[2])
    return np.column_stack([body_pose[0] + c * fb[:, 0] - s * fb[:, 1], body_pose[1] + s * fb[:, 0] + c * fb[:, 1]])


def run_planner(commands: list[WalkCommand], gait: str = "tripod", dt_s: float = 0.01, n_legs: int = 6,
                config: GaitConfig | None = None, settle_s: float = 60.0, radius_m: float = 0.9) -> Run:
    """Run the nominal planner from a reset at 0 until standing after the last command."""
    cfg = config if config is not None else GaitConfig(gait=gait)
    bases = hex_layout(n_legs, radius_m)
    planner = make_planner(cfg, bases)
    cmds = sorted(commands, key=lambda c: c.t_s)
    rows: dict[str, list] = {k: [] for k in ("t", "pos", "vel", "acc", "swing", "sp", "mode", "gait", "body", "world")}

    def record(t: float, tg: object) -> None:
        rows["t"].append(t)
        rows["pos"].append(tg.positions_m.copy())
        rows["vel"].append(tg.velocities_mps.copy())
        rows["acc"].append(tg.accelerations_mps2.copy())
        rows["swing"].append(tg.phase.in_swing.copy())
        rows["sp"].append(tg.phase.swing_phase.copy())
        rows["mode"].append(tg.phase.mode)
        rows["gait"].append(tg.phase.gait)
        rows["body"].append(tg.body_pose.copy())
        rows["world"].append(world_feet(tg.positions_m, tg.body_pose, bases))

    record(0.0, planner.reset(0.0))
    k, ci = 0, 0
    while True:
        k += 1
        t = k * dt_s
        while ci < len(cmds) and cmds[ci].t_s <= t + 1e-12:
            apply_command(planner, cmds[ci])
            ci += 1
        tg = planner.update(t)
        record(t, tg)
        if ci >= len(cmds) and tg.phase.mode is GaitMode.STANDING and t > cmds[-1].t_s + 1.0:
            break
        assert t < cmds[-1].t_s + settle_s, "did not stand again"
    arr = {k: np.array(v) for k, v in rows.items() if k not in ("mode", "gait")}
    return Run(arr["t"], arr["pos"], arr["vel"], arr["acc"], arr["swing"], arr["sp"], rows["mode"], rows["gait"],
               arr["body"], arr["world"], planner)


EPS_P = 1e-14
"""Bound on the rounding error of one position sample (m); see tests/test_gait_cycloid.py."""


def assert_within_limits(positions: np.ndarray, dt_s: float, config: SmoothingConfig) -> None:
    """k-th finite differences of ``(m, n_legs, 3)`` within the limits + 1e-9 relative + 2^k EPS_P / dt^k.

    The references are one C^2 piecewise polynomial with bounded jerk, so each finite
    difference is an average of the true derivative; only rounding adds to the bound.
    """
    for order, lim in ((1, config.max_velocity_mps), (2, config.max_acceleration_mps2), (3, config.max_jerk_mps3)):
        peak = (np.abs(np.diff(positions, order, axis=0)) / dt_s ** order).max(axis=(0, 1))
        for k in range(3):
            assert peak[k] <= lim[k] * (1 + 1e-9) + (2 ** order) * EPS_P / dt_s ** order, (order, k, peak[k])


def assert_continuous(run: Run, dt_s: float) -> None:
    """Max jump between samples bounded by (max |v| + max |a| dt) dt, the mean-value bound."""
    jump = np.abs(np.diff(run.pos, axis=0)).max(axis=(0, 1))
    v_max = np.abs(run.vel).max(axis=(0, 1))
    a_max = np.abs(run.acc).max(axis=(0, 1))
    assert np.all(jump <= (v_max + a_max * dt_s) * dt_s + 1e-12), (jump, v_max)


def assert_no_slip(run: Run) -> None:
    """Stance feet keep their world position (they stand on the ground while the body moves)."""
    still = ~run.swing[1:] & ~run.swing[:-1]
    moved = np.linalg.norm(run.world[1:] - run.world[:-1], axis=2)
    assert moved[still].max() < 1e-9


def assert_derivatives_consistent(run: Run, dt_s: float) -> None:
    """Velocities and accelerations are the time derivatives of the positions (trapezoid rule)."""
    dv = np.diff(run.pos, axis=0) / dt_s - 0.5 * (run.vel[1:] + run.vel[:-1])
    da = np.diff(run.vel, axis=0) / dt_s - 0.5 * (run.acc[1:] + run.acc[:-1])
    jerk = np.abs(np.diff(run.acc, axis=0)).max() / dt_s
    assert np.abs(dv).max() <= jerk * dt_s ** 2 + 1e-9
    assert np.abs(da).max() <= jerk * dt_s + 1e-9


def assert_ends_under_the_hips(run: Run) -> None:
    tol = run.planner.config.stop_tolerance_m
    assert run.modes[-1] is GaitMode.STANDING
    assert np.abs(run.pos[-1][:, :2]).max() <= tol
    np.testing.assert_allclose(run.pos[-1][:, 2], Z0, atol=1e-12)
    np.testing.assert_allclose(run.vel[-1], 0.0, atol=1e-12)


# ------------------------------------------------------------------------------------------
# Gait tables
def test_gait_tables_for_six_legs() -> None:
    tri, rip, wav = (make_gait(g, 6) for g in GAITS)
    assert tri.lift_off_phases == (0.0, 0.5, 0.0, 0.5, 0.0, 0.5) and tri.duty_factor == 0.5
    np.testing.assert_allclose(rip.lift_off_phases, [2 / 3, 1 / 3, 0.0, 0.5, 5 / 6, 1 / 6])
    assert rip.duty_factor == pytest.approx(2 / 3)
    np.testing.assert_allclose(wav.lift_off_phases, [2 / 6, 1 / 6, 0.0, 3 / 6, 4 / 6, 5 / 6])
    assert wav.duty_factor == pytest.approx(5 / 6)


@pytest.mark.parametrize("n_legs", [4, 6, 8])
def test_named_gaits_generalise_to_n_legs(n_legs: int) -> None:
    half = n_legs // 2
    left = set(range(half))
    for gait, swinging in (("tripod", n_legs // 2), ("ripple", 2), ("wave", 1)):
        pattern = make_gait(gait, n_legs)
        for ph in np.linspace(0.0, 1.0, 97, endpoint=False) + 1e-4:
            legs = set(np.flatnonzero(pattern.in_swing_at(ph)).tolist())
            assert len(legs) == swinging, (gait, ph, legs)
            if gait == "ripple":  # one per side
                assert len(legs & left) == 1
    tripod = make_gait("tripod", n_legs).in_swing_at(0.25)
    assert not np.any(tripod[:-1] & tripod[1:]) and not (tripod[0] and tripod[-1])  # neighbours alternate


def test_make_gait_and_pattern_reject_bad_input() -> None:
    with pytest.raises(ConfigError, match=r"named gaits need an even n_legs >= 4, got 5"):
        make_gait("tripod", 5)
    with pytest.raises(ConfigError, match=r"gait must be one of"):
        make_gait("trot", 6)
    with pytest.raises(ConfigError, match=r"lift_off_phases\[1\] must be a number in \[0, 1\), got 1\.0"):
        GaitPattern("custom", (0.0, 1.0), 0.5)
    with pytest.raises(ConfigError, match=r"duty_factor must be a number in \(0, 1\), got 1\.0"):
        GaitPattern("custom", (0.0, 0.5), 1.0)
    with pytest.raises(ConfigError, match=r"gait 'custom' has 2 legs, the robot 6"):
        GaitScheduler(GaitPattern("custom", (0.0, 0.5), 0.5), 6, 6.0)


def test_speed_formula() -> None:
    # tripod with the paper's arch: one 0.32 m stride per 6 s cycle
    assert speed_for_stride(0.32, 3.0, 0.5) == pytest.approx(0.32 / 6.0)
    assert stride_for_speed(0.32 / 6.0, 3.0, 0.5) == pytest.approx(0.32)
    assert speed_for_stride(0.32, 3.0, 5 / 6) == pytest.approx(0.32 / 18.0)


# ------------------------------------------------------------------------------------------
# Scheduler
@pytest.mark.parametrize("gait", GAITS)
def test_swing_sets_follow_the_pattern_in_steady_walking(gait: str) -> None:
    sched = GaitScheduler.from_swing_duration(gait, 6, SWING_S)
    pattern = sched.pattern
    sched.reset(0.0)
    sched.start(0.0)
    dt = 0.01
    for k in range(1, int(round(3 * sched.cycle_s / dt))):
        t = k * dt
        phase = sched.update(t)
        assert phase.n_stance >= MIN_STANCE[gait]
        if t < sched.cycle_s:
            continue  # legs the pattern has mid-swing at start wait for their first lift-off
        ph = sched.pattern_phase(t)
        rel = np.mod(ph - np.asarray(pattern.lift_off_phases), 1.0)
        near_event = np.any(np.minimum(np.abs(rel), np.abs(rel - pattern.swing_fraction)) * sched.cycle_s < 1.5 * dt)
        if not near_event:
            np.testing.assert_array_equal(phase.in_swing, pattern.in_swing_at(ph))
        swing = phase.in_swing
        centred = np.mod(rel + 0.5, 1.0) - 0.5  # a lift-off exactly now reads 0, not 1
        expected = np.clip(centred / pattern.swing_fraction, 0.0, 1.0)
        np.testing.assert_allclose(phase.swing_phase[swing], expected[swing], atol=1e-9)
        assert np.all(phase.stance_phase[swing] == 0.0) and np.all(phase.swing_phase[~swing] == 0.0)
        assert np.all((phase.stance_phase >= 0.0) & (phase.stance_phase <= 1.0))


def test_tripod_groups_alternate() -> None:
    sched = GaitScheduler("tripod", 6, 6.0)
    sched.reset(0.0)
    sched.start(0.0)

    def at(t_s: float) -> object:
        while True:
            phase = sched.update(min(t_s, phase_t[0] + 0.5))
            phase_t[0] = phase.t_s
            if phase.t_s >= t_s:
                return phase

    phase_t = [0.0]
    assert at(1.0).in_swing.tolist() == [True, False, True, False, True, False]
    assert at(4.0).in_swing.tolist() == [False, True, False, True, False, True]
    phase = at(6.0)  # both events at 6.0: group B lands, then group A lifts
    assert phase.in_swing.tolist() == [True, False, True, False, True, False]
    assert phase.touched_down.tolist() == [False, True, False, True, False, True]
    assert phase.lifted_off.tolist() == [True, False, True, False, True, False]


def test_scheduler_lifecycle_errors() -> None:
    sched = GaitScheduler("tripod", 6, 6.0)
    with pytest.raises(GaitStateError, match=r"before reset"):
        sched.update(0.0)
    sched.reset(0.0)
    sched.start(0.0)
    with pytest.raises(GaitStateError, match=r"start at t=0\.0000 s: the scheduler is walking"):
        sched.start(0.0)
    sched.update(0.5)
    with pytest.raises(GaitTimeError, match=r"went backwards"):
        sched.update(0.4)
    with pytest.raises(GaitTimeError, match=r"exceeds max_step_s=0\.75"):
        sched.update(2.0)
    sched.stop(0.5)
    with pytest.raises(GaitStateError, match=r"is stopping"):
        sched.switch_gait(0.5, "wave")
    with pytest.raises(ConfigError, match=r"lift_off_mask must have shape \(6,\)"):
        sched.update(0.6, np.ones(3, dtype=bool))


def test_switch_while_standing_only_replaces_the_pattern() -> None:
    sched = GaitScheduler.from_swing_duration("tripod", 6, SWING_S)
    sched.reset(0.0)
    sched.switch_gait(0.0, "wave")
    assert sched.mode is GaitMode.STANDING and sched.pattern.name == "wave"
    assert sched.cycle_s == pytest.approx(18.0) and sched.swing_duration_s == pytest.approx(SWING_S)
    sched.stop(0.0)  # no-op while standing
    assert sched.mode is GaitMode.STANDING


# ------------------------------------------------------------------------------------------
# Planner kinematics
def test_straight_walk_speed_stride_and_centred_stance() -> None:
    v = paper_speed("tripod")
    run = run_planner([WalkCommand(0.0, "start", (v, 0.0, 0.0)), WalkCommand(30.0, "stop")])
    steady = (run.t > 12.0) & (run.t < 30.0)
    # body speed = stride / cycle: 0.32 m per 6 s cycle once the twist blend is over
    i0, i1 = np.searchsorted(run.t, [18.0, 24.0])
    assert run.body[i1, 0] - run.body[i0, 0] == pytest.approx(0.32, abs=1e-9)
    # stance centred under the hip: x from +beta S / 2 to -beta S / 2
    stance = ~run.swing[steady]
    xs = run.pos[steady][:, :, 0][stance]
    tol = v * 0.01 + 1e-9  # the samples nearest lift-off and touchdown are up to one step away
    assert xs.max() == pytest.approx(0.08, abs=tol) and xs.min() == pytest.approx(-0.08, abs=tol)
    # each steady swing covers the stride over the ground
    sw = run.swing
    for leg in range(6):
        lift = np.flatnonzero(~sw[:-1, leg] & sw[1:, leg])
        land = np.flatnonzero(sw[:-1, leg] & ~sw[1:, leg]) + 1
        for a in lift:
            b = land[land > a]
            if b.size and 12.0 < run.t[a] and run.t[b[0]] < 30.0:
                assert np.linalg.norm(run.world[b[0], leg] - run.world[a, leg]) == pytest.approx(0.32, abs=1e-6)
    np.testing.assert_allclose(run.pos[steady][:, :, 1], 0.0, atol=1e-12)
    assert run.pos[:, :, 2].max() == pytest.approx(Z0 + 0.08, abs=1e-9)
    assert_no_slip(run)
    assert_continuous(run, 0.01)
    assert_derivatives_consistent(run, 0.01)
    assert_ends_under_the_hips(run)


def test_turning_in_place_keeps_the_body_on_the_spot() -> None:
    omega = paper_speed("tripod") / 0.9  # hips move at the paper's speed on their 0.9 m circle
    run = run_planner([WalkCommand(0.0, "start", (0.0, 0.0, omega)), WalkCommand(24.0, "stop")])
    np.testing.assert_allclose(run.body[:, :2], 0.0, atol=1e-9)
    i0, i1 = np.searchsorted(run.t, [9.0, 15.0])
    assert run.body[i1, 2] - run.body[i0, 2] == pytest.approx(omega * 6.0, rel=1e-9)
    # stance arcs centred under the hips: at mid-stance the foot is at the hip
    steady = (run.t > 9.0) & (run.t < 24.0)
    for leg in range(6):
        stance = ~run.swing[:, leg] & steady
        r = np.hypot(run.pos[stance, leg, 0], run.pos[stance, leg, 1])
        assert r.min() < 1e-3  # the stance arc passes under the hip (half a sample step away at most)
    assert_no_slip(run)
    assert_continuous(run, 0.01)
    assert_derivatives_consistent(run, 0.01)
    assert_ends_under_the_hips(run)


def test_sideways_walk() -> None:
    v = paper_speed("tripod")
    run = run_planner([WalkCommand(0.0, "start", (0.0, v, 0.0)), WalkCommand(24.0, "stop")])
    np.testing.assert_allclose(run.pos[:, :, 0], 0.0, atol=1e-12)
    steady = (run.t > 12.0) & (run.t < 24.0)
    ys = run.pos[steady][:, :, 1][~run.swing[steady]]
    tol = v * 0.01 + 1e-9
    assert ys.max() == pytest.approx(0.08, abs=tol) and ys.min() == pytest.approx(-0.08, abs=tol)
    assert run.body[-1, 1] > 0.9 and abs(run.body[-1, 0]) < 1e-12
    assert_no_slip(run)
    assert_ends_under_the_hips(run)


@pytest.mark.parametrize("gait", GAITS)
def test_start_and_stop_are_continuous_and_keep_support(gait: str) -> None:
    v = paper_speed(gait)
    cycle = SWING_S / (1.0 - make_gait(gait, 6).duty_factor)
    run = run_planner([WalkCommand(0.0, "start", (v, 0.0, 0.01)), WalkCommand(1.3 * cycle, "stop")], gait=gait)
    n_stance = 6 - run.swing.sum(axis=1)
    assert n_stance.min() == MIN_STANCE[gait]
    assert_continuous(run, 0.01)
    assert_no_slip(run)
    assert_derivatives_consistent(run, 0.01)
    assert_ends_under_the_hips(run)


def test_gait_switches_while_walking_are_continuous() -> None:
    cmds = [WalkCommand(0.0, "start", (paper_speed("tripod"), 0.0, 0.0))]
    t = 10.3
    for gait in ("wave", "ripple", "tripod"):
        cmds += [WalkCommand(t, "switch", gait=gait), WalkCommand(t, "twist", (paper_speed(gait), 0.0, 0.0))]
        t += 22.0
    cmds.append(WalkCommand(t, "stop"))
    run = run_planner(cmds, dt_s=0.02)
    seen = [g for i, g in enumerate(run.gaits) if i == 0 or g != run.gaits[i - 1]]
    assert seen == ["tripod", "wave", "ripple", "tripod"]
    n_stance = 6 - run.swing.sum(axis=1)
    assert n_stance.min() >= 3
    for i in range(1, len(run.gaits)):
        if run.gaits[i] != run.gaits[i - 1]:
            # the new pattern starts at an instant with every foot on the ground
            assert n_stance[i - 1] == 6 or run.modes[i - 1] is GaitMode.SWITCHING
    # no lift-off while draining the old pattern
    switching = np.array([m is GaitMode.SWITCHING for m in run.modes])
    lifts = ~run.swing[:-1] & run.swing[1:]
    assert not np.any(lifts[switching[1:] & switching[:-1]])
    assert_continuous(run, 0.02)
    assert_no_slip(run)
    assert_derivatives_consistent(run, 0.02)
    assert_ends_under_the_hips(run)


def test_random_walks_seeded() -> None:
    rng = np.random.default_rng(2024)
    for _ in range(N_CASES):
        gait = GAITS[int(rng.integers(3))]
        v = paper_speed(gait)
        twist1 = (rng.uniform(-1, 1) * v, rng.uniform(-1, 1) * v * 0.6, rng.uniform(-1, 1) * 0.6 * v / 0.9)
        twist2 = (rng.uniform(-1, 1) * v * 0.6, rng.uniform(-1, 1) * v, rng.uniform(-1, 1) * 0.6 * v / 0.9)
        t1, t2 = rng.uniform(0, 2), rng.uniform(4, 8)
        cmds = [WalkCommand(t1, "start", twist1), WalkCommand(t1 + t2, "twist", twist2),
                WalkCommand(t1 + 2 * t2, "stop")]
        run = run_planner(cmds, gait=gait, dt_s=0.02)
        assert_continuous(run, 0.02)
        assert_no_slip(run)
        assert_derivatives_consistent(run, 0.02)
        assert_ends_under_the_hips(run)
        assert (6 - run.swing.sum(axis=1)).min() >= MIN_STANCE[gait]
        report = validate_plan(cmds, hex_layout(), GaitConfig(gait=gait), sample_period_s=0.1)
        assert report.ended_standing and report.min_stance_legs >= MIN_STANCE[gait]


def test_planner_is_deterministic() -> None:
    cmds = [WalkCommand(0.5, "start", (0.04, 0.01, 0.02)), WalkCommand(7.0, "stop")]
    a, b = run_planner(cmds), run_planner(cmds)
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.body, b.body)


@pytest.mark.parametrize(("n_legs", "radius_m"), [(4, 0.9), (8, 1.3)])
def test_other_leg_counts(n_legs: int, radius_m: float) -> None:
    v = paper_speed("tripod", n_legs)
    cmds = [WalkCommand(0.0, "start", (v, 0.0, 0.0)), WalkCommand(15.0, "stop")]
    run = run_planner(cmds, n_legs=n_legs, radius_m=radius_m)
    assert (n_legs - run.swing.sum(axis=1)).min() == n_legs // 2
    assert_continuous(run, 0.01)
    assert_no_slip(run)
    assert_ends_under_the_hips(run)
    report = validate_plan(cmds, hex_layout(n_legs, radius_m), sample_period_s=0.02)
    assert report.ended_standing


def test_planner_lifecycle_and_input_errors() -> None:
    planner = make_planner(GaitConfig(), hex_layout())
    with pytest.raises(GaitStateError, match=r"before reset"):
        planner.update(0.0)
    planner.reset(0.0)
    with pytest.raises(ConfigError, match=r"commanded speed 2\.0000 m/s exceeds max_speed_mps=1\.0"):
        planner.start(0.0, (2.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match=r"yaw rate 3\.0000 rad/s exceeds max_yaw_rate_radps=1\.0"):
        planner.set_twist(0.0, (0.0, 0.0, 3.0))
    with pytest.raises(ConfigError, match=r"twist must be 3 finite numbers"):
        planner.set_twist(0.0, (0.0, float("nan"), 0.0))
    planner.start(0.0, (0.05, 0.0, 0.0))
    planner.update(0.5)
    planner.stop(0.5)
    with pytest.raises(GaitStateError, match=r"set_twist at t=0\.5000 s: stopping"):
        planner.set_twist(0.5, (0.01, 0.0, 0.0))
    with pytest.raises(GaitTimeError, match=r"went backwards"):
        planner.update(0.1)
    with pytest.raises(ConfigError, match=r"leg_bases_m must have shape \(n_legs, 3\)"):
        make_planner(GaitConfig(), np.zeros((6, 2)))
    with pytest.raises(ConfigError, match=r"leg_bases_m has 4 legs, the scheduler 6"):
        FootPlanner(GaitScheduler("tripod", 6, 6.0), hex_layout(4))
    with pytest.raises(ConfigError, match=r"action must be start, twist, switch or stop"):
        WalkCommand(0.0, "jump")
    with pytest.raises(ConfigError, match=r"switch needs a gait"):
        WalkCommand(0.0, "switch", gait="gallop")


def test_twist_filter_is_c2_and_se2_helpers_agree() -> None:
    tf = TwistFilter(3.0)
    tf.reset(0.0)
    tf.command_at(0.0, np.array([0.1, 0.0, 0.0]))
    tf.command_at(1.0, np.array([0.0, 0.05, 0.2]))  # mid-blend: continuous value, rate and second rate
    before = tf.evaluate(1.0 - 1e-9)
    after = tf.evaluate(1.0)
    for x, y in zip(before, after, strict=True):
        np.testing.assert_allclose(x, y, atol=1e-6)
    np.testing.assert_allclose(tf.evaluate(4.0)[0], [0.0, 0.05, 0.2])
    np.testing.assert_allclose(tf.values(np.array([0.5, 4.5])), [tf.evaluate(0.5)[0], tf.evaluate(4.5)[0]])
    tf.reset(0.0)
    tf.command_at(0.0, np.array([0.3, 0.0, 0.0]))
    peak = max(abs(tf.evaluate(t)[1][0]) for t in np.linspace(0, 3, 301))
    assert peak == pytest.approx(1.875 * 0.3 / 3.0, rel=1e-6)
    twists = np.random.default_rng(3).uniform(-0.5, 0.5, (20, 3))
    pose = np.array([0.1, -0.2, 0.3])
    seq = pose.copy()
    for w in twists:
        seq = se2_step(seq, w, 0.05)
    np.testing.assert_allclose(se2_compose(pose, twists, 0.05), seq, atol=1e-14)


# ------------------------------------------------------------------------------------------
# Workspace and limits
def test_validate_plan_accepts_the_papers_tripod() -> None:
    v = paper_speed("tripod")
    report = validate_plan([WalkCommand(0.0, "start", (v, 0.0, 0.0)), WalkCommand(20.0, "stop")], hex_layout(),
                           sample_period_s=0.02)
    assert report.ended_standing and report.min_stance_legs == 3
    # the first swing during the twist ramp overshoots most (0.1163 m; steady swings 0.1123 m, beyond beta S / 2)
    assert report.max_reach_m == pytest.approx(
        forward_walk_reach_m(0.32), abs=sampled_peak_tolerance_m(report.peak_acceleration_mps2[0], 0.02))
    assert report.peak_velocity_mps[0] == pytest.approx(3 * 0.32 / SWING_S - v, abs=1e-6)  # arch peak minus body
    limits = SmoothingConfig()
    assert np.all(report.peak_jerk_mps3 <= limits.max_jerk_mps3)
    assert report.final_body_pose[0] == pytest.approx(v * 20.0, abs=1e-6)


def test_a_stride_beyond_the_workspace_is_refused() -> None:
    v = speed_for_stride(1.4, SWING_S, 0.5)
    cmds = [WalkCommand(0.0, "start", (v, 0.0, 0.0)), WalkCommand(20.0, "stop")]
    pattern = (r"gait refused: leg \d leaves its workspace at t=\d+\.\d{4} s "
               r".*base joint angle 35\.\d+ deg exceeds base_cone_limit_deg=35\.0")
    with pytest.raises(GaitWorkspaceError, match=pattern) as info:
        validate_plan(cmds, hex_layout(), check_limits=False)
    err = info.value
    assert isinstance(err, WorkspaceError) and err.limit == "base_cone_limit_deg"
    assert 0 <= err.leg_index < 6 and err.leg_name == f"leg {err.leg_index}" and err.t_s > 0.0


def test_a_0p8m_stride_is_refused_by_the_jerk_limited_reference_limits() -> None:
    """0.8 m per step fits the workspace (reach 0.29 m) but needs 1.2 m/s^2 > max_acceleration_mps2."""
    v = speed_for_stride(0.8, SWING_S, 0.5)
    cmds = [WalkCommand(0.0, "start", (v, 0.0, 0.0)), WalkCommand(20.0, "stop")]
    with pytest.raises(GaitLimitError, match=r"gait refused: leg \d at t=\d+\.\d{4} s needs \|x\| 1\.\d+ above "
                                             r"max_acceleration_mps2=\(1\.0, 1\.0, 1\.0\)"):
        validate_plan(cmds, hex_layout())
    report = validate_plan(cmds, hex_layout(), check_limits=False, sample_period_s=0.05)
    assert report.max_reach_m == pytest.approx(
        forward_walk_reach_m(0.8), abs=sampled_peak_tolerance_m(report.peak_acceleration_mps2[0], 0.05))


def test_an_arch_too_high_for_the_stroke_is_refused() -> None:
    cfg = GaitConfig(arch=CycloidConfig(height_m=0.15))
    cmds = [WalkCommand(0.0, "start", (paper_speed("tripod"), 0.0, 0.0)), WalkCommand(6.0, "stop")]
    with pytest.raises(GaitWorkspaceError, match=r"leg \d .*below the stroke limit length_min_m=0\.85 m"):
        validate_plan(cmds, hex_layout(), cfg, check_limits=False)


def test_workspace_guard_names_leg_time_and_limit() -> None:
    guard = WorkspaceGuard(6)
    pos = np.tile([0.0, 0.0, Z0], (6, 1))
    guard.check(1.0, pos)
    pos[2] = [0.6, 0.0, Z0]
    with pytest.raises(GaitWorkspaceError, match=r"leg 2 leaves its workspace at t=1\.2500 s") as info:
        guard.check(1.25, pos)
    assert info.value.leg_index == 2 and info.value.t_s == 1.25 and info.value.limit == "base_cone_limit_deg"
    poses = foot_poses(pos)
    assert poses.shape == (6, 6) and np.all(poses[:, 3:] == 0.0)
    np.testing.assert_array_equal(poses[:, :3], pos)


# ------------------------------------------------------------------------------------------
# The whole pipeline: planner -> smoother, every reference within the limits
def run_pipeline(commands: list[WalkCommand], smoothing: SmoothingConfig, gait: str = "tripod",
                 settle_s: float = 60.0) -> tuple[np.ndarray, FootSmoother]:
    """Planner run ``lookahead_s`` ahead of the smoother, called only when a segment starts."""
    cfg = GaitConfig(gait=gait, smoothing=smoothing)
    bases = hex_layout()
    planner = make_planner(cfg, bases)
    smoother = FootSmoother(6, smoothing)
    guard = WorkspaceGuard(6)
    targets = planner.reset(0.0)
    refs = [smoother.reset(0.0, targets.positions_m).positions_m.copy()]
    cmds = sorted(commands, key=lambda c: c.t_s)
    dt, look = smoothing.control_period_s, smoother.lookahead_s
    k, ci = 0, 0
    while True:
        k += 1
        t = k * dt
        if smoother.needs_nominal:
            while ci < len(cmds) and cmds[ci].t_s <= t + look + 1e-12:
                apply_command(planner, cmds[ci])
                ci += 1
            targets = planner.update(t + look)
            out = smoother.update(t, targets.positions_m, targets.velocities_mps, targets.accelerations_mps2)
        else:
            out = smoother.update(t, None)
        if k % 50 == 0:
            guard.check(t, out.positions_m, "smoothed reference")
        refs.append(out.positions_m.copy())
        if ci >= len(cmds) and targets.phase.mode is GaitMode.STANDING and t > cmds[-1].t_s + 1.0:
            break
        assert t < cmds[-1].t_s + settle_s
    return np.array(refs), smoother


@pytest.mark.parametrize(("control_s", "ruckig_s"), [(4e-3, 4e-3), (5e-4, 2e-3)])
def test_pipeline_references_stay_within_limits_and_on_the_arch(control_s: float, ruckig_s: float) -> None:
    smoothing = SmoothingConfig(control_period_s=control_s, ruckig_period_s=ruckig_s)
    v = paper_speed("tripod")
    cmds = [WalkCommand(0.0, "start", (v, 0.0, 0.0)), WalkCommand(2.0, "twist", (0.6 * v, 0.3 * v, 0.02)),
            WalkCommand(3.5, "stop")]
    refs, smoother = run_pipeline(cmds, smoothing)
    assert_within_limits(refs, control_s, smoothing)
    # the nominal is feasible, so the jerk-limited reference is the nominal arch
    assert smoother.stats.max_deviation_m < 1e-6
    assert smoother.stats.fallbacks == 0


def test_pipeline_through_a_gait_switch() -> None:
    smoothing = SmoothingConfig(control_period_s=8e-3, ruckig_period_s=8e-3)
    cmds = [WalkCommand(0.0, "start", (paper_speed("tripod"), 0.0, 0.0)), WalkCommand(7.3, "switch", gait="ripple"),
            WalkCommand(7.3, "twist", (paper_speed("ripple"), 0.0, 0.0)), WalkCommand(20.0, "stop")]
    refs, smoother = run_pipeline(cmds, smoothing)
    assert_within_limits(refs, smoothing.control_period_s, smoothing)
    assert smoother.stats.max_deviation_m < 1e-6
    jump = np.abs(np.diff(refs, axis=0)).max(axis=(0, 1))
    assert np.all(jump <= np.asarray(smoothing.max_velocity_mps) * smoothing.control_period_s + 1e-12)


@pytest.mark.parametrize("gait", ["ripple", "wave"])
def test_every_gait_through_the_smoother(gait: str) -> None:
    """Ripple and wave start, walk and stop through the smoother at a coarse 10 ms rate."""
    smoothing = SmoothingConfig(control_period_s=1e-2, ruckig_period_s=1e-2)
    cycle = SWING_S / (1.0 - make_gait(gait, 6).duty_factor)
    cmds = [WalkCommand(0.0, "start", (paper_speed(gait), 0.0, 0.01)), WalkCommand(0.6 * cycle, "stop")]
    refs, smoother = run_pipeline(cmds, smoothing, gait=gait)
    assert_within_limits(refs, smoothing.control_period_s, smoothing)
    assert smoother.stats.max_deviation_m < 1e-6
    jump = np.abs(np.diff(refs, axis=0)).max(axis=(0, 1))
    assert np.all(jump <= np.asarray(smoothing.max_velocity_mps) * smoothing.control_period_s + 1e-12)


def test_yawed_leg_frames_see_the_same_feet() -> None:
    """Leg frames yawed about z (RobotConfig.hip_yaw_rad) get the same feet, rotated."""
    bases = hex_layout()
    yaw = np.linspace(-0.5, 0.7, 6)
    plain = make_planner(GaitConfig(), bases)
    yawed = make_planner(GaitConfig(), bases, leg_yaw_rad=yaw)
    for planner in (plain, yawed):
        planner.reset(0.0)
        planner.start(0.0, (0.04, 0.01, 0.02))
    c, s = np.cos(yaw), np.sin(yaw)
    for k in range(1, 801):
        a, b = plain.update(k * 0.01), yawed.update(k * 0.01)
        for arr_a, arr_b in ((a.positions_m, b.positions_m), (a.velocities_mps, b.velocities_mps),
                             (a.accelerations_mps2, b.accelerations_mps2)):
            back = np.column_stack([c * arr_b[:, 0] - s * arr_b[:, 1], s * arr_b[:, 0] + c * arr_b[:, 1]])
            np.testing.assert_allclose(back, arr_a[:, :2], atol=1e-12)
            np.testing.assert_array_equal(arr_b[:, 2], arr_a[:, 2])
    with pytest.raises(ConfigError, match=r"leg_yaw_rad must hold 6 finite angles"):
        make_planner(GaitConfig(), bases, leg_yaw_rad=[0.0, 1.0])
