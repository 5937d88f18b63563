"""Tests of the foot arch (gait.cycloid), the gait configuration and the Ruckig smoother.

Random cases are seeded; ``GAIT_TEST_CASES`` (default 4) sets how many.

Finite-difference tolerance: the smoother's references are samples of one C^2 piecewise
polynomial whose jerk is bounded, so the k-th difference over k periods divided by dt^k is a
weighted *average* of the k-th derivative and obeys the same bound exactly. Only rounding
adds to it: with EPS_P a bound on the rounding error of one position sample (positions are
about 1 m, float64 spacing 1.1e-16 m, a few dozen operations per Ruckig sample, so 1e-14 m
is generous), the k-th difference is off by at most 2^k EPS_P / dt^k (6.4e-4 m/s^3 for the
jerk at dt = 0.5 ms); a relative 1e-9 covers Ruckig's own limit arithmetic.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from ruckig import Result, RuckigError

from gait.config import CycloidConfig, GaitConfig, PlannerConfig, SmoothingConfig
from gait.cycloid import CycloidArch, arch_profile
from gait.errors import GaitStateError, GaitTimeError, SmoothingError
from gait.smoothing import FootSmoother, clip_target_state
from legs.errors import ConfigError, NonFiniteInputError

N_CASES = int(os.environ.get("GAIT_TEST_CASES", "4"))
EPS_P = 1e-14
"""Bound on the rounding error of one position sample (m), see the module docstring."""


def fd_tolerance(order: int, dt_s: float, limit: float) -> float:
    """Allowed excess of the order-th finite difference over its limit (see module docstring)."""
    return 1e-9 * limit + (2 ** order) * EPS_P / dt_s ** order


def assert_within_limits(positions: np.ndarray, dt_s: float, config: SmoothingConfig) -> None:
    """Finite differences of positions ``(m, n_legs, 3)`` within the configured limits."""
    for order, lim in ((1, config.max_velocity_mps), (2, config.max_acceleration_mps2), (3, config.max_jerk_mps3)):
        fd = np.abs(np.diff(positions, order, axis=0)) / dt_s ** order
        peak = fd.max(axis=(0, 1))
        for k in range(3):
            assert peak[k] <= lim[k] + fd_tolerance(order, dt_s, lim[k]), (order, k, peak[k], lim[k])


# ------------------------------------------------------------------------------------------
# Configuration
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"stride_m": -0.1}, r"stride_m must be >= 0, got -0\.1"),
        ({"height_m": 0.0}, r"height_m must be > 0, got 0\.0"),
        ({"duration_s": float("nan")}, r"duration_s must be a finite number, got nan"),
        ({"heading_rad": "north"}, r"heading_rad must be a finite number, got 'north'"),
        ({"height_m": True}, r"height_m must be a finite number, got True"),
    ],
)
def test_cycloid_config_rejects_bad_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        CycloidConfig(**kwargs)


def test_cycloid_config_defaults_are_the_papers_arch() -> None:
    cfg = CycloidConfig()
    assert (cfg.stride_m, cfg.height_m, cfg.duration_s, cfg.heading_rad) == (0.32, 0.08, 3.0, 0.0)


def test_from_mapping_rejects_unknown_keys() -> None:
    with pytest.raises(ConfigError, match=r"unknown cycloid config keys \['width_m'\]"):
        CycloidConfig.from_mapping({"width_m": 0.3})
    with pytest.raises(ConfigError, match=r"unknown smoothing config keys \['max_snap'\]"):
        SmoothingConfig.from_mapping({"max_snap": 1.0})
    with pytest.raises(ConfigError, match=r"unknown planner config keys"):
        PlannerConfig.from_mapping({"ramp": 1.0})
    with pytest.raises(ConfigError, match=r"unknown gait config keys \['speed'\]"):
        GaitConfig.from_mapping({"speed": 1.0})
    with pytest.raises(ConfigError, match=r"unknown cycloid config keys"):
        GaitConfig.from_mapping({"arch": {"stride": 0.3}})


def test_from_mapping_builds_nested_config() -> None:
    cfg = GaitConfig.from_mapping({
        "gait": "wave",
        "arch": {"stride_m": 0.2, "height_m": 0.05},
        "smoothing": {"max_jerk_mps3": [3.0, 3.0, 2.0], "control_period_s": 0.002, "ruckig_period_s": 0.004},
        "planner": {"twist_ramp_s": 2.0},
    })
    assert cfg.gait == "wave" and cfg.arch.stride_m == 0.2 and cfg.arch.duration_s == 3.0
    assert cfg.smoothing.max_jerk_mps3 == (3.0, 3.0, 2.0) and cfg.smoothing.ticks_per_segment == 2
    assert cfg.planner.twist_ramp_s == 2.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_velocity_mps": (0.5, 0.5)}, r"max_velocity_mps must be a tuple of 3 numbers"),
        ({"max_jerk_mps3": (1.0, -1.0, 1.0)}, r"max_jerk_mps3\[1\] must be > 0, got -1\.0"),
        ({"ruckig_period_s": 7e-4}, r"ruckig_period_s \(0\.0007\) must be an integer multiple"),
        ({"ruckig_period_s": 2.5e-4}, r"integer multiple >= 1"),
    ],
)
def test_smoothing_config_rejects_bad_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        SmoothingConfig(**kwargs)


def test_gait_config_rejects_unknown_gait() -> None:
    with pytest.raises(ConfigError, match=r"gait must be one of \('tripod', 'ripple', 'wave'\), got 'gallop'"):
        GaitConfig(gait="gallop")


# ------------------------------------------------------------------------------------------
# Arch
def paper_arch() -> CycloidArch:
    return CycloidArch.from_config(CycloidConfig())


def test_arch_endpoints_and_apex() -> None:
    arch = paper_arch()
    np.testing.assert_allclose(arch.position(0.0), [0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(arch.position(3.0), [0.32, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(arch.position(1.5), [0.16, 0.0, 0.08], atol=1e-15)
    t = np.linspace(0.0, 3.0, 3001)
    z = arch.position(t)[:, 2]
    assert z.max() == pytest.approx(0.08, abs=1e-15) and z.min() >= 0.0
    assert t[np.argmax(z)] == pytest.approx(1.5)


def test_arch_is_symmetric() -> None:
    arch = paper_arch()
    t = np.linspace(0.0, 3.0, 601)
    p, p_rev = arch.position(t), arch.position(3.0 - t)
    np.testing.assert_allclose(p[:, 0] + p_rev[:, 0], 0.32, atol=1e-14)
    np.testing.assert_allclose(p[:, 2], p_rev[:, 2], atol=1e-14)
    np.testing.assert_allclose(arch.velocity(t), arch.velocity(3.0 - t) * [1.0, 1.0, -1.0], atol=1e-14)


def test_arch_starts_and_ends_at_rest() -> None:
    arch = paper_arch()
    for t in (0.0, 3.0):
        np.testing.assert_allclose(arch.velocity(t), 0.0, atol=1e-15)
        np.testing.assert_allclose(arch.acceleration(t), 0.0, atol=1e-15)
        np.testing.assert_allclose(arch.jerk(t), 0.0, atol=1e-13)
    # and rests outside [0, T]
    np.testing.assert_allclose(arch.position([-1.0, 5.0]), [[0.0, 0.0, 0.0], [0.32, 0.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(arch.velocity([-1.0, 5.0]), 0.0, atol=1e-15)
    # near the ends the height grows as 9 pi^2 H tau^4: zero jerk, continuous
    tau = 1e-3
    assert arch.position(tau * 3.0)[2] == pytest.approx(9 * math.pi ** 2 * 0.08 * tau ** 4, rel=1e-4)


def test_plain_cycloid_would_jump_in_vertical_acceleration() -> None:
    """The reason for the cubic phase: the plain cycloid has z'' = 2 pi^2 H / T^2 at lift-off."""
    h, t_arch = 0.08, 3.0
    plain_z_acc_at_lift_off = h * 2.0 * math.pi ** 2 / t_arch ** 2
    assert plain_z_acc_at_lift_off == pytest.approx(0.1755, abs=1e-4)
    assert paper_arch().acceleration(0.0)[2] == 0.0


def test_arch_derivatives_match_finite_differences() -> None:
    """Central differences agree with the analytic derivatives to their truncation error.

    The error is dt^2 / 6 times the next derivative, bounded here by 10 (dt w)^2 max|derivative|
    with w = 2 pi / T.

    Samples within two steps of lift-off and touchdown are left out: there the next higher
    derivative jumps (snap of the height is 216 pi^2 H / T^4 at 0+ and 0 before), which a
    central difference smears over one step.
    """
    rng = np.random.default_rng(11)
    for _ in range(N_CASES):
        disp = rng.uniform(-0.5, 0.5, 3)
        arch = CycloidArch(disp, rng.uniform(0.02, 0.15), rng.uniform(0.5, 4.0), start_m=rng.uniform(-1, 1, 3))
        t = np.linspace(-0.1, arch.duration_s + 0.1, 40001)
        dt = t[1] - t[0]
        p, v, a = arch.state(t)
        j = arch.jerk(t)
        np.testing.assert_allclose(p, arch.position(t))
        keep = (np.abs(t[1:-1]) > 2 * dt) & (np.abs(t[1:-1] - arch.duration_s) > 2 * dt)
        w = 2 * math.pi / arch.duration_s
        for lo, hi in ((p, v), (v, a), (a, j)):
            central = (lo[2:] - lo[:-2]) / (2 * dt)
            # truncation dt^2 / 6 |next derivative|, and |next derivative| <~ w^2 |hi| for this arch
            assert np.abs(central - hi[1:-1])[keep].max() <= 10.0 * (dt * w) ** 2 * np.abs(hi).max() + 1e-12


def test_arch_peaks_match_the_documented_table() -> None:
    arch = paper_arch()
    t = np.linspace(0.0, 3.0, 30001)
    _, v, a = arch.state(t)
    j = arch.jerk(t)
    np.testing.assert_allclose(np.abs(v).max(axis=0)[[0, 2]], [0.3200, 0.1122], atol=1e-4)
    np.testing.assert_allclose(np.abs(a).max(axis=0)[[0, 2]], [0.4863, 0.3948], atol=1e-4)
    np.testing.assert_allclose(np.abs(j).max(axis=0)[[0, 2]], [1.8636, 1.1885], atol=1e-4)
    assert arch.peak_horizontal_speed_mps == pytest.approx(3 * 0.32 / 3.0)
    assert np.abs(v[:, 0]).max() == pytest.approx(arch.peak_horizontal_speed_mps, rel=1e-8)


def test_arch_direction_and_shapes() -> None:
    side = CycloidArch.from_config(CycloidConfig(heading_rad=math.pi / 2))
    np.testing.assert_allclose(side.position(3.0), [0.0, 0.32, 0.0], atol=1e-15)
    diag = CycloidArch.along((3.0, 4.0), 0.5, 0.08, 3.0)
    np.testing.assert_allclose(diag.position(3.0), [0.3, 0.4, 0.0], atol=1e-15)
    assert diag.position(1.0).shape == (3,)
    assert diag.position(np.zeros(7)).shape == (7, 3)
    assert diag.acceleration(np.zeros((2, 5))).shape == (2, 5, 3)
    prof = arch_profile(np.array([0.0, 0.5, 1.0]), 2.0)
    np.testing.assert_allclose(prof.c, [0.0, 0.5, 1.0], atol=1e-15)
    np.testing.assert_allclose(prof.b, [0.0, 1.0, 0.0], atol=1e-15)


def test_arch_rejects_bad_input() -> None:
    with pytest.raises(ConfigError, match=r"direction_xy must be a finite non-zero 2-vector"):
        CycloidArch.along((0.0, 0.0), 0.3, 0.08, 3.0)
    with pytest.raises(ConfigError, match=r"height_m must be a finite number > 0, got -0\.1"):
        CycloidArch((0.3, 0.0, 0.0), -0.1, 3.0)
    with pytest.raises(ConfigError, match=r"displacement_m must be 3 finite numbers"):
        CycloidArch((0.3, float("inf"), 0.0), 0.1, 3.0)
    with pytest.raises(NonFiniteInputError, match=r"arch time t_s"):
        paper_arch().position(float("nan"))


# ------------------------------------------------------------------------------------------
# Smoother
def smooth_arch(config: SmoothingConfig, offset_s: float = 0.2, length_s: float = 3.4,
                arch: CycloidArch | None = None) -> tuple[np.ndarray, np.ndarray, FootSmoother]:
    """Smooth one foot along an arch starting at ``offset_s``; returns (reference, nominal, smoother)."""
    arch = arch if arch is not None else paper_arch()
    sm = FootSmoother(1, config)
    dt = config.control_period_s
    n = int(round(length_s / dt))
    times = np.arange(1, n + 1) * dt
    nom_p, nom_v, nom_a = arch.state(times - offset_s + sm.lookahead_s)
    sm.reset(0.0, arch.position(-offset_s)[None])
    ref = np.empty((n + 1, 1, 3))
    ref[0] = arch.position(-offset_s)
    for k in range(n):
        out = sm.update(times[k], nom_p[k][None], nom_v[k][None], nom_a[k][None])
        ref[k + 1] = out.positions_m
    nominal = np.concatenate([arch.position(-offset_s)[None], arch.position(times - offset_s)])[:, None, :]
    return ref, nominal, sm


def test_smoother_passes_the_papers_arch_unchanged_at_0p5ms() -> None:
    cfg = SmoothingConfig()
    ref, nominal, sm = smooth_arch(cfg)
    deviation = np.linalg.norm(ref - nominal, axis=2).max()
    assert deviation < 1e-9  # measured 1.2e-11 m; the target was 2 mm
    assert sm.stats.max_deviation_m == pytest.approx(deviation, abs=1e-12)
    assert sm.stats.limited_segments == 0 and sm.stats.fallbacks == 0 and sm.stats.clipped_targets == 0
    assert_within_limits(ref, cfg.control_period_s, cfg)


@pytest.mark.parametrize(("control_s", "ruckig_s"), [(5e-4, 2e-3), (2e-3, 2e-3), (1e-3, 5e-3)])
def test_smoother_runs_coarser_and_interpolates(control_s: float, ruckig_s: float) -> None:
    cfg = SmoothingConfig(control_period_s=control_s, ruckig_period_s=ruckig_s)
    ref, nominal, sm = smooth_arch(cfg)
    assert sm.lookahead_s == pytest.approx(ruckig_s - control_s)
    assert np.linalg.norm(ref - nominal, axis=2).max() < 1e-6
    assert_within_limits(ref, control_s, cfg)


def test_smoother_needs_nominal_only_at_segment_starts() -> None:
    cfg = SmoothingConfig(control_period_s=5e-4, ruckig_period_s=2e-3)
    arch = paper_arch()
    sm = FootSmoother(1, cfg)
    sm.reset(0.0, np.zeros((1, 3)))
    refs = []
    for k in range(1, 4001):
        t = k * cfg.control_period_s
        if sm.needs_nominal:
            p, v, a = arch.state(t + sm.lookahead_s - 0.1)
            out = sm.update(t, p[None], v[None], a[None])
        else:
            out = sm.update(t, None)
        refs.append(out.positions_m.copy())
    ref = np.array(refs)
    np.testing.assert_allclose(ref[:, 0], arch.position(np.arange(1, 4001) * 5e-4 - 0.1), atol=1e-8)
    with pytest.raises(GaitStateError, match=r"starts a segment and needs the nominal"):
        sm.update(4001 * 5e-4, None)


def test_smoother_never_exceeds_limits_on_infeasible_references() -> None:
    """Random steps, fast arches and limits below the arch's peaks: limits always hold."""
    rng = np.random.default_rng(7)
    for case in range(N_CASES):
        cfg = SmoothingConfig(
            max_velocity_mps=tuple(rng.uniform(0.1, 0.5, 3)),
            max_acceleration_mps2=tuple(rng.uniform(0.2, 1.0, 3)),
            max_jerk_mps3=tuple(rng.uniform(0.5, 4.0, 3)),
            control_period_s=[5e-4, 1e-3, 2e-3][case % 3],
            ruckig_period_s=[5e-4, 2e-3, 2e-3][case % 3],
        )
        n_legs, dt = 2, cfg.control_period_s
        sm = FootSmoother(n_legs, cfg)
        sm.reset(0.0, np.zeros((n_legs, 3)))
        arch = CycloidArch(rng.uniform(-0.6, 0.6, 3), rng.uniform(0.05, 0.2), rng.uniform(0.5, 1.5))
        steps = rng.uniform(-0.1, 0.1, (n_legs, 3))
        n = int(round(1.6 / dt))
        ref = np.empty((n + 1, n_legs, 3))
        ref[0] = 0.0
        for k in range(1, n + 1):
            t = k * dt + sm.lookahead_s
            p, v, a = arch.state(t - 0.2)
            nom_p = np.stack([p, steps[1] * (t > 0.3)])
            nom_v = np.stack([v, np.zeros(3)])
            nom_a = np.stack([a, np.zeros(3)])
            out = sm.update(k * dt, nom_p, nom_v, nom_a)
            ref[k] = out.positions_m
            assert np.all(np.abs(out.velocities_mps) <= np.asarray(cfg.max_velocity_mps) * (1 + 1e-9))
            assert np.all(np.abs(out.accelerations_mps2) <= np.asarray(cfg.max_acceleration_mps2) * (1 + 1e-9))
        assert np.all(np.isfinite(ref))
        assert sm.stats.limited_segments > 0
        assert_within_limits(ref, dt, cfg)


