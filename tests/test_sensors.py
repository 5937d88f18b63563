"""The sensor and actuator models (robot.sensors, robot.actuators) and their plant wrappers (robot.sensing).

Statistics are checked from seeded samples; each tolerance is the sampling error of the
estimate (standard deviation of a sample mean sigma / sqrt(n), of a sample standard deviation
about sigma / sqrt(2 n)) times a safety factor of 5, so a correct model fails with
negligible probability and a wrong one (a factor of 2 in a noise level, a tick of latency) fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from legs.config import CONTROL_PERIOD_S, GRAVITY_MPS2, LegConfig
from legs.errors import ConfigError
from robot.actuators import ActuatorConfig, ActuatorModel, DelayLine
from robot.sensing import ContactDetector, SensingLegPlant
from robot.sensors import (
    EncoderConfig,
    EncoderModel,
    ImuConfig,
    ImuModel,
    LoadCellConfig,
    LoadCellModel,
    RateConfig,
    RateModel,
    SensorConfig,
)

N = 20000
"""Samples per statistic."""
DT = CONTROL_PERIOD_S


def test_encoder_noise_and_resolution() -> None:
    sigma, res = 2e-6, 1e-6
    enc = EncoderModel(EncoderConfig(resolution_m=0.0, noise_m=sigma), (N,), seed=1)
    err = enc.measure(np.full(N, 1.0)) - 1.0
    assert abs(np.std(err) - sigma) < 5 * sigma / math.sqrt(2 * N)
    assert abs(np.mean(err)) < 5 * sigma / math.sqrt(N)
    quant = EncoderModel(EncoderConfig(resolution_m=res, noise_m=0.0), (N,), seed=1)
    true = np.random.default_rng(0).uniform(0.9, 1.2, N)
    out = quant.measure(true)
    steps = out / res
    assert np.max(np.abs(steps - np.round(steps))) < 1e-6          # multiples of the resolution (round-off)
    assert np.max(np.abs(out - true)) <= 0.5 * res + 1e-12          # rounding error at most half a step
    # uniform quantisation error: standard deviation res / sqrt(12)
    assert abs(np.std(out - true) - res / math.sqrt(12)) < 0.05 * res / math.sqrt(12)


def test_rate_sensor_noise_and_differentiated_rate_follows_a_ramp() -> None:
    sigma = 5e-4
    rate = RateModel(RateConfig(source="sensor", noise_mps=sigma), (N,), DT, seed=2)
    err = rate.measure(np.zeros(N), np.full(N, 0.1)) - 0.1
    assert abs(np.std(err) - sigma) < 5 * sigma / math.sqrt(2 * N)
    # differentiated: a ramp of 0.05 m/s read exactly; after 10 filter time constants the rate is exact
    cutoff = 200.0
    diff = RateModel(RateConfig(source="differentiated", cutoff_hz=cutoff), (1,), DT, seed=2)
    tau = 1.0 / (2 * math.pi * cutoff)
    diff.reset(np.array([1.0]), np.array([0.0]))
    k_tau = int(round(tau / DT))
    out = []
    for k in range(1, 20 * k_tau):
        out.append(float(diff.measure(np.array([1.0 + 0.05 * k * DT]), np.array([0.05]))[0]))
    assert abs(out[-1] - 0.05) < 1e-9
    # first-order response: 1 - exp(-t / tau) of the step after one time constant (discrete: exact at ticks)
    alpha = 1 - math.exp(-2 * math.pi * cutoff * DT)
    assert out[k_tau - 1] == pytest.approx(0.05 * (1 - (1 - alpha) ** k_tau), rel=1e-9)


def test_load_cell_bias_is_constant_and_noise_has_its_level() -> None:
    cfg = LoadCellConfig(noise_n=10.0, bias_n=30.0)
    cells = LoadCellModel(cfg, 6, seed=3)
    samples = np.array([cells.measure(np.full(6, 2000.0)) for _ in range(4000)]) - 2000.0
    mean = samples.mean(axis=0)
    assert np.all(np.abs(mean - cells.bias_n) < 5 * 10.0 / math.sqrt(4000))
    assert abs(np.std(samples - cells.bias_n) - 10.0) < 5 * 10.0 / math.sqrt(2 * samples.size)
    assert np.any(np.abs(cells.bias_n) > 1.0)                    # the biases were drawn (std 30 N)


def test_imu_at_rest_reads_gravity_bias_and_noise_at_its_own_rate() -> None:
    cfg = ImuConfig(rate_hz=1000.0, gyro_noise_radps=3e-3, gyro_bias_radps=2e-3, accel_noise_mps2=0.05,
                    accel_bias_mps2=0.02)
    imu = ImuModel(cfg, seed=4)
    assert cfg.every_ticks == 2
    samples, fresh = [], []
    for k in range(2 * N):
        s = imu.update(k * DT, np.zeros(3), np.zeros(3), np.zeros(3))
        fresh.append(imu.fresh)
        if imu.fresh:
            samples.append((s.gyro_radps, s.accel_mps2))
    assert fresh[:6] == [True, False, True, False, True, False]   # one sample per two ticks
    gyro = np.array([g for g, _ in samples])
    accel = np.array([a for _, a in samples])
    n = len(samples)
    assert np.all(np.abs(gyro.mean(axis=0) - imu.gyro_bias_radps) < 5 * 3e-3 / math.sqrt(n))
    assert np.all(np.abs(accel.mean(axis=0) - imu.accel_bias_mps2 - [0, 0, GRAVITY_MPS2]) < 5 * 0.05 / math.sqrt(n))
    assert abs(np.std(gyro - imu.gyro_bias_radps) - 3e-3) < 5 * 3e-3 / math.sqrt(2 * gyro.size)


def test_imu_gyro_reads_body_rates_and_accelerometer_the_tilt() -> None:
    imu = ImuModel(ImuConfig(), seed=0)
    roll = 0.1
    s = imu.update(0.0, np.array([roll, 0.0, 0.3]), np.array([0.0, 0.0, 0.2]), np.zeros(3))
    # world yaw rate seen in a rolled body: omega_b = R^T [0, 0, 0.2]
    assert s.gyro_radps == pytest.approx([0.0, 0.2 * math.sin(roll), 0.2 * math.cos(roll)], abs=1e-12)
    assert s.accel_mps2 == pytest.approx([0.0, GRAVITY_MPS2 * math.sin(roll), GRAVITY_MPS2 * math.cos(roll)],
                                         abs=1e-12)


def test_imu_bias_drift_grows_as_a_random_walk() -> None:
    drift, seconds = 1e-3, 1.0
    cfg = ImuConfig(rate_hz=1000.0, gyro_bias_drift_radps_rts=drift)
    finals = []
    for seed in range(200):
        imu = ImuModel(cfg, seed=seed)
        for k in range(int(seconds / DT)):
            imu.update(k * DT, np.zeros(3), np.zeros(3), np.zeros(3))
        finals.append(imu.gyro_bias_radps)
    std = np.std(np.array(finals))
    # 600 values: the sample standard deviation is within 5 / sqrt(1200) = 14 % of drift sqrt(t)
    assert abs(std - drift * math.sqrt(seconds)) < 0.15 * drift * math.sqrt(seconds)


def test_delay_line_delays_by_its_ticks() -> None:
    line = DelayLine(3, np.zeros(2))
    outs = [line.push(np.full(2, float(k)))[0] for k in range(1, 8)]
    assert outs == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]
    assert DelayLine(0, np.zeros(1)).push(np.array([5.0]))[0] == 5.0
    with pytest.raises(ConfigError, match="delay ticks"):
        DelayLine(-1, np.zeros(1))


def test_actuator_first_order_bandwidth_slew_and_saturation() -> None:
    bw = 500.0
    act = ActuatorModel(ActuatorConfig(bandwidth_hz=bw), 1500.0, DT, np.zeros(1))
    tau = 1 / (2 * math.pi * bw)
    out = [float(act.step(np.array([1000.0]))[0]) for _ in range(40)]
    # the exact discrete first-order response at each tick
    expect = [1000.0 * (1 - math.exp(-(k + 1) * DT / tau)) for k in range(40)]
    assert out == pytest.approx(expect, rel=1e-12)
    sat = ActuatorModel(ActuatorConfig(), 700.0, DT, np.zeros(1))
    assert float(sat.step(np.array([900.0]))[0]) == 700.0            # saturates at the rated thrust
    slew = ActuatorModel(ActuatorConfig(slew_n_per_s=1e5), 1500.0, DT, np.zeros(1))
    assert float(slew.step(np.array([1000.0]))[0]) == pytest.approx(50.0)   # 1e5 N/s x 0.5 ms


def test_contact_detector_hysteresis_ignores_chatter_and_follows_touchdowns() -> None:
    det = ContactDetector(on_n=150.0, off_n=60.0, initial=np.array([False]))
    # chatter between the thresholds never starts a contact
    chatter = [100.0, 140.0, 80.0, 149.0, 70.0]
    assert [bool(det.update(np.array([v]))[0]) for v in chatter] == [False] * 5
    assert bool(det.update(np.array([200.0]))[0])                 # touchdown
    assert [bool(det.update(np.array([v]))[0]) for v in (100.0, 61.0, 140.0)] == [True] * 3
    assert not bool(det.update(np.array([59.0]))[0])              # lift-off below off_n
    with pytest.raises(ValueError, match="off threshold"):
        ContactDetector(10.0, 20.0, np.array([False]))


def test_same_seed_same_readings_other_seed_other_readings() -> None:
    def draw(seed: int) -> np.ndarray:
        enc = EncoderModel(EncoderConfig(noise_m=1e-6), (6,), seed)
        imu = ImuModel(ImuConfig(gyro_noise_radps=1e-3, gyro_bias_radps=1e-3), seed)
        return np.concatenate([enc.measure(np.ones(6)), imu.update(0.0, np.zeros(3), np.zeros(3),
                                                                     np.zeros(3)).gyro_radps])

    assert np.array_equal(draw(5), draw(5))
    assert not np.array_equal(draw(5), draw(6))


# ---- configuration
def test_profiles_and_overrides() -> None:
    assert SensorConfig().ideal and SensorConfig.preset("ideal").ideal
    real = SensorConfig.preset("realistic", seed=3)
    assert not real.ideal and real.latency.leg_thrust_ticks == 1 and real.latency.host_link_ticks == 1
    over = SensorConfig.from_mapping({"profile": "realistic", "seed": 9, "imu": {"rate_hz": 500.0},
                                      "latency": {"leg_thrust_ticks": 2}})
    assert over.imu.rate_hz == 500.0 and over.imu.gyro_noise_radps == real.imu.gyro_noise_radps
    assert over.latency.leg_thrust_ticks == 2 and over.seed == 9
    assert over.with_profile("realistic") is over
    assert over.with_profile("ideal").ideal
    # an ideal profile with one override is no longer ideal
    assert not SensorConfig.from_mapping({"encoder": {"noise_m": 1e-6}}).ideal


@pytest.mark.parametrize(("table", "match"), [
    ({"profile": "perfect"}, r"sensors.profile must be one of \['ideal', 'realistic'\], got 'perfect'"),
    ({"noise": 1}, r"unknown sensors keys \['noise'\]"),
    ({"imu": {"gyro_nois": 1e-3}}, r"unknown sensors.imu keys \['gyro_nois'\]"),
    ({"imu": {"rate_hz": 300.0}}, r"sensors.imu.rate_hz must divide the control rate 2000 Hz"),
    ({"imu": {"rate_hz": 5000.0}}, r"sensors.imu.rate_hz must be a finite number > 0 and <= 2000"),
    ({"encoder": {"resolution_m": -1e-6}}, r"sensors.encoder.resolution_m must be a finite number >= 0"),
    ({"rate": {"source": "gyro"}}, r"sensors.rate.source must be one of"),
    ({"load_cell": {"contact_on_n": 50.0, "contact_off_n": 80.0}}, r"contact_off_n \(80.0\) must be <= contact_on_n"),
    ({"latency": {"leg_thrust_ticks": 1.5}}, r"sensors.latency.leg_thrust_ticks must be an integer in \[0, 100\]"),
    ({"actuator": {"bandwidth_hz": -5.0}}, r"sensors.actuator.bandwidth_hz must be a finite number >= 0"),
    ({"seed": -1}, r"sensors.seed must be an integer >= 0"),
    ({"imu": 3}, r"sensors.imu must be a table"),
])
def test_bad_sensor_settings_are_refused_by_key_with_the_range(table: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        SensorConfig.from_mapping(table)


# ---- the wrappers
def test_sensing_leg_plant_delays_thrust_by_its_ticks_and_measures_through_the_encoders() -> None:
    from sim.leg_plant import NumpyLegPlant

    leg = LegConfig()
    cfg = SensorConfig.from_mapping({"encoder": {"resolution_m": 1e-6}, "latency": {"leg_thrust_ticks": 2}})
    plant = SensingLegPlant(NumpyLegPlant(leg), cfg, leg.thrust_limit_n)
    twin = NumpyLegPlant(leg)
    pose = leg.neutral_pose()
    s = plant.reset(0.0, pose)
    twin.reset(0.0, pose)
    steps = np.linalg.norm(s.lengths_m / 1e-6 - np.round(s.lengths_m / 1e-6))
    assert steps < 1e-6
    rng = np.random.default_rng(0)
    thrusts = [rng.uniform(-50, 50, 6) for _ in range(6)]
    # the wrapped plant sees zeros for two ticks, then the commands two ticks late
    for k, f in enumerate(thrusts):
        got = plant.step(f)
        ref = twin.step(np.zeros(6) if k < 2 else thrusts[k - 2])
        assert np.array_equal(got.true_pose, ref.true_pose)


def test_sensing_plant_host_link_latency_and_ground_truth_in_the_record() -> None:
    """On the PyBullet robot: the host's state is one tick old, run_tick records the truth."""
    from robot.config import RobotConfig
    from robot.sensing import SensingPlant
    from robot.tick import true_state
    from sim.bullet_plant import BulletPlant
    from sim.pybullet_robot import PyBulletRobot

    robot = RobotConfig()
    world = PyBulletRobot(robot)
    try:
        inner = BulletPlant(world, robot)
        cfg = SensorConfig.from_mapping({"load_cell": {"noise_n": 5.0}, "latency": {"host_link_ticks": 1}})
        plant = SensingPlant(inner, robot, cfg, inner.start.stance_thrust_n)
        truths, seen = [], []
        for _ in range(4):
            plant.apply(inner.start.stance_thrust_n)
            plant.advance()
            truths.append(true_state(plant))
            seen.append(plant.state())
        for k in range(1, 4):
            assert seen[k].t_s == truths[k - 1].t_s                # one tick old
            # measured loads: the true ones plus noise and bias, not the true ones
            assert not np.array_equal(seen[k].wheel_loads_n, truths[k - 1].wheel_loads_n)
            assert np.max(np.abs(seen[k].wheel_loads_n - truths[k - 1].wheel_loads_n)) < 5 * 5.0
        assert truths[-1] is not None and truths[-1].t_s == pytest.approx(4 * inner.sample_time_s)
    finally:
        world.close()


