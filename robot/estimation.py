"""The body's state from the robot's own sensors: the IMU, the legs' kinematics, the contacts.

Attitude from the IMU; position, height and velocity from the stance legs' kinematics fused
with the IMU.

:class:`BodyEstimator` runs once per control tick on what :class:`robot.sensing.SensingPlant`
measures (IMU samples, every leg's encoder lengths, the contacts detected on the load cells,
the wheel commands) and answers the body pose ``(6,)`` and twist ``(6,)`` the host acts on.

- **Attitude**: a complementary filter on SO(3) (Mahony's explicit filter): the gyro, less its
  estimated bias, is integrated; the accelerometer's gravity direction, corrected by the body's
  estimated linear acceleration, pulls roll and pitch back with gain ``attitude_gain_1ps`` and
  trims the gyro bias with ``bias_gain_1ps2``. The gyro bias is first averaged while the robot
  stands still at the start (``calibration_s``). Yaw is the gyro's alone (gravity does not see it).
- **Position and height**: every leg in detected contact anchors its foot in the world where it
  touched down (estimated body pose + the foot by forward kinematics); the body position is the
  mean over the anchored legs of anchor - R p_foot. While the wheels roll, each anchor moves with
  its wheel's commanded rolling speed along the foot's heading (the drives' speed loops).
- **Velocity**: the IMU's acceleration integrated, pulled toward the derivative of the legs'
  position with gain ``velocity_gain_1ps``.

Ground truth never enters; :class:`EstimationLog` compares afterwards (metrics only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from legs.config import GRAVITY_MPS2
from legs.errors import ConfigError
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics
from robot.config import RobotConfig
from robot.sensors import ImuSample, rotation_rpy


@dataclass(frozen=True)
class EstimatorConfig:
    """Gains of :class:`BodyEstimator`."""

    attitude_gain_1ps: float = 0.5
    """Pull of the accelerometer's gravity direction on the attitude (1/s): a 2 s time constant."""
    bias_gain_1ps2: float = 0.0625
    """Integral gain of the gyro-bias estimate on the same error (1/s^2): attitude_gain^2 / 4, a
    critically damped pair of 4 s poles."""
    velocity_gain_1ps: float = 20.0
    """Pull of the legs' velocity on the IMU-integrated velocity (1/s): a 50 ms time constant."""
    calibration_s: float = 0.4
    """Standstill at the start over which the gyro bias is averaged (s)."""
    accel_gate_mps2: float = 1.0
    """The accelerometer corrects the attitude only when its corrected norm is within this of g (m/s^2)."""

    def __post_init__(self) -> None:
        for name in ("attitude_gain_1ps", "bias_gain_1ps2", "velocity_gain_1ps", "calibration_s", "accel_gate_mps2"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"estimator.{name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class BodyEstimate:
    """The estimator's answer for one tick.

    Attributes:
        body_pose: body pose ``(6,)`` [x, y, z, roll, pitch, yaw] (world).
        body_twist: body twist ``(6,)`` [v (m/s, world); omega (rad/s, world)].
        anchored: per leg, its foot anchors the position ``(n_legs,)`` bool.
    """

    body_pose: np.ndarray
    body_twist: np.ndarray
    anchored: np.ndarray


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _exp_so3(phi: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(phi))
    k = _skew(phi)
    if angle < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + math.sin(angle) / angle * k + (1.0 - math.cos(angle)) / angle ** 2 * (k @ k)


def _rpy(r: np.ndarray) -> np.ndarray:
    return np.array([math.atan2(r[2, 1], r[2, 2]), math.asin(max(-1.0, min(1.0, -r[2, 0]))),
                     math.atan2(r[1, 0], r[0, 0])])


class BodyEstimator:
    """Body attitude, position, height and velocity from the IMU, the leg encoders and the contacts.

    Args:
        robot: the robot model (hips, legs, wheel radius).
        sensors: the sensor config (its IMU rate sets the filter's step).
        body_pose: the body pose at the start ``(6,)`` (the robot is placed there: the estimate's origin).
        body_twist: the twist at the start ``(6,)``.
        sample_time_s: the control tick (s).
        config: the gains.
    """

    def __init__(self, robot: RobotConfig, sensors: Any, body_pose: np.ndarray, body_twist: np.ndarray,
                 sample_time_s: float, config: EstimatorConfig | None = None) -> None:
        self.robot = robot
        self.config = config or EstimatorConfig()
        self.dt = float(sample_time_s)
        self.imu_dt = sensors.imu.every_ticks * self.dt
        n = int(robot.n_legs)
        self.n_legs = n
        self._kin = [Kinematics(robot.leg, f"leg {i}") for i in range(n)]
        self._hips = np.asarray(robot.hips_m(), dtype=float)
        self._hip_rot = np.array([robot.hip_rotation(i) for i in range(n)])
        self._neutral = robot.leg.neutral_pose()
        self._foot_pos = np.zeros((n, 3))
        self._foot_rot = np.array([np.eye(3) for _ in range(n)])
        self._foot_ok = np.zeros(n, dtype=bool)
        self._foot_leg_pos = np.zeros((n, 3))
        self._foot_leg_rot = np.array([np.eye(3) for _ in range(n)])
        self._accel_imu_world = np.zeros(3)
        self.rotation = rotation_rpy(np.asarray(body_pose[3:6], dtype=float))
        """Body to world rotation ``(3, 3)`` now."""
        self.position_m = np.array(body_pose[:3], dtype=float)
        self.velocity_mps = np.array(body_twist[:3], dtype=float)
        self.omega_world_radps = np.array(body_twist[3:6], dtype=float)
        self.gyro_bias_radps = np.zeros(3)
        """The estimated gyro bias ``(3,)`` (rad/s)."""
        self._accel_lin_world = np.zeros(3)
        self._anchor = np.zeros((n, 3))
        self._anchored = np.zeros(n, dtype=bool)
        self._legs_position: np.ndarray | None = None
        self._calib_sum = np.zeros(3)
        self._calib_n = 0
        self._t0: float | None = None
        self._wheel_speeds = np.zeros(n)

    def set_wheels(self, modes: tuple[str, ...], speeds_radps: tuple[float, ...]) -> None:
        """The wheel commands (rolling wheels carry their anchors)."""
        self._wheel_speeds = np.array([s if m == "velocity" else 0.0 for m, s in zip(modes, speeds_radps,
                                                                                      strict=True)], dtype=float)

    # ------------------------------------------------------------------------------
    def _feet_in_body(self, legs: list[LegSensors], which: np.ndarray) -> None:
        for i, s in enumerate(legs):
            if not which[i]:
                self._foot_ok[i] = False
                continue
            if self._foot_ok[i]:               # warm start at the last tick's foot
                fk = self._kin[i].forward_rt(s.lengths_m, self._foot_leg_pos[i], self._foot_leg_rot[i], 1e-9, 10)
            else:
                fk = self._kin[i].forward(s.lengths_m, self._neutral, 1e-9, 30)
            ok = fk.status.value == "converged"
            self._foot_ok[i] = ok
            if ok:
                self._foot_leg_pos[i] = fk.ik.position_m
                self._foot_leg_rot[i] = fk.ik.rotation
                self._foot_pos[i] = self._hips[i] + self._hip_rot[i] @ fk.ik.position_m
                self._foot_rot[i] = self._hip_rot[i] @ fk.ik.rotation

    def _attitude(self, sample: ImuSample) -> None:
        cfg = self.config
        gyro = np.asarray(sample.gyro_radps, dtype=float)
        if self._t0 is None:
            self._t0 = sample.t_s
        if sample.t_s - self._t0 < cfg.calibration_s:
            # standstill: average the gyro (the start pose's attitude is known, the rate is zero)
            self._calib_sum += gyro
            self._calib_n += 1
            self.gyro_bias_radps = self._calib_sum / self._calib_n
            self.omega_world_radps = np.zeros(3)
            return
        omega = gyro - self.gyro_bias_radps
        # gravity direction: specific force less the body's own linear acceleration
        f_body = np.asarray(sample.accel_mps2, dtype=float) - self.rotation.T @ self._accel_lin_world
        norm = float(np.linalg.norm(f_body))
        if abs(norm - GRAVITY_MPS2) < cfg.accel_gate_mps2 and norm > 0.0:
            measured = f_body / norm
            predicted = self.rotation.T @ np.array([0.0, 0.0, 1.0])
            err = np.cross(measured, predicted)
            omega = omega + cfg.attitude_gain_1ps * err
            self.gyro_bias_radps = self.gyro_bias_radps - cfg.bias_gain_1ps2 * err * self.imu_dt
        self.rotation = self.rotation @ _exp_so3(omega * self.imu_dt)
        u, _, vt = np.linalg.svd(self.rotation)           # keep it a rotation
        self.rotation = u @ vt
        self.omega_world_radps = self.rotation @ (gyro - self.gyro_bias_radps)
        self._accel_imu_world = self.rotation @ np.asarray(sample.accel_mps2, dtype=float) - [0.0, 0.0, GRAVITY_MPS2]

    def update(self, t_s: float, imu: ImuSample | None, legs: list[LegSensors], contacts: np.ndarray,
               loads_n: np.ndarray) -> BodyEstimate:
        """One tick: a fresh IMU sample (None between samples), the legs' readings, the detected contacts."""
        del loads_n
        if imu is not None:
            self._attitude(imu)
        contacts = np.asarray(contacts, dtype=bool)
        self._feet_in_body(legs, contacts)                              # the feet that can anchor
        r = self.rotation
        feet_world_rel = (r @ self._foot_pos.T).T                       # (n, 3) foot - body, world
        contacts = contacts & self._foot_ok
        # rolling wheels carry their anchors along the foot's heading
        if np.any(self._wheel_speeds):
            heading = np.einsum("ij,njk->nik", r, self._foot_rot)[:, :, 0]
            heading[:, 2] = 0.0
            norm = np.linalg.norm(heading, axis=1, keepdims=True)
            heading = heading / np.where(norm > 0, norm, 1.0)
            self._anchor += (self._wheel_speeds * self.robot.wheel_radius_m * self.dt)[:, None] * heading
        new = contacts & ~self._anchored
        self._anchor[new] = self.position_m + feet_world_rel[new]
        self._anchored = contacts.copy()
        # velocity: the IMU's acceleration, pulled toward the legs' position derivative
        predicted_v = self.velocity_mps + (self._accel_imu_world if self._t0 is not None and
                                           t_s - self._t0 >= self.config.calibration_s else 0.0) * self.dt
        if np.any(self._anchored):
            legs_position = np.mean(self._anchor[self._anchored] - feet_world_rel[self._anchored], axis=0)
            if self._legs_position is not None:
                v_legs = (legs_position - self._legs_position) / self.dt
                a = min(1.0, self.config.velocity_gain_1ps * self.dt)
                new_v = predicted_v + a * (v_legs - predicted_v)
            else:
                new_v = predicted_v
            self._legs_position = legs_position
            self.position_m = legs_position
        else:
            new_v = predicted_v
            self._legs_position = None
            self.position_m = self.position_m + new_v * self.dt
        # the gravity correction's linear acceleration, low-passed (20 ms): from the velocity only while
        # legs anchor it (an IMU-only velocity's derivative is the accelerometer itself, gravity's error too)
        a_lin = (new_v - self.velocity_mps) / self.dt if np.any(self._anchored) else np.zeros(3)
        self._accel_lin_world += min(1.0, self.dt / 0.02) * (a_lin - self._accel_lin_world)
        self.velocity_mps = new_v
        pose = np.concatenate([self.position_m, _rpy(r)])
        twist = np.concatenate([self.velocity_mps, self.omega_world_radps])
        return BodyEstimate(pose, twist, self._anchored.copy())


class EstimationLog:
    """Estimates beside the truth, one row per tick, and their error figures (metrics only)."""

    def __init__(self) -> None:
        self.est_pose: list[np.ndarray] = []
        self.est_twist: list[np.ndarray] = []
        self.true_pose: list[np.ndarray] = []
        self.true_twist: list[np.ndarray] = []

    def append(self, est_pose: np.ndarray, est_twist: np.ndarray, true_pose: np.ndarray,
               true_twist: np.ndarray) -> None:
        """One tick."""
        self.est_pose.append(np.array(est_pose, dtype=float))
        self.est_twist.append(np.array(est_twist, dtype=float))
        self.true_pose.append(np.array(true_pose, dtype=float))
        self.true_twist.append(np.array(true_twist, dtype=float))

    def errors(self) -> dict[str, float]:
        """RMS and max of every estimation error (empty when nothing was logged).

        Roll, pitch, yaw (deg), height (mm), horizontal position (mm) and velocity (norm, mm/s).
        """
        if not self.est_pose:
            return {}
        ep, tp = np.array(self.est_pose), np.array(self.true_pose)
        ev, tv = np.array(self.est_twist), np.array(self.true_twist)
        ang = np.degrees(np.angle(np.exp(1j * (ep[:, 3:6] - tp[:, 3:6]))))
        out: dict[str, float] = {}

        def put(name: str, err: np.ndarray) -> None:
            out[f"{name}_rms"] = float(np.sqrt(np.mean(err ** 2)))
            out[f"{name}_max"] = float(np.max(np.abs(err)))

        put("roll_deg", ang[:, 0])
        put("pitch_deg", ang[:, 1])
        put("yaw_deg", ang[:, 2])
        put("height_mm", (ep[:, 2] - tp[:, 2]) * 1e3)
        put("position_mm", np.linalg.norm(ep[:, :2] - tp[:, :2], axis=1) * 1e3)
        put("velocity_mmps", np.linalg.norm(ev[:, :3] - tv[:, :3], axis=1) * 1e3)
        return out


__all__ = ["BodyEstimate", "BodyEstimator", "EstimationLog", "EstimatorConfig"]
