"""Tests of the whole PyBullet robot (sim/pybullet_robot.py, its config, terrain, URDF and rendering).

Each world is a DIRECT PyBullet server built in about 0.1 s; a control tick (0.5 ms of
simulated time) costs about 1 ms, so the file runs in about 12 s on 2 cores (-m 'not slow'),
30 s with the slow runs. ``NAZA_TEST_COUNT`` scales the number of seeded random foot poses.
The runs that show what constant thrusts cannot do (a driven robot falls) and the 3 s closure
drift are marked slow. Figures quoted in docs/pybullet-robot.md come from these runs and from
``python bench/robot_rtf.py``.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import struct
import subprocess
import sys
from collections.abc import Iterator

import numpy as np
import pybullet
import pytest
from pybullet_utils import bullet_client

from legs.config import GRAVITY_MPS2
from legs.errors import ConfigError, NonFiniteInputError, WorkspaceError
from legs.interfaces import LegSensors
from legs.kinematics import Kinematics
from robot.config import RobotConfig
from robot.tick import RobotPlant
from sim.bullet_plant import BulletPlant
from sim.length_hold import LengthHold
from sim.pybullet_robot import PyBulletRobot
from sim.render import render_png
from sim.urdf import export_urdf
from sim.world_config import ImuNoise, PyBulletRobotConfig, Terrain, TerrainStep
from tests.conftest import random_count, random_workspace_poses

ROBOT = RobotConfig()
SEED = 20240612
N_POSES = random_count(6)
HOLD_BOUND_M = 1e-5
"""Open-loop hold bound over 0.5 s (m, and rad for the angles): with constant thrusts nothing
pulls the body back, so a force imbalance dF drifts it by dF / M t^2 / 2; 10 um in 0.5 s is an
imbalance of 8e-6 of the weight (the statics are exact to about 1e-9 of it). Measured: below
1 um, from the solver's residual and the contacts' 3 nm penetration."""


@pytest.fixture(scope="module")
def robot() -> Iterator[PyBulletRobot]:
    """One world shared by the tests that reset it before use."""
    with PyBulletRobot(ROBOT) as plant:
        yield plant


def stand(plant: PyBulletRobot) -> np.ndarray:
    """Reset standing at neutral and apply the static thrusts; return them ``(n_legs, 6)``."""
    plant.reset(0.0)
    thrusts = plant.static_thrusts_n()
    plant.apply(thrusts)
    return thrusts


def truth(sensors: LegSensors) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth foot pose ``(6,)`` and twist ``(6,)`` of a simulated reading (never None here)."""
    assert sensors.true_pose is not None and sensors.true_twist is not None
    return sensors.true_pose, sensors.true_twist


def lengths(plant: PyBulletRobot) -> np.ndarray:
    """Actuator lengths ``(n_legs, 6)`` from the encoders."""
    return np.array([s.lengths_m for s in plant.read()])


# 0. Contract -------------------------------------------------------------------------
def test_implements_robot_plant_protocol(robot: PyBulletRobot) -> None:
    """The world as a BulletPlant satisfies the runtime-checkable RobotPlant protocol, sized by the robot model."""
    plant = BulletPlant(robot, ROBOT)
    assert isinstance(plant, RobotPlant)
    assert plant.n_legs == robot.n_legs == ROBOT.n_legs == 6
    assert plant.sample_time_s == robot.sample_time_s == pytest.approx(5e-4)
    readings = robot.read()
    assert len(readings) == robot.n_legs
    assert all(s.lengths_m.shape == (ROBOT.leg.n_actuators,) for s in readings)