def test_scenario_sensors_table_and_the_command_line_profile() -> None:
    from sim.scenario import ScenarioError, load_scenario, parse_scenario

    base = load_scenario("tripod")
    assert base.sensors.ideal                                       # no [sensors] table: ideal
    data = {"duration_s": 1.0, "sensors": {"profile": "realistic", "seed": 4, "latency": {"host_link_ticks": 2}}}
    sc = parse_scenario(data, "x.toml")
    assert sc.sensors.latency.host_link_ticks == 2 and sc.sensors.seed == 4
    assert sc.with_overrides(sensors="realistic").sensors == sc.sensors   # same profile: the file's table stands
    assert sc.with_overrides(sensors="ideal").sensors.ideal
    assert base.with_overrides(sensors="realistic").sensors == SensorConfig.preset("realistic")
    with pytest.raises(ScenarioError, match=r"x.toml: \[sensors\]: unknown sensors.latency keys \['host_ticks'\]"):
        parse_scenario({"duration_s": 1.0, "sensors": {"latency": {"host_ticks": 1}}}, "x.toml")
    with pytest.raises(ScenarioError, match=r"--sensors must be one of \['ideal', 'realistic'\], got 'noisy'"):
        base.with_overrides(sensors="noisy")


def test_leg_track_with_realistic_sensors_keeps_the_mpc_on_its_step() -> None:
    """The paper's velocity step on the lone leg behind the realistic sensors (a 1-tick delay the MPC
    predicts over, 500 Hz cylinders, micrometre encoders, a 0.2 mm/s rate sensor).
    """
    from sim.leg_track import TrackCase, run_case

    with pytest.raises(ConfigError, match=r"sensors must be one of \('ideal', 'realistic'\), got 'noisy'"):
        TrackCase(sensors="noisy")
    case = TrackCase(name="step", controller="mpc", signal="step", duration_s=0.05, sensors="realistic")
    m = run_case(case).metrics
    # the ideal run reaches 90 % of 0.15 m/s in 0.63 ms (README); a tick of delay and the 0.3 ms
    # time constant of the thrust add about a tick and a half
    assert m["rise_time_s"] < 0.63e-3 + 1.5e-3
    assert abs(m["steady_state_error_pct"]) < 1.0         # the rate sensor's noise: 0.2 mm/s of 150 mm/s
    assert m["qp_failures"] <= 1


@pytest.mark.slow
def test_a_realistic_walk_is_deterministic_by_its_seed() -> None:
    """Two runs with one seed step to identical states; another seed gives other sensor noise."""
    import dataclasses

    from robot.trace import trace_difference
    from sim.scenario import load_scenario
    from sim.walk import WalkRun

    def run(seed: int) -> dict:
        sc = load_scenario("tripod").with_overrides(duration_s=0.1, sensors="realistic")
        sc = dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, seed=seed))
        walk = WalkRun(sc)
        try:
            walk.execute()
            return walk.run.trace.arrays()
        finally:
            walk.close()

    a, b, c = run(3), run(3), run(4)
    assert max(trace_difference(a, b).values()) == 0.0
    assert trace_difference(a, c)["thrust_n"] > 0.0
