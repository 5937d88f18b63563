"""The host's timeline and modes without a simulator: walk -> stop -> wheels, ramps, continuity."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gait.config import CycloidConfig, GaitConfig
from legs.errors import ConfigError
from robot.config import RobotConfig
from robot.frames import foot_world_from_leg
from robot.host import HostConfig, HostController, HostStateError, RobotMode
from robot.mission import Mission, MissionStep

DT = 5e-4


def standing_host(steps: list[MissionStep], gait: GaitConfig | None = None,
                  config: HostConfig | None = None) -> HostController:
    robot = RobotConfig()
    body = np.array([0.0, 0.0, robot.standing_height_m(), 0.0, 0.0, 0.0])
    feet = np.array([foot_world_from_leg(robot, i, body, robot.leg.neutral_pose()) for i in range(robot.n_legs)])
    host = HostController(robot, gait, Mission(steps), config=config)
    host.reset(0.0, body, feet)
    return host


def run(host: HostController, t_end: float, body_pose=None, done=None, after_s: float = 0.0):  # noqa: ANN001, ANN201
    """Tick to t_end; return per-tick times, modes, leg poses (n, 6, 6), wheel speeds (n, 6).

    ``done(t, host)``: stop ``after_s`` after the first tick where it holds (the checked state is
    reached: ticking on would only repeat it).
    """
    ts, modes, poses, speeds = [], [], [], []
    t_done = math.inf
    for k in range(int(round(t_end / DT))):
        t = k * DT
        if t > t_done + after_s:
            break
        out = host.tick(t, None, None if body_pose is None else body_pose(t, host))
        ts.append(t)
        modes.append(host.mode)
        poses.append([r.pose for r in out.references])
        speeds.append(out.wheel_speeds_radps)
        if t_done == math.inf and done is not None and done(t, host):
            t_done = t
    return np.array(ts), modes, np.array(poses), np.array(speeds)


def standing_again(t: float, host: HostController) -> bool:
    """Every mission step performed and the robot standing: nothing more will happen."""
    return host.mode is RobotMode.STANDING and not host.pending and t > host.mission.end_s


def test_wheel_mode_ramps_drives_straight_and_stands_again() -> None:
    host = standing_host([MissionStep(0.1, "wheel", {"vx_mps": 0.3}), MissionStep(2.0, "stop")])
    t, modes, poses, speeds = run(host, 4.0, done=standing_again)
    r = host.robot.wheel_radius_m
    # every wheel at v / r once the ramp is over (0.3 m/s at 0.25 m/s^2: 1.2 s)
    k = int(1.5 / DT)
    assert modes[k] is RobotMode.WHEEL
    assert np.allclose(speeds[k], 0.3 / r, rtol=1e-12)
    # the commanded speed never steps by more than the ramp allows in one tick
    assert np.max(np.abs(np.diff(speeds, axis=0))) <= host.config.wheel_accel_mps2 * DT / r * (1 + 1e-9)
    # after the stop the wheels ramp down, lock, and the robot stands
    assert modes[-1] is RobotMode.STANDING
    assert np.all(speeds[-1] == 0.0)
    # the legs held their posture all along: every leg reference constant to round-off
    assert np.max(np.abs(poses - poses[0])) < 1e-12
    # odometry: 0.3 m/s for (2.0 - 0.1 - 1.2) s plus two ramps of 1.2 s at half speed
    x = host.body_pose_ref[0]
    assert x == pytest.approx(0.3 * (2.0 - 0.1 - 1.2) + 0.3 * 1.2, abs=0.3 * DT * 2)


def test_wheels_steer_by_yawing_the_feet_about_the_turn_centre() -> None:
    host = standing_host([MissionStep(0.0, "wheel", {"vx_mps": 0.2, "yaw_rate_radps": 0.06})])
    _, _, poses, speeds = run(host, 2.0)
    k = 0.06 / 0.2                                           # curvature 0.3 1/m: turn centre 3.3 m to the left
    # the curvature ramps at 0.2 1/m per s: reached after 1.5 s
    kc = host.wheels.state.curvature_pm
    assert kc == pytest.approx(k, rel=1e-12)
    feet = host.wheels.state.feet
    r = host.robot.wheel_radius_m
    for i in range(6):
        # each wheel rolls perpendicular to the line to the turn centre, at that radius times the yaw rate
        x, y = feet[i, 0], feet[i, 1]
        assert poses[-1, i, 5] == pytest.approx(math.atan2(kc * x, 1 - kc * y), abs=1e-12)
        assert speeds[-1, i] == pytest.approx(0.2 * math.hypot(1 - kc * y, kc * x) / r, rel=1e-12)
    # front feet yaw left, rear feet right, middle feet straight; outer (right) wheels faster
    assert np.all(poses[-1, feet[:, 0] > 0.1, 5] > 0) and np.all(poses[-1, feet[:, 0] < -0.1, 5] < 0)
    assert np.all(speeds[-1, feet[:, 1] < 0] > speeds[-1, feet[:, 1] > 0].max())
    # the steering ramps: no foot yaw jumps by more than the curvature ramp allows per tick
    assert np.max(np.abs(np.diff(poses[:, :, 5], axis=0))) < 1e-3 * 0.5


def test_a_turn_beyond_the_steering_range_or_in_place_is_refused() -> None:
    host = standing_host([MissionStep(0.0, "wheel", {"vx_mps": 0.1, "yaw_rate_radps": 0.2})])
    with pytest.raises(HostStateError, match="beyond the 25 deg steering limit"):
        run(host, 0.01)
    host = standing_host([MissionStep(0.0, "wheel", {"yaw_rate_radps": 0.2})])
    with pytest.raises(HostStateError, match="cannot turn the robot in place"):
        run(host, 0.01)


def test_levelling_loop_drives_the_measured_tilt_out_of_the_leg_references() -> None:
    host = standing_host([MissionStep(0.0, "wheel", {"vx_mps": 0.1})])
    tilt = math.radians(1.0)
    # a body that stays rolled by 1 deg (as on a cross slope): the legs' body-relative roll integrates
    _, _, poses, _ = run(host, 1.0, body_pose=lambda t, h: np.array([0, 0, 1.4, tilt, 0, 0]))
    level = host.wheels.state.level_rad
    assert level[0] == pytest.approx(-host.config.level_gain_1ps * tilt * 1.0, rel=0.01)
    assert level[1] == 0.0
    # the legs' references changed accordingly (left and right feet move opposite ways in z)
    dz = poses[-1, :, 2] - poses[0, :, 2]
    left = host.wheels.state.feet[:, 1] > 0
    assert np.all(np.sign(dz[left]) == -np.sign(dz[~left]).mean())


def test_walk_stop_then_wheels_waits_for_standing_and_references_never_jump() -> None:
    gait = GaitConfig(arch=CycloidConfig(stride_m=0.16, duration_s=1.0))
    host = standing_host([MissionStep(0.1, "walk", {"vx_mps": 0.08}), MissionStep(2.0, "stop"),
                          MissionStep(2.1, "wheel", {"vx_mps": 0.3})], gait)
    # ticking on once the wheels have run for 0.1 s would only repeat wheel-mode ticks
    t, modes, poses, speeds = run(host, 8.0, done=lambda t, h: h.mode is RobotMode.WHEEL, after_s=0.1)
    names = [m.value for m in modes]
    first = {v: names.index(v) * DT for v in ("walking", "wheel")}
    back = [k for k in range(1, len(names)) if names[k] == "standing" and names[k - 1] == "walking"]
    assert back, "walking never came back to standing"
    # the wheel step (t = 2.1 s) waited until the robot stood again
    assert first["wheel"] >= back[0] * DT > 2.1
    # no jump in any foot reference at any transition: per tick at most the swing foot's travel
    # (peak arch speed ~0.3 m/s over 0.5 ms = 0.15 mm) plus margin for the clearance blend
    assert np.max(np.abs(np.diff(poses, axis=0))) < 0.3e-3
    assert np.all(speeds[: int(first["wheel"] / DT)] == 0.0)


def test_posture_outside_standing_or_wheels_is_refused() -> None:
    gait = GaitConfig(arch=CycloidConfig(stride_m=0.16, duration_s=1.0))
    host = standing_host([MissionStep(0.0, "walk", {"vx_mps": 0.05}),
                          MissionStep(0.5, "posture", {"dz_m": 0.02, "duration_s": 1.0})], gait)
    with pytest.raises(HostStateError, match="posture at t = 0.5000 s: the robot is walking"):
        run(host, 1.0)


def test_posture_in_wheel_mode_blends_the_body_height() -> None:
    host = standing_host([MissionStep(0.0, "wheel", {"vx_mps": 0.1}),
                          MissionStep(0.2, "posture", {"dz_m": 0.03, "duration_s": 0.5})])
    _, _, poses, _ = run(host, 1.0)
    # raising the body 3 cm lowers every foot 3 cm in its leg frame (leg frames are level)
    assert np.allclose(poses[-1, :, 2] - poses[0, :, 2], -0.03, atol=1e-9)
    assert host.body_reference(1.0)[0][2] == pytest.approx(host.robot.standing_height_m() + 0.03, abs=1e-9)


def test_turning_stance_feet_keep_their_world_heading_and_swing_feet_land_straight() -> None:
    from gait.config import PlannerConfig

    gait = GaitConfig(arch=CycloidConfig(stride_m=0.16, duration_s=1.0), planner=PlannerConfig(twist_ramp_s=0.5))
    host = standing_host([MissionStep(0.1, "walk", {"yaw_rate_radps": 0.08})], gait)
    yaws, body_yaws, weights = [], [], []
    # tripod with a 1 s arch: each tripod swings for 1 s in a 2 s cycle, so by 2.6 s the second
    # tripod has stood through the turn, swung and landed again, and the first is in its second swing
    for k in range(int(2.6 / DT)):
        t = k * DT
        out = host.tick(t)
        yaws.append([r.pose[5] for r in out.references])
        body_yaws.append(host.walk_body_pose()[5] if host.mode is RobotMode.WALKING else 0.0)
        weights.append(host.stance_mask(t))
    yaws, body_yaws, weights = np.array(yaws), np.array(body_yaws), np.array(weights)
    assert body_yaws[-1] > 0.15                                     # it turned
    world = yaws + body_yaws[:, None]
    for i in range(6):
        down = weights[:, i] > 0
        edges = np.flatnonzero(np.diff(np.concatenate([[0], down.astype(int), [0]])))
        for s, e in zip(edges[::2], edges[1::2], strict=True):
            # on the ground the foot's world heading stays what it landed with (round-off only)
            assert np.ptp(world[s:e, i]) < 1e-9, (i, s, e)
    assert np.max(np.abs(np.diff(yaws, axis=0))) < 0.08 * DT * 3     # no jump: at most ~3x the body's yaw rate
    assert np.max(np.abs(yaws)) > 0.02                                # the feet did twist against the body


def test_steps_run_in_time_order_and_a_waiting_step_holds_back_the_later_ones() -> None:
    # the wheel step at 0.6 s waits for the braking that ends at 1.0 s; the stop at 2.0 s comes after it
    host = standing_host([MissionStep(0.0, "wheel", {"vx_mps": 0.3}), MissionStep(0.5, "stop"),
                          MissionStep(0.6, "wheel", {"vx_mps": 0.2}), MissionStep(2.0, "stop")])
    _, modes, _, _ = run(host, 6.0, done=standing_again)
    names = [m.value for m in modes]
    # wheel -> standing -> wheel -> standing, in that order
    changes = [names[0]] + [b for a, b in zip(names, names[1:], strict=False) if a != b]
    assert changes == ["wheel", "standing", "wheel", "standing"], changes
    # overdue steps run in order on the same tick: a wheel start and a stop right behind it
    host = standing_host([MissionStep(0.0, "wheel", {"vx_mps": 0.3}), MissionStep(0.5, "stop"),
                          MissionStep(0.6, "wheel", {"vx_mps": 0.2}), MissionStep(0.7, "stop")])
    _, modes, _, speeds = run(host, 3.0, done=standing_again)
    assert modes[-1] is RobotMode.STANDING and not host.pending and np.all(speeds[-1] == 0.0)


def test_a_refused_wheel_command_leaves_the_host_standing_and_unchanged() -> None:
    host = standing_host([MissionStep(0.0, "wheel", {"yaw_rate_radps": 0.2}), MissionStep(0.0, "stop")])
    before = host.body_reference(0.0)[0]
    with pytest.raises(HostStateError, match="cannot turn the robot in place"):
        host.tick(0.0)
    assert host.mode is RobotMode.STANDING and host.wheels is None
    assert np.array_equal(host.body_reference(0.0)[0], before)
    assert [s.action for s in host.pending] == ["stop"]          # the step behind it is not lost


def test_a_walk_refuses_feet_off_the_neutral_stance_and_turns_beyond_the_foot_yaw_limit() -> None:
    host = standing_host([])
    host.footholds[2, 0] += 0.01                                    # one foot 10 mm forward
    with pytest.raises(HostStateError, match="leg 2's foot is 10.0 mm off the neutral stance"):
        host.start_walking(0.0, GaitConfig(), np.array([0.05, 0.0, 0.0]))
    assert host.mode is RobotMode.STANDING
    host = standing_host([])
    # wave: 15 s stance; 0.04 rad/s twists a stance foot 35 deg
    with pytest.raises(HostStateError, match="beyond the 25 deg foot yaw limit"):
        host.start_walking(0.0, GaitConfig(gait="wave"), np.array([0.0, 0.0, 0.04]))


@pytest.mark.parametrize("key, value, match", [
    ("wheel_accel_mps2", 0.0, r"host.wheel_accel_mps2 must be > 0, got 0.0"),
    ("load_filter_s", -0.02, r"host.load_filter_s must be > 0, got -0.02"),
    ("clearance_m", -0.001, r"host.clearance_m must be >= 0, got -0.001"),
    ("clearance_s", math.nan, r"host.clearance_s must be a finite number, got nan"),
    ("max_lift_m", True, r"host.max_lift_m must be a finite number, got True"),
    ("level_gain_1ps", "2", r"host.level_gain_1ps must be a finite number, got '2'"),
    ("max_steer_rad", 1.6, r"host.max_steer_rad must be below pi/2 rad \(90 deg\), got 1.6 rad \(91.7 deg\)"),
])
def test_host_config_refuses_bad_values_naming_key_value_and_limit(key: str, value: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        HostConfig(**{key: value})


def test_host_config_refuses_unknown_keys_and_is_read_only() -> None:
    with pytest.raises(ConfigError, match=r"unknown host config keys \['wheel_accel'\]; known keys: \["):
        HostConfig.from_mapping({"wheel_accel": 0.5})
    assert HostConfig.from_mapping({"clearance_m": 0.0}).clearance_m == 0.0
    # a host holds its own config, which nobody changes under it
    assert HostConfig().wheel_accel_mps2 == 0.25
    host = standing_host([], config=HostConfig(wheel_accel_mps2=0.5))
    assert host.config.wheel_accel_mps2 == 0.5
    with pytest.raises(dataclasses.FrozenInstanceError):
        host.config.wheel_accel_mps2 = 1.0  # type: ignore[misc]


def test_a_host_config_value_changes_the_behaviour() -> None:
    # the wheel speed ramp: 0.3 m/s reached after 1.2 s at the default 0.25 m/s^2, after 0.6 s at 0.5 m/s^2
    steps = [MissionStep(0.0, "wheel", {"vx_mps": 0.3})]
    r = RobotConfig().wheel_radius_m
    speeds = {}
    for accel in (0.25, 0.5):
        host = standing_host(steps, config=HostConfig(wheel_accel_mps2=accel))
        speeds[accel] = run(host, 0.8)[3][:, 0]
    k = int(0.7 / DT)
    assert speeds[0.5][k] == pytest.approx(0.3 / r, rel=1e-12)
    # the default ramp is half way plus 0.1 s there: 0.25 m/s^2 * (0.7 s - one tick) / r
    assert speeds[0.25][k] == pytest.approx(0.25 * (0.7 - DT) / r, rel=1e-9)
    # and a walk may not start with a foot further off the neutral stance than neutral_tolerance_m
    host = standing_host([], config=HostConfig(neutral_tolerance_m=0.02))
    host.footholds[2, 0] += 0.01
    host.start_walking(0.0, GaitConfig(), np.array([0.05, 0.0, 0.0]))
    assert host.mode is RobotMode.WALKING


def test_the_docs_list_every_host_key_with_its_default() -> None:
    import dataclasses
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "walking.md").read_text()
    rows = dict(re.findall(r"^\| `(\w+)` \| ([0-9.e+-]+)", text, flags=re.M))
    for f in dataclasses.fields(HostConfig):
        assert f.name in rows, f"docs/walking.md's [host] table lacks {f.name}"
        # the table rounds to 4 significant digits
        assert float(rows[f.name]) == pytest.approx(f.default, rel=1e-3), f.name