def test_unknown_option_and_bad_values_are_rejected() -> None:
    """A misspelt option names itself; out-of-range options name the field."""
    with pytest.raises(ConfigError, match="unknown PyBulletRobot options \\['frication'\\]"):
        PyBulletRobot(ROBOT, frication=False)
    with pytest.raises(ConfigError, match="substeps"):
        PyBulletRobotConfig(substeps=0)
    with pytest.raises(ConfigError, match="contact_erp"):
        PyBulletRobotConfig(contact_erp=2.0)
    with pytest.raises(ConfigError, match="imu_noise.angle_rad"):
        ImuNoise(angle_rad=-1.0)
    with pytest.raises(ConfigError, match="Terrain.kind"):
        Terrain(kind="mud")
    with pytest.raises(ConfigError, match="needs at least one TerrainStep"):
        Terrain(kind="steps")
    with pytest.raises(ConfigError, match="rectangular grid"):
        Terrain(kind="heightfield", heights_m=((0.0, 0.1), (0.0,)))


def test_close_and_context_manager() -> None:
    """The context manager disconnects; a closed plant refuses to advance."""
    with PyBulletRobot(ROBOT) as plant:
        plant.advance()
    with pytest.raises(RuntimeError, match="closed"):
        plant.advance()
    plant.close()                                             # idempotent


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is for X11/Wayland")
def test_gui_without_a_display_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """gui=True on a headless machine fails clearly instead of crashing PyBullet."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ConfigError, match="gui=True needs a display"):
        PyBulletRobot(ROBOT, gui=True)


def test_json_output_is_not_corrupted_by_pybullet() -> None:
    """The benchmark's --json stdout parses: PyBullet's connect chatter goes to /dev/null."""
    root = pathlib.Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    out = subprocess.run([sys.executable, str(root / "bench" / "robot_rtf.py"), "--seconds", "0.005", "--json"],
                         capture_output=True, text=True, check=True, env=env, timeout=120)
    figures = json.loads(out.stdout)
    assert figures["ticks"] == 10
    assert figures["closure_error_max_m"] < 1e-6


# 1. Reset ----------------------------------------------------------------------------
def test_reset_at_neutral_closes_the_loops_with_wheels_on_the_ground(robot: PyBulletRobot) -> None:
    """Neutral reset: closures < 1e-6 m, every wheel touching flat ground, body at the standing height."""
    readings = robot.reset(0.75)
    assert robot.closure_error_m() < 1e-6
    np.testing.assert_allclose(robot.wheel_clearance_m(), 0.0, atol=1e-9)
    pose, twist = robot.body_state()
    np.testing.assert_allclose(pose, robot.standing_body_pose(), atol=1e-12)
    assert pose[2] == pytest.approx(ROBOT.standing_height_m(), abs=1e-12)
    np.testing.assert_allclose(twist, 0.0, atol=1e-12)
    ik = Kinematics(ROBOT.leg).inverse(ROBOT.leg.neutral_pose())
    for s in readings:
        assert s.t_s == 0.75
        np.testing.assert_allclose(s.lengths_m, ik.lengths_m, atol=1e-6)
        true_pose, true_twist = truth(s)
        np.testing.assert_allclose(true_pose, ROBOT.leg.neutral_pose(), atol=1e-9)
        np.testing.assert_allclose(s.rates_mps, 0.0, atol=1e-12)
        np.testing.assert_allclose(true_twist, 0.0, atol=1e-12)
    assert robot.wheel_modes() == [("locked", 0.0)] * robot.n_legs


def test_reset_at_random_foot_poses_matches_inverse_kinematics(robot: PyBulletRobot) -> None:
    """Feet at random workspace poses (body raised clear of the ground): lengths = IK, loops closed."""
    rng = np.random.default_rng(SEED)
    body = robot.standing_body_pose() + np.array([0.3, -0.2, 0.3, 0.05, -0.04, 0.6])
    kin = Kinematics(ROBOT.leg)
    for _ in range(N_POSES):
        feet = random_workspace_poses(ROBOT.leg, rng, robot.n_legs)
        readings = robot.reset(0.0, body, feet)
        assert robot.closure_error_m() < 1e-6
        for k, s in enumerate(readings):
            np.testing.assert_allclose(truth(s)[0], feet[k], atol=1e-9)
            np.testing.assert_allclose(s.lengths_m, kin.inverse(feet[k]).lengths_m, atol=1e-6)
    np.testing.assert_allclose(robot.body_state()[0], body, atol=1e-9)


@pytest.mark.parametrize("dz_m", [-0.06, 0.0, 0.08])
def test_standing_body_pose_puts_every_wheel_on_flat_ground(robot: PyBulletRobot, dz_m: float) -> None:
    """For a foot height other than neutral, the standing pose still sets every wheel on z = 0."""
    foot_z = ROBOT.leg.neutral_pose()[2] + dz_m
    robot.reset(0.0, robot.standing_body_pose(foot_z), robot.standing_foot_poses(foot_z))
    np.testing.assert_allclose(robot.wheel_clearance_m(), 0.0, atol=1e-9)
    np.testing.assert_allclose(robot.wheel_contact_points_m()[:, 2], 0.0, atol=1e-12)
    assert robot.standing_body_pose(foot_z)[2] == pytest.approx(ROBOT.standing_height_m(foot_z))


# 2. Holding with static thrusts ------------------------------------------------------
@pytest.mark.parametrize(("payload_kg", "friction"), [(0.0, True), (400.0, False)])
def test_static_thrusts_hold_the_standing_robot(payload_kg: float, friction: bool) -> None:
    """Constant static thrusts, wheels locked, 0.5 s: the body stays within 10 um, loops closed."""
    with PyBulletRobot(RobotConfig(payload_kg=payload_kg), friction=friction) as plant:
        stand(plant)
        pose0, _ = plant.body_state()
        worst_closure = 0.0
        for tick in range(1000):
            plant.advance()
            if tick % 100 == 99:
                worst_closure = max(worst_closure, plant.closure_error_m())
                assert plant.foot_contacts()[0].all()
        pose, twist = plant.body_state()
        assert np.abs(pose[:3] - pose0[:3]).max() < HOLD_BOUND_M
        assert np.abs(pose[3:] - pose0[3:]).max() < HOLD_BOUND_M          # rad (10 um over a 1 m base)
        assert np.abs(twist).max() < 1e-4
        assert worst_closure < 1e-4
        assert plant.body_contact_n() == 0.0


def test_symmetric_layout_shares_the_weight_equally(robot: PyBulletRobot) -> None:
    """On the default (symmetric) layout every wheel carries a sixth and every thrust is the same."""
    thrusts = stand(robot)
    ground = robot.ground_reactions_n()
    weight = robot.masses_kg()["total"] * GRAVITY_MPS2
    np.testing.assert_allclose(ground[:, 2], weight / robot.n_legs, rtol=1e-7)          # float-rounded joints
    np.testing.assert_allclose(ground[:, :2], 0.0, atol=1e-6)
    assert np.ptp(thrusts) < 1e-6
    assert thrusts.min() > 0.0                                  # pushing: the legs carry the body


def test_asymmetric_layout_distributes_the_weight_by_least_squares() -> None:
    """Hips moved off the symmetric hexagon: the least-norm ground forces still balance and hold the robot."""
    hips = ((0.9, 0.5, -0.10), (0.1, 0.75, -0.10), (-0.7, 0.55, -0.10),
            (-0.85, -0.6, -0.10), (0.05, -0.7, -0.10), (0.8, -0.45, -0.10))
    with PyBulletRobot(RobotConfig(hip_positions_m=hips, payload_kg=150.0)) as plant:
        stand(plant)
        ground = plant.ground_reactions_n()
        com = plant.centre_of_mass_m()
        contacts = plant.wheel_contact_points_m()
        weight = plant.masses_kg()["total"] * GRAVITY_MPS2
        np.testing.assert_allclose(ground.sum(axis=0), [0.0, 0.0, weight], atol=1e-6)
        np.testing.assert_allclose(np.cross(contacts - com, ground).sum(axis=0), 0.0, atol=1e-6)
        assert np.ptp(ground[:, 2]) > 1.0                        # not equal shares any more
        pose0, _ = plant.body_state()
        for _ in range(400):
            plant.advance()
        assert np.abs(plant.body_state()[0] - pose0).max() < HOLD_BOUND_M


# 3. Statics --------------------------------------------------------------------------
def test_vertical_thrusts_balance_the_weight_carried(robot: PyBulletRobot) -> None:
    """Standing on static thrusts: the thrusts' vertical sum carries body + payload + the actuators' hang.

    Stated tolerance: the thrusts' vertical sum may exceed the body and payload weight by at
    most the weight of all cylinders and pistons (the only masses between the body and the
    actuators' force lines: for vertical actuators the cylinders hang on the body joints, the
    pistons on the platform). Computed from the rigid-body statics, the hang accounts for the
    difference to 1e-5 of the robot's weight (two derivations: the platform's balance, which
    gives the thrusts, and the body's, which gives the hang), and the wheels' normal forces
    add up to the whole weight.
    """
    stand(robot)
    for _ in range(200):
        robot.advance()
    balance = robot.weight_carried_n()
    bypass = balance.actuator_vertical_n - balance.carried_weight_n
    assert 0.0 <= bypass <= balance.actuator_weight_n
    assert 0.5 * balance.actuator_weight_n < balance.actuator_hang_n < balance.actuator_weight_n
    assert abs(balance.residual_n) < 1e-5 * balance.total_weight_n
    assert balance.contact_normal_n == pytest.approx(balance.total_weight_n, rel=1e-4)
    masses = robot.masses_kg()
    assert masses["total"] == pytest.approx(ROBOT.total_mass_kg() + masses["crosses"], rel=1e-12)
    contacts, normals = robot.foot_contacts()
    assert contacts.all()
    np.testing.assert_allclose(normals, balance.total_weight_n / robot.n_legs, rtol=1e-3)


# 4. Determinism ----------------------------------------------------------------------
def _scripted_run(ticks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with PyBulletRobot(ROBOT, imu_noise=ImuNoise(angle_rad=1e-3, seed=7)) as plant:
        static = stand(plant)
        law = LengthHold(static, lengths(plant), stiffness_npm=5e3, damping_nspm=300.0)
        plant.set_wheel_mode(1, "velocity", 1.5)
        phase = np.arange(static.size).reshape(static.shape)
        for tick in range(ticks):
            thrusts = law.update(plant.read()) + 20.0 * np.sin(0.02 * tick + phase)
            plant.apply(thrusts)
            plant.advance()
        readings = plant.read()
        pose, twist = plant.body_state()
        imu_pose, _ = plant.imu()
        state = np.concatenate([np.ravel([np.concatenate([s.lengths_m, s.rates_mps, *truth(s)])
                                          for s in readings]), pose, twist])
        return state, imu_pose, plant.foot_world_poses()


def test_two_fresh_worlds_step_identically() -> None:
    """Same inputs, two fresh worlds: bitwise identical states, feet and IMU noise."""
    a = _scripted_run(300)
    b = _scripted_run(300)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


# 5. Bad input ------------------------------------------------------------------------
def test_robot_config_refuses_negative_mass_and_overlapping_legs() -> None:
    """The robot model raises ConfigError on a negative mass and on legs whose bases overlap."""
    with pytest.raises(ConfigError, match="body_mass_kg"):
        RobotConfig(body_mass_kg=-1.0)
    crowded = ((0.30, 0.55, -0.1), (0.0, 0.70, -0.1), (-0.80, 0.55, -0.1),
               (-0.80, -0.55, -0.1), (0.0, -0.70, -0.1), (0.80, -0.55, -0.1))
    with pytest.raises(ConfigError, match="legs 0 and 1 overlap"):
        RobotConfig(hip_positions_m=crowded)


def test_unreachable_foot_pose_raises_before_anything_moves(robot: PyBulletRobot) -> None:
    """A foot below the stroke raises WorkspaceError naming the leg; the world is left untouched."""
    stand(robot)
    for _ in range(10):
        robot.advance()
    before = (robot.t_s, robot.body_state()[0], lengths(robot), robot.actuator_forces_n())
    feet = robot.standing_foot_poses()
    feet[2, 2] -= 0.40
    with pytest.raises(WorkspaceError, match="leg 2: actuator .* above the stroke limit"):
        robot.reset(0.0, robot.standing_body_pose(), feet)
    with pytest.raises(WorkspaceError, match="inside the terrain"):
        robot.reset(0.0, robot.standing_body_pose() - np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="foot_poses_leg must have shape"):
        robot.reset(0.0, None, np.zeros((5, 6)))
    after = (robot.t_s, robot.body_state()[0], lengths(robot), robot.actuator_forces_n())
    for x, y in zip(before, after, strict=True):
        np.testing.assert_array_equal(x, y)


def test_bad_thrusts_raise_naming_the_leg(robot: PyBulletRobot) -> None:
    """NaN thrust names the leg and the actuator; wrong shapes and bad wheel modes raise ValueError."""
    robot.reset(0.0)
    thrusts = np.zeros((robot.n_legs, robot.n_actuators))
    thrusts[3, 4] = math.nan
    with pytest.raises(NonFiniteInputError, match=r"leg 3 \(rear-right\) thrust .* actuators \[4\]"):
        robot.apply(thrusts)
    with pytest.raises(ValueError, match=r"thrusts must have shape \(6, 6\)"):
        robot.apply(np.zeros((6, 5)))
    with pytest.raises(ValueError, match="thrusts must be"):
        robot.apply([np.zeros(6)] * 5 + [np.zeros(4)])
    robot.apply([np.full(6, 1.0)] * 6)                          # a list of (6,) arrays is fine
    np.testing.assert_array_equal(robot.actuator_forces_n(), 1.0)
    with pytest.raises(ValueError, match="wheel mode"):
        robot.set_wheel_mode(0, "spin")
    with pytest.raises(ValueError, match="leg must be an integer"):
        robot.set_wheel_mode(6, "locked")
    with pytest.raises(NonFiniteInputError, match="leg 0 .* wheel speed"):
        robot.set_wheel_mode(0, "velocity", math.inf)


# 6. Wheel mode -----------------------------------------------------------------------
def test_driven_wheels_move_the_robot_at_wheel_radius_times_speed() -> None:
    """Wheels at 2 rad/s: the standing robot rolls forward at about r w = 0.3 m/s.

    Constant thrusts alone cannot do it (test_constant_thrusts_cannot_hold_a_driven_robot):
    the force law adds a length spring-damper (K = 2e4 N/m, D = 1e3 N s/m) to the static thrusts.
    """
    speed = 2.0
    with PyBulletRobot(ROBOT) as plant:
        law = LengthHold(stand(plant), lengths(plant), stiffness_npm=2e4, damping_nspm=1e3)
        pose0, _ = plant.body_state()
        x_at_1s = 0.0
        for tick in range(1, 3201):
            if tick <= 801:                                     # ramp to the speed over 0.4 s
                for k in range(plant.n_legs):
                    plant.set_wheel_mode(k, "velocity", speed * min(1.0, tick / 800))
            plant.apply(law.update(plant.read()))
            plant.advance()
            if tick == 2000:
                x_at_1s = plant.body_state()[0][0]
        pose, twist = plant.body_state()
        mean_speed = (pose[0] - x_at_1s) / 0.6                  # the legs' sway averages out over 0.6 s
        assert mean_speed == pytest.approx(ROBOT.wheel_radius_m * speed, rel=0.05)
        assert twist[0] == pytest.approx(ROBOT.wheel_radius_m * speed, rel=0.15)
        assert abs(pose[1] - pose0[1]) < 1e-3 and abs(pose[5]) < 1e-3          # straight ahead
        assert abs(pose[2] - pose0[2]) < 1e-3
        np.testing.assert_allclose(plant.wheel_speeds(), speed, atol=0.05)
        assert plant.foot_contacts()[0].all()
        assert plant.closure_error_m() < 1e-5


@pytest.mark.slow
def test_constant_thrusts_cannot_hold_a_driven_robot() -> None:
    """With only the static thrusts, driven wheels push the feet ahead of the body and the robot falls."""
    with PyBulletRobot(ROBOT) as plant:
        stand(plant)
        for tick in range(1, 2001):
            for k in range(plant.n_legs):
                plant.set_wheel_mode(k, "velocity", 2.0 * min(1.0, tick * plant.sample_time_s / 0.5))
            plant.advance()
        feet_x = np.array([truth(s)[0][0] for s in plant.read()])
        assert feet_x.min() > 0.2                              # the feet ran 0.2 m ahead of their hips


# Sensing -----------------------------------------------------------------------------
def test_true_twist_gives_the_actuator_rates(robot: PyBulletRobot) -> None:
    """In motion, each leg's rates equal J_p^T true_twist (the twist is the foot's relative to N_k)."""
    static = stand(robot)
    law = LengthHold(static, lengths(robot), stiffness_npm=0.0, damping_nspm=0.0)
    phase = np.arange(static.size).reshape(static.shape)
    for tick in range(120):
        robot.apply(law.update(robot.read()) + 60.0 * np.sin(0.05 * tick + phase))
        robot.advance()
    kin = Kinematics(ROBOT.leg)
    body_twist = robot.body_state()[1]
    assert np.abs(body_twist).max() > 1e-3                    # the body moves too
    for s in robot.read():
        true_pose, true_twist = truth(s)
        predicted = kin.jacobian(kin.inverse(true_pose)).T @ true_twist
        np.testing.assert_allclose(s.rates_mps, predicted, atol=1e-6 + 1e-3 * np.abs(s.rates_mps).max())


def test_imu_noise_is_seeded_and_has_the_configured_spread() -> None:
    """Noise-free IMU = body_state; with noise, the spread matches and a reset replays the same draws."""
    noise = ImuNoise(position_m=1e-3, angle_rad=2e-3, velocity_mps=3e-3, rate_radps=4e-3, seed=11)
    with PyBulletRobot(ROBOT, imu_noise=noise) as plant:
        truth_pose, truth_twist = plant.body_state()
        draws = np.array([np.concatenate(plant.imu()) for _ in range(3000)])
        errors = draws - np.concatenate([truth_pose, truth_twist])
        std = np.repeat([1e-3, 2e-3, 3e-3, 4e-3], 3)
        np.testing.assert_allclose(errors.std(axis=0), std, rtol=0.1)
        plant.reset(0.0)
        np.testing.assert_array_equal(np.concatenate(plant.imu()), draws[0])
    with PyBulletRobot(ROBOT) as plant:
        for a, b in zip(plant.imu(), plant.body_state(), strict=True):
            np.testing.assert_array_equal(a, b)


def test_feet_in_the_air_show_no_contact(robot: PyBulletRobot) -> None:
    """Raised 5 cm, no wheel touches: contacts False and zero normal force; standing, all True."""
    stand(robot)
    robot.advance()
    assert robot.foot_contacts()[0].all()
    robot.reset(0.0, robot.standing_body_pose() + np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0]))
    robot.advance()
    contacts, normals = robot.foot_contacts()
    assert not contacts.any()
    np.testing.assert_array_equal(normals, 0.0)
    np.testing.assert_allclose(robot.wheel_clearance_m(), 0.05, atol=1e-4)


# Terrain -----------------------------------------------------------------------------
def test_steps_terrain_lifts_the_wheel_above_it() -> None:
    """A 5 cm box under leg 0: with the body 5 cm up, wheel 0 touches it and the others hang 5 cm."""
    hip = ROBOT.hips_m()[0]
    terrain = Terrain(kind="steps", steps=(TerrainStep(centre_m=(hip[0], hip[1]), size_m=(0.6, 0.6), height_m=0.05),))
    with PyBulletRobot(ROBOT, terrain=terrain) as plant:
        with pytest.raises(WorkspaceError, match="leg 0 .* inside the terrain"):
            plant.reset(0.0)
        raised = plant.standing_body_pose() + np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0])
        plant.reset(0.0, raised)
        clearance = plant.wheel_clearance_m()
        assert clearance[0] == pytest.approx(0.0, abs=1e-6)
        np.testing.assert_allclose(clearance[1:], 0.05, atol=1e-6)


def test_heightfield_terrain_sits_at_its_heights() -> None:
    """A flat 4 cm height field under the robot: the standing pose raised 4 cm puts every wheel on it."""
    grid = tuple(tuple(0.04 for _ in range(41)) for _ in range(31))
    with PyBulletRobot(ROBOT, terrain=Terrain(kind="heightfield", heights_m=grid, cell_size_m=0.1)) as plant:
        plant.reset(0.0, plant.standing_body_pose() + np.array([0.0, 0.0, 0.04, 0.0, 0.0, 0.0]))
        np.testing.assert_allclose(plant.wheel_clearance_m(), 0.0, atol=1e-6)


# Export and rendering ----------------------------------------------------------------
def test_export_urdf_loads_in_pybullet(tmp_path: pathlib.Path, robot: PyBulletRobot) -> None:
    """The exported body and foot load with the model's masses; the closures list all 36 joints."""
    paths = export_urdf(robot, tmp_path / "model")
    client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_USE_IMPLICIT_CYLINDER
        body = client.loadURDF(paths["body"], flags=flags)
        foot = client.loadURDF(paths["foot"], flags=flags)
        assert client.getDynamicsInfo(body, -1)[0] == pytest.approx(ROBOT.body_mass_kg)
        names = [client.getJointInfo(foot, j)[1].decode() for j in range(client.getNumJoints(foot))]
        assert names.count("wheel") == 1 and len(names) == 1 + 3 * ROBOT.leg.n_actuators
        foot_mass = client.getDynamicsInfo(foot, -1)[0] + sum(
            client.getDynamicsInfo(foot, j)[0] for j in range(client.getNumJoints(foot)))
        assert foot_mass == pytest.approx(ROBOT.leg_mass_kg() + 6e-4, rel=1e-9)
    finally:
        client.disconnect()
    with open(paths["closures"], encoding="utf-8") as fh:
        doc = json.load(fh)
    assert len(doc["closures"]) == robot.n_legs * robot.n_actuators
    first = doc["closures"][0]
    assert (first["parent"], first["parent_link"], first["child"]) == ("foot0", "cylinder0", "body")
    a0 = ROBOT.hips_m()[0] + ROBOT.hip_rotation(0) @ ROBOT.leg.base_joints_m()[0]
    np.testing.assert_allclose(first["child_point_link_frame_m"], a0)
    assert doc["dof"] == {"body_multibody": 6, "foot_multibody": 25, "coordinates": 156, "closure_equations": 108,
                          "mechanism": 48}