@pytest.mark.parametrize(
    ("limits", "bound_m"),
    [
        ({"max_jerk_mps3": (1.8, 1.8, 1.8)}, 0.5e-3),           # arch peak 1.86 m/s^3: measured 0.22 mm
        ({"max_jerk_mps3": (1.5, 1.5, 1.5)}, 10e-3),            # measured 8.0 mm
        ({"max_acceleration_mps2": (0.45, 0.45, 0.45)}, 2e-3),  # arch peak 0.49 m/s^2: measured 1.5 mm
        ({"max_velocity_mps": (0.30, 0.30, 0.30)}, 8e-3),       # arch peak 0.32 m/s: measured 5.9 mm
    ],
)
def test_smoother_degrades_gracefully_below_the_arch_peaks(limits: dict, bound_m: float) -> None:
    cfg = SmoothingConfig(**limits)
    ref, nominal, sm = smooth_arch(cfg, length_s=3.5)
    deviation = np.linalg.norm(ref - nominal, axis=2)
    assert deviation.max() < bound_m
    assert deviation[-1] < 1e-6  # back on the arch after it
    assert sm.stats.recovery_segments > 0
    assert_within_limits(ref, cfg.control_period_s, cfg)


def test_smoother_settles_on_a_static_target_after_a_step() -> None:
    cfg = SmoothingConfig(control_period_s=2e-3, ruckig_period_s=2e-3)
    sm = FootSmoother(1, cfg)
    sm.reset(0.0, np.zeros((1, 3)))
    target = np.array([[0.05, -0.02, 0.03]])
    zeros = np.zeros((1, 3))
    limited = []
    for k in range(1, 1001):
        out = sm.update(k * 2e-3, target, zeros, zeros)
        limited.append(bool(out.limited[0]))
    assert limited[0] and not limited[-1]
    np.testing.assert_allclose(out.positions_m, target, atol=1e-9)
    np.testing.assert_allclose(out.velocities_mps, 0.0, atol=1e-9)


