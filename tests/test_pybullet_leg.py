"""Tests of the articulated PyBullet leg (sim/pybullet_leg.py).

Each test builds its own plant (a DIRECT world) and runs short: the file takes a few
seconds. ``NAZA_TEST_COUNT`` scales the number of seeded random poses (12 per test). The
10 s drift run and the 1 Hz / 4 Hz closed-loop sines are marked slow (``-m 'not slow'``
skips them).
"""

from __future__ import annotations

import json
import math
import pathlib
from collections.abc import Iterator

import numpy as np
import pybullet
import pytest
from pybullet_utils import bullet_client

from legs.config import DEFAULT_LEG, GRAVITY_MPS2, LegConfig
from legs.controller import ControllerConfig, LegController
from legs.errors import ConfigError, WorkspaceError
from legs.interfaces import LegPlant, LegReference, LegSensors
from legs.kinematics import Kinematics
from legs.metrics import fit_sine
from legs.model import LegModel
from sim.pybullet_leg import PyBulletLegConfig, PyBulletLegPlant
from tests.conftest import random_count, random_workspace_poses

N_CASES = random_count(12)
SEED = 20240611
LEG: LegConfig = DEFAULT_LEG
KIN = Kinematics(LEG, "test leg")


def random_poses(rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """``count`` workspace poses ``(6,)`` (the suite's shared sampler)."""
    return list(random_workspace_poses(LEG, rng, count))


def truth(sensors: LegSensors) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth pose ``(6,)`` and twist ``(6,)`` of a simulated reading (never None here)."""
    assert sensors.true_pose is not None and sensors.true_twist is not None
    return sensors.true_pose, sensors.true_twist


@pytest.fixture(scope="module")
def plant_no_friction() -> Iterator[PyBulletLegPlant]:
    """One frictionless plant shared by the read-only-ish tests (each resets it)."""
    with PyBulletLegPlant(LEG, friction=False) as plant:
        yield plant


# 0. Contract -------------------------------------------------------------------------
def test_implements_leg_plant_protocol(plant_no_friction: PyBulletLegPlant) -> None:
    """The plant satisfies the runtime-checkable LegPlant protocol."""
    assert isinstance(plant_no_friction, LegPlant)
    assert plant_no_friction.sample_time_s == pytest.approx(5e-4)


def test_unknown_option_is_rejected() -> None:
    """A misspelt option names itself in the error."""
    with pytest.raises(ConfigError, match="unknown PyBulletLegPlant options \\['frication'\\]"):
        PyBulletLegPlant(LEG, frication=False)


def test_bad_config_values_are_rejected() -> None:
    """Out-of-range options raise ConfigError naming the field."""
    with pytest.raises(ConfigError, match="substeps"):
        PyBulletLegConfig(substeps=0)
    with pytest.raises(ConfigError, match="erp"):
        PyBulletLegConfig(erp=1.5)


def test_pose_outside_workspace_raises(plant_no_friction: PyBulletLegPlant) -> None:
    """Reset refuses poses outside the workspace and wrong shapes."""
    too_low = LEG.neutral_pose() + np.array([0.0, 0.0, -0.40, 0.0, 0.0, 0.0])
    with pytest.raises(WorkspaceError, match="above the stroke limit length_max_m"):
        plant_no_friction.reset(0.0, too_low)
    with pytest.raises(ValueError, match="shape"):
        plant_no_friction.reset(0.0, np.zeros(5))
    with pytest.raises(ValueError, match="thrust_n must have shape"):
        plant_no_friction.step(np.zeros(3))


def test_close_and_context_manager() -> None:
    """The context manager disconnects; a closed plant refuses to step."""
    with PyBulletLegPlant(LEG) as plant:
        plant.step(np.zeros(LEG.n_actuators))
    with pytest.raises(RuntimeError, match="closed"):
        plant.step(np.zeros(LEG.n_actuators))
    plant.close()                                             # idempotent


# 1. Reset ----------------------------------------------------------------------------
def test_reset_matches_inverse_kinematics(plant_no_friction: PyBulletLegPlant) -> None:
    """Reset at random poses: lengths equal the IK's to 1e-6 m, loops closed to 1e-6 m, at rest."""
    rng = np.random.default_rng(SEED)
    for pose in random_poses(rng, N_CASES):
        sensors = plant_no_friction.reset(1.25, pose)
        ik = KIN.inverse(pose)
        np.testing.assert_allclose(sensors.lengths_m, ik.lengths_m, rtol=0.0, atol=1e-6)
        assert plant_no_friction.closure_error_m() < 1e-6
        true_pose, true_twist = truth(sensors)
        np.testing.assert_allclose(true_pose, pose, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(sensors.rates_mps, 0.0, atol=1e-12)
        np.testing.assert_allclose(true_twist, 0.0, atol=1e-12)
        assert sensors.t_s == 1.25


def test_reset_with_twist_sets_consistent_joint_rates(plant_no_friction: PyBulletLegPlant) -> None:
    """Reset with a twist: actuator rates equal J_p^T twist and the loops stay closed."""
    rng = np.random.default_rng(SEED + 1)
    for pose in random_poses(rng, N_CASES):
        twist = rng.uniform(-1.0, 1.0, 6) * np.array([0.2, 0.2, 0.2, 0.5, 0.5, 0.5])
        sensors = plant_no_friction.reset(0.0, pose, twist)
        ik = KIN.inverse(pose)
        np.testing.assert_allclose(sensors.rates_mps, KIN.jacobian(ik).T @ twist, rtol=0.0, atol=1e-6)
        np.testing.assert_allclose(truth(sensors)[1], twist, rtol=0.0, atol=1e-9)
        # the chains move with the platform: after one free step the loops are still closed
        plant_no_friction.step(np.zeros(LEG.n_actuators))
        assert plant_no_friction.closure_error_m() < 1e-6


# 2. Holding --------------------------------------------------------------------------
HOLD_TIME_S = 0.2


def _hold(plant: PyBulletLegPlant, pose: np.ndarray, thrust: np.ndarray, duration_s: float) -> np.ndarray:
    """Apply a constant thrust from rest at ``pose``; return the largest pose deviation ``(6,)``."""
    plant.reset(0.0, pose)
    worst = np.zeros(6)
    for _ in range(int(round(duration_s / plant.sample_time_s))):
        sensors = plant.step(thrust)
        worst = np.maximum(worst, np.abs(truth(sensors)[0] - pose))
    return worst


def test_static_thrust_of_the_moving_mass_holds_the_platform(plant_no_friction: PyBulletLegPlant) -> None:
    """Static thrusts J_p^-1 [0, 0, M g, 0, 0, 0], M = platform + pistons, hold the leg to mm.

    The mass the formula leaves out, and so the tolerance: a cylinder's weight along its
    axis goes into its U-joint, only the part normal to the axis reaches the platform; a
    piston's weight is carried by its thrust except the same normal part. At actuator
    angle theta_i from the vertical the vertical force left over is, per actuator,
    g |m_c d_c - m_p d_p| sin(theta_i)^2 / l_i (d_c, d_p: centre-of-mass distances from
    the U-joint and behind the tip). At the neutral pose the horizontal parts cancel by
    the three-fold symmetry, so the platform only sinks or rises, with an acceleration
    below dF / m_platform (the mechanism's mass matrix exceeds the platform's): over T
    the displacement stays below dF T^2 / (2 m_platform) = 3.4 mm (measured: 1.9 mm).
    """
    plant = plant_no_friction
    pose = LEG.neutral_pose()
    ik = KIN.inverse(pose)
    n = LEG.n_actuators
    moving_mass_kg = LEG.platform_mass_kg + n * LEG.piston_mass_kg
    thrust = np.linalg.solve(KIN.jacobian(ik), [0.0, 0.0, moving_mass_kg * GRAVITY_MPS2, 0.0, 0.0, 0.0])
    act = plant.actuator
    sin2 = 1.0 - ik.unit[:, 2] ** 2
    left_out_n = GRAVITY_MPS2 * np.sum(
        abs(act.cylinder_mass_kg * act.cylinder_com_m - act.piston_mass_kg * act.piston_com_m) * sin2 / ik.lengths_m)
    bound_m = 0.5 * left_out_n / LEG.platform_mass_kg * HOLD_TIME_S**2
    worst = _hold(plant, pose, thrust, HOLD_TIME_S)
    assert np.linalg.norm(worst[:3]) < bound_m, (worst, bound_m)
    assert np.max(worst[3:]) < 1e-6                            # symmetric: no rotation
    assert plant.closure_error_m() < 1e-6


def test_friction_holds_the_platform_against_the_left_out_weight() -> None:
    """Stiction (preload 10 N + 0.1 |f|) exceeds the ~0.2 N per actuator left over above."""
    with PyBulletLegPlant(LEG) as plant:
        ik = KIN.inverse(LEG.neutral_pose())
        moving_mass_kg = LEG.platform_mass_kg + LEG.n_actuators * LEG.piston_mass_kg
        thrust = np.linalg.solve(KIN.jacobian(ik), [0.0, 0.0, moving_mass_kg * GRAVITY_MPS2, 0.0, 0.0, 0.0])
        worst = _hold(plant, LEG.neutral_pose(), thrust, HOLD_TIME_S)
    assert np.linalg.norm(worst[:3]) < 5e-4                    # measured 0.23 mm: the tanh law creeps


def test_exact_static_thrust_holds_the_platform_still(plant_no_friction: PyBulletLegPlant) -> None:
    """The closed-form mechanism model's static thrusts hold PyBullet's leg to < 1 um."""
    rng = np.random.default_rng(SEED + 2)
    for pose in random_poses(rng, 3):
        thrust = plant_no_friction.mechanism.static_thrust_n(KIN.inverse(pose))
        worst = _hold(plant_no_friction, pose, thrust, HOLD_TIME_S)
        assert np.max(worst) < 1e-6, worst                    # measured 2e-9


# 3. Closure drift --------------------------------------------------------------------
def _drift_run(duration_s: float) -> float:
    """Largest loop-closure error (m) under a sinusoidal thrust pattern around a weak hold.

    Thrust: static thrust + a soft length spring (4000 N/m, 100 N s/m, to stay inside the
    workspace) + 100 N sines at 2 Hz with a phase per actuator; leg speeds reach 0.35 m/s.
    """
    with PyBulletLegPlant(LEG) as plant:
        ik = KIN.inverse(LEG.neutral_pose())
        hold = plant.mechanism.static_thrust_n(ik)
        phase = np.arange(LEG.n_actuators) * 1.1
        sensors = plant.sensors()
        worst = 0.0
        for k in range(int(round(duration_s / plant.sample_time_s))):
            t_s = k * plant.sample_time_s
            thrust = (hold + 4000.0 * (ik.lengths_m - sensors.lengths_m) - 100.0 * sensors.rates_mps
                      + 100.0 * np.sin(2.0 * math.pi * 2.0 * t_s + phase))
            sensors = plant.step(thrust)
            if k % 10 == 0:
                worst = max(worst, plant.closure_error_m())
        return max(worst, plant.closure_error_m())


def test_closure_drift_stays_below_a_tenth_of_a_millimetre() -> None:
    """Closure drift over 2 s of sinusoidal thrusts stays below 0.1 mm."""
    # requirement 1e-4 m; measured 1.5e-7 m, so guard regressions at 1e-5 m
    assert _drift_run(2.0) < 1e-5


@pytest.mark.slow
def test_closure_drift_over_ten_seconds() -> None:
    """Closure drift over 10 s (the issue's run length)."""
    assert _drift_run(10.0) < 1e-5


# 4. Determinism ----------------------------------------------------------------------
def test_two_fresh_plants_step_identically() -> None:
    """Two fresh plants driven by the same thrusts give bit-identical readings."""
    rng = np.random.default_rng(SEED + 3)
    thrusts = rng.uniform(-80.0, 40.0, (400, LEG.n_actuators))
    traces = []
    for _ in range(2):
        with PyBulletLegPlant(LEG) as plant:
            trace = [np.concatenate([s.lengths_m, s.rates_mps, *truth(s), [s.t_s]])
                     for s in (plant.step(f) for f in thrusts)]
            traces.append(np.array(trace))
    assert np.array_equal(traces[0], traces[1])


# 5. Model versus simulator -----------------------------------------------------------
def test_one_step_model_error_is_explained_by_the_actuator_masses(plant_no_friction: PyBulletLegPlant) -> None:
    """One-step leg-velocity prediction of the paper's model against PyBullet, friction off.

    Paper model: x+ = J^T (xi + Ts M_p^-1 (J f + w_p)), M_p = blockdiag(m I, I_N),
    w_p = [m g; -omega x I_N omega]. The mechanism adds the actuators' mass matrix M_a
    (M = M_p + M_a) and their weight w_a, so x+ = J^T (xi + Ts M^-1 (J f + w_p + w_a))
    and the model's error is exactly

        e = Ts J^T (M^-1 w_a - M_p^-1 M_a M^-1 (J f + w_p)),
        |e| <= Ts |J| (|w_a| / l(M) + |M_a| |J f + w_p| / (l(M_p) l(M)))   (l: smallest eigenvalue)

    Asserted: (a) PyBullet agrees with the mechanism model to 0.5 % of the velocity change
    (measured 0.06 %; the rest is the actuators' velocity terms and the U-joint spin); (b)
    the paper model's error obeys the bound. Measured: the paper model misses 20 % to
    115 % of the one-step velocity change, which is what the 16.8 kg of actuators (vs a
    6.4 kg platform) predict.
    """
    plant = plant_no_friction
    ts = plant.sample_time_s
    model = LegModel(LEG, ts)
    mech = plant.mechanism
    rng = np.random.default_rng(SEED + 4)
    rel_paper = []
    for pose in random_poses(rng, N_CASES):
        twist = rng.uniform(-1.0, 1.0, 6) * np.array([0.1, 0.1, 0.1, 0.3, 0.3, 0.3])
        thrust = rng.uniform(-200.0, 200.0, LEG.n_actuators)
        before = plant.reset(0.0, pose, twist)
        after = plant.step(thrust)
        ik = KIN.inverse(pose)
        jac = KIN.jacobian(ik)
        x_paper = model.build(jac, ik.rotation, twist[3:]).predict(before.rates_mps, thrust)
        x_mech = jac.T @ (twist + ts * mech.twist_rate(ik, thrust, twist[3:]))
        change = np.linalg.norm(after.rates_mps - before.rates_mps)
        assert np.linalg.norm(after.rates_mps - x_mech) < 5e-3 * change + 1e-7
        # the bound on the paper model's error
        inertia_n = ik.rotation @ LEG.inertia_matrix() @ ik.rotation.T
        m_p = np.zeros((6, 6))
        m_p[:3, :3] = LEG.platform_mass_kg * np.eye(3)
        m_p[3:, 3:] = inertia_n
        m_full = mech.mass_matrix(ik)
        w_p = np.concatenate([[0.0, 0.0, -LEG.platform_mass_kg * GRAVITY_MPS2],
                              -np.cross(twist[3:], inertia_n @ twist[3:])])
        w_a = mech.weight_wrench(ik) - np.array([0.0, 0.0, -LEG.platform_mass_kg * GRAVITY_MPS2, 0.0, 0.0, 0.0])
        low_p, low = np.linalg.eigvalsh(m_p)[0], np.linalg.eigvalsh(m_full)[0]
        bound = ts * np.linalg.norm(jac, 2) * (np.linalg.norm(w_a) / low + np.linalg.norm(m_full - m_p, 2)
                                               * np.linalg.norm(jac @ thrust + w_p) / (low_p * low))
        error = np.linalg.norm(after.rates_mps - x_paper)
        assert error <= bound + 5e-3 * change, (error, bound)
        rel_paper.append(error / change)
    assert min(rel_paper) > 0.05                               # the masses do matter


# 6. Closed loop ----------------------------------------------------------------------
def _pitch_sine(freq_hz: float, duration_s: float, amp_rad: float = 0.0873) -> tuple[float, float]:
    """Track a pitch sine with the MPC leg controller; return (amplitude error rad, delay s)."""
    neutral = LEG.neutral_pose()
    controller = LegController(LEG, ControllerConfig())
    with PyBulletLegPlant(LEG) as plant:
        sensors = plant.reset(0.0, neutral)
        controller.reset(0.0, sensors)
        w = 2.0 * math.pi * freq_hz
        n = int(round(duration_s / plant.sample_time_s))
        t_out, pitch = np.empty(n), np.empty(n)
        for k in range(n):
            t_s = sensors.t_s
            pose, rate = neutral.copy(), np.zeros(6)
            pose[4] = amp_rad * math.sin(w * t_s)
            rate[4] = amp_rad * w * math.cos(w * t_s)
            command = controller.update(t_s, LegReference(pose, rate), sensors)
            sensors = plant.step(command.thrust_n)
            t_out[k], pitch[k] = sensors.t_s, truth(sensors)[0][4]
        assert plant.closure_error_m() < 1e-5
    keep = t_out >= 1.0 / freq_hz                              # drop the first period
    fit = fit_sine(t_out[keep], pitch[keep], freq_hz, amp_rad)
    return fit.amplitude_error, fit.delay_s


def test_mpc_tracks_a_2hz_pitch_sine_on_the_pybullet_leg() -> None:
    """The MPC leg controller tracks a 0.0873 rad, 2 Hz pitch sine on the PyBullet leg."""
    # Table 3 (MPC, 2 Hz): 0.0004 rad and 1 ms; measured here 1e-5 rad and < 0.01 ms (the
    # offset-free MPC absorbs the actuator masses and the friction). Bounds: the paper's
    # figures with margin, so a controller regression fails but tuning noise does not.
    amplitude_error, delay = _pitch_sine(2.0, 1.5)
    assert abs(amplitude_error) < 2e-3
    assert abs(delay) < 2e-3


@pytest.mark.slow
@pytest.mark.parametrize("freq_hz", [1.0, 4.0])
def test_mpc_tracks_pitch_sines_at_1_and_4_hz(freq_hz: float) -> None:
    """The same at 1 Hz and 4 Hz (Table 3's other rows)."""
    amplitude_error, delay = _pitch_sine(freq_hz, 1.0 / freq_hz + 1.0)
    assert abs(amplitude_error) < 2e-3
    assert abs(delay) < 2e-3


# Friction and export -------------------------------------------------------------------
def test_friction_follows_the_numpy_law_where_the_step_resolves_it() -> None:
    """Friction equals the numpy plant's law where the sub-step resolves its slope, and when sliding."""
    from sim.leg_plant import NumpyLegPlant

    with PyBulletLegPlant(LEG) as plant:
        numpy_plant = NumpyLegPlant(LEG)
        rates = np.array([-0.2, -0.01, -1e-3, 0.0, 1e-3, 0.2])
        thrust = np.array([25.0, -25.0, 10.0, 0.0, -20.0, 5.0])      # |f| <= 28 N: the law unchanged
        np.testing.assert_allclose(plant.friction_n(rates, thrust), numpy_plant._friction(rates, thrust),
                                   rtol=1e-12, atol=1e-12)
        # fast sliding at high thrust: still the numpy law (tanh saturated either way)
        fast, high = np.full(6, 0.3), np.full(6, 700.0)
        np.testing.assert_allclose(plant.friction_n(fast, high), numpy_plant._friction(fast, high), rtol=1e-9)


def test_friction_slope_is_limited_to_what_a_substep_resolves() -> None:
    """Near v = 0 the explicit friction's slope times dt times the lightest mode's 1/mass is <= 1."""
    with PyBulletLegPlant(LEG) as plant:
        ik = KIN.inverse(LEG.neutral_pose())
        lightest = np.linalg.eigvalsh(plant.mechanism.actuator_inverse_mass(ik))[-1]
        dt_s = plant.sample_time_s / plant.config.substeps
        dv = 1e-7
        for load_n in (0.0, 100.0, 700.0):
            f = np.full(LEG.n_actuators, load_n)
            slope = -plant.friction_n(np.full(LEG.n_actuators, dv), f)[0] / dv
            assert slope * dt_s * lightest <= 1.0 + 1e-6
    # a 300 kg payload (516 N per actuator), one sub-step, 1 % too much thrust: the leg creeps
    # steadily (about 0.7 mm/s) instead of chattering as the unguarded law does here
    with PyBulletLegPlant(LEG, payload_kg=300.0, substeps=1) as plant:
        thrust = 1.01 * plant.mechanism.static_thrust_n(ik)
        rates = np.array([plant.step(thrust).rates_mps for _ in range(600)])
    assert np.count_nonzero(np.diff(np.sign(rates[50:]), axis=0)) == 0
    assert np.max(np.abs(rates)) < 1e-3


def test_export_urdf_loads_in_pybullet(tmp_path: pathlib.Path, plant_no_friction: PyBulletLegPlant) -> None:
    """The exported URDFs load in PyBullet with the leg's masses; the closures list the six joints."""
    leg_path, platform_path, closures_path = plant_no_friction.export_urdf(tmp_path / "leg")
    client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE
        leg_id = client.loadURDF(leg_path, useFixedBase=True, flags=flags)
        platform_id = client.loadURDF(platform_path, flags=flags)
        assert client.getNumJoints(leg_id) == 3 * LEG.n_actuators
        masses = [client.getDynamicsInfo(leg_id, j)[0] for j in range(client.getNumJoints(leg_id))]
        assert sum(masses) == pytest.approx(LEG.n_actuators * (LEG.cylinder_mass_kg + LEG.piston_mass_kg), abs=1e-2)
        assert client.getDynamicsInfo(platform_id, -1)[0] == pytest.approx(LEG.platform_mass_kg)
        np.testing.assert_allclose(client.getDynamicsInfo(platform_id, -1)[2], LEG.platform_inertia_kgm2)
    finally:
        client.disconnect()
    with open(closures_path, encoding="utf-8") as fh:
        closures = json.load(fh)["closures"]
    assert [c["parent_link"] for c in closures] == [f"piston{i}" for i in range(LEG.n_actuators)]
    np.testing.assert_allclose([c["child_point_link_frame_m"] for c in closures], LEG.platform_joints_m())


def test_short_horizon_prediction_over_the_mpc_horizon(plant_no_friction: PyBulletLegPlant) -> None:
    """The p = 5 step prediction the MPC makes (model frozen at the first sample, constant
    thrust) against PyBullet, friction off.

    The frozen model's prediction is x_k = A^k x_0 + sum_j A^j (B u + B_v v). Its error against
    the mechanism has two parts: the actuator masses the paper's model leaves out (a bias per
    step, so about k times the one-step error) and the geometry and omega that change over
    the 2.5 ms the model holds them (second order). Asserted: (a) the mechanism model, frozen
    the same way, stays within 2 % of the velocity change over the horizon (the geometry
    part); (b) the paper model's error is at least 5 % of the change and grows with the horizon
    like the one-step bias: err_5 within [3, 7] x err_1 (linear growth, geometry aside).
    """
    plant = plant_no_friction
    ts = plant.sample_time_s
    model = LegModel(LEG, ts)
    mech = plant.mechanism
    rng = np.random.default_rng(SEED + 9)
    horizon = 5
    ratios = []
    for pose in random_poses(rng, max(10, N_CASES // 4)):
        twist = rng.uniform(-1.0, 1.0, 6) * np.array([0.1, 0.1, 0.1, 0.3, 0.3, 0.3])
        thrust = rng.uniform(-200.0, 200.0, LEG.n_actuators)
        before = plant.reset(0.0, pose, twist)
        actual = [plant.step(thrust).rates_mps for _ in range(horizon)]
        ik = KIN.inverse(pose)
        jac = KIN.jacobian(ik)
        ss = model.build(jac, ik.rotation, twist[3:])
        x = before.rates_mps.copy()
        xi = twist.copy()
        errors, errors_mech = [], []
        for k in range(horizon):
            x = ss.predict(x, thrust)
            xi = xi + ts * mech.twist_rate(ik, thrust, xi[3:])      # frozen geometry, like the MPC
            errors.append(np.linalg.norm(actual[k] - x))
            errors_mech.append(np.linalg.norm(actual[k] - jac.T @ xi))
        change = np.linalg.norm(actual[-1] - before.rates_mps)
        assert errors_mech[-1] <= 0.02 * change + 1e-6, (errors_mech[-1], change)
        assert errors[-1] >= 0.05 * change
        ratios.append(errors[-1] / errors[0])
    assert 3.0 <= np.median(ratios) <= 7.0, ratios
