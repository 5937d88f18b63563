"""The body estimator (robot.estimation) on synthetic data: IMU samples from robot.sensors.ImuModel and
leg lengths from the legs' inverse kinematics for a body moving over feet fixed in the world.

Tolerances: an accelerometer bias b tilts the estimated gravity by b / g (0.02 m/s^2: 0.12 deg),
which no IMU-only filter can remove; the others are stated beside each check.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from legs.config import CONTROL_PERIOD_S, GRAVITY_MPS2
from legs.errors import ConfigError
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics
from robot.config import RobotConfig
from robot.estimation import BodyEstimator, EstimationLog, EstimatorConfig
from robot.frames import foot_leg_from_world, foot_world_from_leg
from robot.sensors import ImuConfig, ImuModel, SensorConfig

DT = CONTROL_PERIOD_S
ROBOT = RobotConfig()


def _standing() -> tuple[np.ndarray, np.ndarray]:
    """A level body at 0.9 m and the world poses of its feet at the legs' neutral pose."""
    body = np.array([0.0, 0.0, 0.9, 0.0, 0.0, 0.0])
    feet = np.array([foot_world_from_leg(ROBOT, i, body, ROBOT.leg.neutral_pose()) for i in range(ROBOT.n_legs)])
    return body, feet


def _legs(kins: list[Kinematics], body: np.ndarray, feet_world: np.ndarray, t_s: float) -> list[LegSensors]:
    out = []
    for i, kin in enumerate(kins):
        foot = foot_leg_from_world(ROBOT, i, body, feet_world[i])
        out.append(LegSensors(t_s, kin.inverse(foot).lengths_m, np.zeros(6)))
    return out


def _run(imu_cfg: ImuConfig, seconds: float, start_error_rpy: np.ndarray, velocity_mps: np.ndarray,
         gyro_bias_step: np.ndarray | None = None, seed: int = 1, config: EstimatorConfig | None = None,
         on_feet: bool = True) -> tuple[BodyEstimator, EstimationLog]:
    """Run the estimator; ``on_feet`` False: no contact (the attitude alone, no kinematics: fast)."""
    sensors = SensorConfig.from_mapping({"imu": {k: getattr(imu_cfg, k) for k in ("rate_hz",)}})
    body0, feet = _standing()
    start = body0.copy()
    start[3:6] += start_error_rpy
    est = BodyEstimator(ROBOT, sensors, start, np.zeros(6), DT, config)
    imu = ImuModel(imu_cfg, seed)
    kins = [Kinematics(ROBOT.leg) for _ in range(ROBOT.n_legs)]
    log = EstimationLog()
    contacts = np.full(ROBOT.n_legs, on_feet)
    n = int(round(seconds / DT))
    for k in range(n):
        t = k * DT
        body = body0.copy()
        body[:3] += velocity_mps * t
        if gyro_bias_step is not None and k == n // 2:
            imu.gyro_bias_radps = imu.gyro_bias_radps + gyro_bias_step
        sample = imu.update(t, body[3:6], np.zeros(3), np.zeros(3))
        legs = _legs(kins, body, feet, t) if on_feet else []
        e = est.update(t, sample if imu.fresh else None, legs, contacts, np.zeros(6))
        log.append(e.body_pose, e.body_twist, body, np.concatenate([velocity_mps, np.zeros(3)]))
    return est, log


REAL_IMU = SensorConfig.preset("realistic").imu


FAST = EstimatorConfig(attitude_gain_1ps=2.0, bias_gain_1ps2=1.0)
"""Gains four times the default's (a critically damped pair of 1 s poles): the same filter, shorter tests."""


def test_attitude_converges_from_a_wrong_start_and_the_gyro_bias_is_calibrated() -> None:
    # start 1 deg off in roll and pitch; a double pole at 1 s: after 12 s the start error is down to
    # (1 + 12) exp(-12) = 8e-5 of itself; what stays is the accelerometer-bias tilt (at most 3 sigma of
    # 0.02 m/s^2 over g: 0.35 deg) and noise
    est, log = _run(REAL_IMU, 12.0, np.radians([1.0, -1.0, 0.0]), np.zeros(3), config=FAST, on_feet=False)
    last = np.array(log.est_pose[-1])
    bias_tilt_deg = math.degrees(3 * REAL_IMU.accel_bias_mps2 / GRAVITY_MPS2)
    assert abs(math.degrees(last[3])) < 0.02 + bias_tilt_deg
    assert abs(math.degrees(last[4])) < 0.02 + bias_tilt_deg
    errors = log.errors()
    assert errors["roll_deg_max"] == pytest.approx(1.0, abs=0.05)    # the start error, not more
    # the standstill average found the gyro's turn-on bias: within 5 sigma of its sampling error
    # (noise 3e-3 rad/s over 400 samples) plus the drift over the run
    imu = ImuModel(REAL_IMU, 1)                                     # the same seed: the same turn-on bias
    assert np.all(np.abs(est.gyro_bias_radps - imu.gyro_bias_radps) < 5 * 3e-3 / math.sqrt(400) + 1e-3)


def test_a_gyro_bias_change_after_calibration_is_integrated_out_of_roll_and_pitch() -> None:
    step = np.array([2e-3, -2e-3, 0.0])                             # rad/s: 0.11 deg/s, 7 deg per minute
    quiet = ImuConfig(rate_hz=1000.0)          # noise-free: the bias's own dynamics, checked to 1/20
    _, log = _run(quiet, 20.0, np.zeros(3), np.zeros(3), gyro_bias_step=step, config=FAST, on_feet=False)
    ep = np.degrees(np.array(log.est_pose)[:, 3:5])
    # without the bias estimate the error would settle at bias / gain = 1e-3 rad = 0.057 deg; with it
    # the error peaks at bias / gain x exp(-1) (the double pole at 1 s) and decays as (1 + t) exp(-t):
    # 10 s after the step, 5e-4 of the bias / gain
    prop_deg = math.degrees(2e-3 / FAST.attitude_gain_1ps)
    assert np.max(np.abs(ep)) < prop_deg
    assert np.max(np.abs(ep[-2000:])) < prop_deg / 20


def test_position_and_velocity_follow_the_body_over_anchored_feet() -> None:
    v = np.array([0.05, -0.02, 0.0])
    _, log = _run(REAL_IMU, 2.0, np.zeros(3), v)
    errors = log.errors()
    # the feet stay where they touched down: the position is the kinematics' (the attitude error of
    # 0.1 deg over a 0.9 m lever gives 1.6 mm at most)
    assert errors["position_mm_max"] < 2.0
    assert errors["height_mm_max"] < 2.0
    est_v = np.array(log.est_twist)[-200:, :3].mean(axis=0)
    # the accelerometer's bias leaks into the velocity as bias / velocity gain (3 sigma: 3 mm/s)
    leak = 3 * REAL_IMU.accel_bias_mps2 / EstimatorConfig().velocity_gain_1ps
    assert est_v == pytest.approx(v, abs=leak)


def test_estimator_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match=r"estimator.attitude_gain_1ps must be a finite number >= 0, got -1"):
        EstimatorConfig(attitude_gain_1ps=-1)
    assert EstimationLog().errors() == {}