def test_clip_target_state_keeps_ruckig_inputs_valid() -> None:
    v, a, changed = clip_target_state(0.49, 0.9, 0.5, 1.0, 4.0)
    assert changed and abs(v) + a * a / 8.0 <= 0.5
    v, a, changed = clip_target_state(0.1, 0.2, 0.5, 1.0, 4.0)
    assert (v, a, changed) == (0.1, 0.2, False)
    v, a, changed = clip_target_state(0.0, 5.0, 0.1, 10.0, 1.0)  # a^2 / 2j would exceed v_max alone
    assert changed and a * a / 2.0 <= 0.1


class _FailingRuckig:
    """Stands in for one foot's Ruckig to exercise the error paths."""

    def __init__(self, results: list) -> None:
        self.results = results

    def update(self, inp: object, out: object) -> Result:
        r = self.results.pop(0)
        if isinstance(r, Exception):
            raise r
        return r

    def reset(self) -> None:
        pass


def test_smoother_raises_a_project_error_naming_the_limits() -> None:
    cfg = SmoothingConfig(control_period_s=2e-3, ruckig_period_s=2e-3)
    sm = FootSmoother(2, cfg, leg_names=["front-left", "middle-left"])
    sm.reset(0.0, np.zeros((2, 3)))
    sm._otg[1] = _FailingRuckig([Result.ErrorExecutionTimeCalculation, Result.ErrorSynchronizationCalculation,
                                 Result.Error])
    zeros = np.zeros((2, 3))
    far = np.full((2, 3), 0.1)      # out of reach in one segment: a segment only Ruckig computes
    with pytest.raises(SmoothingError, match=r"middle-left at t=0\.0020 s.*max_jerk_mps3=\(4\.0, 4\.0, 4\.0\)"):
        sm.update(2e-3, far, zeros, zeros)
    sm.reset(0.0, np.zeros((2, 3)))
    sm._otg[0] = _FailingRuckig([RuckigError("bad input"), RuckigError("still bad"), RuckigError("no")])
    with pytest.raises(SmoothingError, match=r"failed for front-left.*bad input; still bad; no.*max_velocity_mps"):
        sm.update(2e-3, far, zeros, zeros)