def _png_size(path: pathlib.Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def test_render_png_and_frames_of_a_run(tmp_path: pathlib.Path) -> None:
    """render_png writes a PNG of the asked size; frames_dir writes one frame per frame_period_s."""
    with PyBulletRobot(ROBOT, frames_dir=str(tmp_path / "frames"), frame_period_s=0.004,
                       frame_size_px=(64, 48)) as plant:
        path = render_png(plant, tmp_path / "still.png", 80, 60)
        assert _png_size(pathlib.Path(path)) == (80, 60)
        stand(plant)
        for _ in range(17):                                     # 8.5 ms: frames at 0.5, 4.0, 8.0 ms
            plant.advance()
        frames = sorted((tmp_path / "frames").glob("frame_*.png"))
        assert [f.name for f in frames] == ["frame_00000.png", "frame_00001.png", "frame_00002.png"]
        assert _png_size(frames[0]) == (64, 48)


@pytest.mark.slow
def test_closure_drift_over_three_seconds_of_motion() -> None:
    """3 s of 60 N thrust sines on the standing robot: the 36 closures drift less than 1e-5 m."""
    with PyBulletRobot(ROBOT) as plant:
        static = stand(plant)
        law = LengthHold(static, lengths(plant), stiffness_npm=5e3, damping_nspm=300.0)
        phase = np.arange(static.size).reshape(static.shape)
        worst = 0.0
        for tick in range(6000):
            plant.apply(law.update(plant.read()) + 60.0 * np.sin(2 * np.pi * 2.0 * tick * 5e-4 + phase))
            plant.advance()
            if tick % 100 == 0:
                worst = max(worst, plant.closure_error_m())
        assert worst < 1e-5