def test_smoother_falls_back_once_and_counts_it() -> None:
    cfg = SmoothingConfig(control_period_s=2e-3, ruckig_period_s=2e-3)
    sm = FootSmoother(1, cfg)
    sm.reset(0.0, np.zeros((1, 3)))
    real = sm._otg[0]

    class _OnceFailing:
        def __init__(self) -> None:
            self.calls = 0

        def update(self, inp: object, out: object) -> Result:
            self.calls += 1
            if self.calls == 1:
                raise RuckigError("error in step 2")
            return real.update(inp, out)

        def reset(self) -> None:
            real.reset()

    sm._otg[0] = _OnceFailing()
    zeros = np.zeros((1, 3))
    sm.update(2e-3, np.full((1, 3), 1e-6), zeros, zeros)
    assert sm.stats.fallbacks == 1


def test_smoother_lifecycle_and_input_errors() -> None:
    sm = FootSmoother(1, SmoothingConfig())
    zeros = np.zeros((1, 3))
    with pytest.raises(GaitStateError, match=r"before reset"):
        sm.update(5e-4, zeros, zeros, zeros)
    sm.reset(0.0, zeros)
    with pytest.raises(GaitTimeError, match=r"expected control_period_s=0\.0005"):
        sm.update(1e-3, zeros, zeros, zeros)
    with pytest.raises(NonFiniteInputError, match=r"nominal foot positions_m"):
        sm.update(5e-4, np.full((1, 3), np.nan), zeros, zeros)
    with pytest.raises(ConfigError, match=r"positions_m must have shape \(1, 3\)"):
        sm.reset(0.0, np.zeros((2, 3)))
    with pytest.raises(ConfigError, match=r"exceeds max_velocity_mps=0\.5"):
        sm.reset(0.0, zeros, velocities_mps=np.array([[0.0, 0.9, 0.0]]))
    with pytest.raises(ConfigError, match=r"n_legs must be an integer >= 1"):
        FootSmoother(0)
