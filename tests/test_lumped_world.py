"""The lumped legs (physics profile ``lumped``): the compiled geometry, the statics, the readings, a walk."""

from __future__ import annotations

import numpy as np
import pytest

from legs.config import GRAVITY_MPS2, LegConfig
from legs.kinematics import Kinematics
from legs.rotation import exp_so3, matrix_to_rpy
from robot.config import RobotConfig
from sim._quiet import pybullet
from sim.bullet_common import actuator_friction_n
from sim.length_hold import LengthHold
from sim.lumped_kernels import const_offsets, lumped_legs, lumped_step, out_offsets, quaternion_matrix
from sim.lumped_robot import LumpedRobot
from sim.pybullet_robot import PyBulletRobot
from sim.world_config import PyBulletRobotConfig
from tests.conftest import random_count
from tests.test_sensor_kernels import ref_leg_frame_states

REL = 1e-12
LUMPED = PyBulletRobotConfig().with_physics("lumped")
ROBOT = RobotConfig(payload_kg=400.0)


def _quaternion(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def ref_matrix(q: np.ndarray) -> np.ndarray:
    """The rotation of a unit quaternion [x, y, z, w], the textbook form."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def ref_lumped_legs(states, a_body, b_plat, hip_rot, hip_in_leg, thrust, friction, leg, v_s, slope_dt):  # noqa: ANN001, ANN201
    """The lumped legs' geometry in plain numpy (sim/lumped_kernels.py's docstring)."""
    rot = np.array([ref_matrix(s[3:7]) for s in states])
    p, v, w = states[:, 0:3], states[:, 7:10], states[:, 10:13]
    ra = np.einsum("ij,kaj->kai", rot[0], a_body)                       # (n, 6, 3)
    rb = np.einsum("kij,aj->kai", rot[1:], b_plat)
    d = (p[1:, None, :] + rb) - (p[0] + ra)
    lengths = np.linalg.norm(d, axis=2)
    units = d / lengths[:, :, None]
    vel_b = v[1:, None, :] + np.cross(w[1:, None, :], rb)
    vel_a = v[0] + np.cross(w[0], ra)
    rates = np.einsum("kai,kai->ka", units, vel_b - vel_a)
    fr = actuator_friction_n(leg, v_s, rates, thrust, slope_dt[:, None]) if friction else np.zeros_like(thrust)
    forces = (thrust + fr)[:, :, None] * units
    wrench_feet = np.concatenate([forces.sum(axis=1), np.cross(rb, forces).sum(axis=1)], axis=1)
    wrench_body = np.concatenate([-forces.sum(axis=(0, 1)), -np.cross(ra, forces).sum(axis=(0, 1))])
    frames = ref_leg_frame_states(p[0], rot[0], v[0], w[0], p[1:], rot[1:], v[1:], w[1:], hip_rot, hip_in_leg)
    return {"rot": rot, "lengths": lengths, "rates": rates, "friction": fr, "wrench_feet": wrench_feet,
            "wrench_body": wrench_body, "leg_frames": frames}


def _close(got: np.ndarray, ref: np.ndarray) -> None:
    scale = max(float(np.max(np.abs(ref))), 1e-300)
    assert float(np.max(np.abs(got - ref))) <= REL * scale


# The kernel ---------------------------------------------------------------------------
def test_quaternion_matrix_is_pybullets(rng: np.random.Generator) -> None:
    """The kernel's rotation equals PyBullet's getMatrixFromQuaternion and the textbook form (unit quaternions)."""
    out = np.empty((3, 3))
    for _ in range(random_count(50)):
        q = _quaternion(rng)
        quaternion_matrix(q, out)
        _close(out, np.array(pybullet.getMatrixFromQuaternion(q.tolist())).reshape(3, 3))
        _close(out, ref_matrix(q))


@pytest.mark.parametrize("friction", [True, False])
def test_the_kernel_matches_the_numpy_reference(rng: np.random.Generator, friction: bool) -> None:
    """Random body and feet states and thrusts: every output within 1e-12 of its size (max norm)."""
    leg = LegConfig()
    n, m = 6, 6
    law = np.array([leg.static_friction_coeff, leg.dynamic_friction_coeff, leg.friction_preload_n,
                    leg.friction_velocity_mps, 0.01])
    for _ in range(random_count(100)):
        states = np.empty((n + 1, 13))
        states[0, 0:3] = rng.normal(size=3)
        states[1:, 0:3] = states[0, 0:3] + rng.normal(size=(n, 3)) * 0.8
        for j in range(n + 1):
            states[j, 3:7] = _quaternion(rng)
        states[:, 7:10] = rng.normal(size=(n + 1, 3)) * 0.05
        states[:, 10:13] = rng.normal(size=(n + 1, 3)) * 0.1
        a_body = rng.normal(size=(n, m, 3))
        b_plat = rng.normal(size=(m, 3)) * 0.2
        hip_rot = np.array([exp_so3(np.array([0.0, 0.0, a])) for a in rng.uniform(-np.pi, np.pi, n)])
        hip_in_leg = rng.normal(size=(n, 3))
        thrust = rng.normal(size=(n, m)) * 500.0
        slope = rng.uniform(0.0, 5e-4, n)
        out = {"rot": np.empty((n + 1, 3, 3)), "lengths": np.empty((n, m)), "rates": np.empty((n, m)),
               "friction": np.empty((n, m)), "wrench_feet": np.empty((n, 6)), "wrench_body": np.empty(6),
               "leg_frames": np.empty((n, 12))}
        lumped_legs(states, a_body, b_plat, hip_rot, hip_in_leg, thrust, friction, law, slope, out["rot"],
                    out["lengths"], out["rates"], out["friction"], out["wrench_feet"], out["wrench_body"],
                    out["leg_frames"])
        ref = ref_lumped_legs(states, a_body, b_plat, hip_rot, hip_in_leg, thrust, friction, leg, 0.01, slope)
        for key in ("rot", "lengths", "rates", "friction", "wrench_feet", "wrench_body"):
            if key == "friction" and not friction:
                assert not out[key].any()
                continue
            _close(out[key], ref[key])
        for cols in (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)):
            _close(out["leg_frames"][:, cols], ref["leg_frames"][:, cols])
        # the wrench sums are the actuator forces' equal and opposite pairs: no net force on the robot
        assert np.abs(out["wrench_body"][:3] + out["wrench_feet"][:, :3].sum(axis=0)).max() <= 1e-9


@pytest.mark.parametrize("friction", [True, False])
def test_the_flat_step_is_the_kernel_with_the_points_and_the_body_state(rng: np.random.Generator,
                                                                          friction: bool) -> None:
    """lumped_step on flat buffers: lumped_legs' outputs bit for bit, and the points and the body's state.

    Each base's centre of mass beside its wrench, the body's pose with matrix_to_rpy's angles and its
    twist: the same operations, so equal.
    """
    leg = LegConfig()
    n, m = 6, 6
    law = [leg.static_friction_coeff, leg.dynamic_friction_coeff, leg.friction_preload_n, leg.friction_velocity_mps,
           0.01]
    o = out_offsets(n, m)
    for _ in range(random_count(50)):
        states = rng.normal(size=(n + 1, 13))
        for j in range(n + 1):
            states[j, 3:7] = _quaternion(rng)
        a_body = rng.normal(size=(n, m, 3))
        b_plat = rng.normal(size=(m, 3)) * 0.2
        hip_rot = np.array([exp_so3(np.array([0.0, 0.0, a])) for a in rng.uniform(-np.pi, np.pi, n)])
        hip_in_leg = rng.normal(size=(n, 3))
        thrust = rng.normal(size=(n, m)) * 500.0
        slope = rng.uniform(0.0, 5e-4, n)
        consts = np.concatenate([a_body.ravel(), b_plat.ravel(), hip_rot.ravel(), hip_in_leg.ravel(), law, slope,
                                 [1.0 if friction else 0.0]])
        assert consts.size == const_offsets(n, m)[7]
        flat = np.full(o[7], np.nan)
        lumped_step(states, consts, thrust, flat)
        assert np.isfinite(flat).all()                            # every output written
        want = {"rot": np.empty((n + 1, 3, 3)), "lengths": np.empty((n, m)), "rates": np.empty((n, m)),
                "friction": np.empty((n, m)), "wrench_feet": np.empty((n, 6)), "wrench_body": np.empty(6),
                "leg_frames": np.empty((n, 12))}
        lumped_legs(states, a_body, b_plat, hip_rot, hip_in_leg, thrust, friction, np.array(law), slope, *want.values())
        part = {name: flat[o[i]:o[i + 1]] for i, name in enumerate(("rot", "lengths", "rates", "leg_frames",
                                                                    "friction", "loads", "body"))}
        for name in ("rot", "lengths", "rates", "leg_frames", "friction"):
            np.testing.assert_array_equal(part[name], want[name].ravel())
        loads = part["loads"].reshape(n + 1, 3, 3)
        np.testing.assert_array_equal(loads[0, :2].ravel(), want["wrench_body"])
        np.testing.assert_array_equal(loads[1:, :2].reshape(n, 6), want["wrench_feet"])
        np.testing.assert_array_equal(loads[:, 2], states[:, 0:3])
        body = part["body"]
        np.testing.assert_array_equal(body[0:3], states[0, 0:3])
        np.testing.assert_array_equal(body[3:6], matrix_to_rpy(want["rot"][0]))
        np.testing.assert_array_equal(body[6:12], states[0, 7:13])
        # a physics sub-step's call (frames=False): every other output the same bits, the leg frames untouched
        sub = np.full(o[7], np.nan)
        lumped_step(states, consts, thrust, sub, False)
        cut = slice(o[3], o[4])
        assert np.isnan(sub[cut]).all()
        np.testing.assert_array_equal(np.delete(sub, np.r_[cut]), np.delete(flat, np.r_[cut]))
        # a measured state's call (wrenches=False): the friction and the loads untouched, the rest the same bits
        measured = np.full(o[7], np.nan)
        lumped_step(states, consts, thrust, measured, True, False)
        skipped = np.r_[o[4]:o[6]]
        assert np.isnan(measured[skipped]).all()
        np.testing.assert_array_equal(np.delete(measured, skipped), np.delete(flat, skipped))


# The world ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lumped() -> LumpedRobot:
    with PyBulletRobot(ROBOT, LUMPED) as world:
        assert isinstance(world, LumpedRobot)
        yield world


def test_the_profile_builds_the_lumped_world_with_the_robots_mass(lumped: LumpedRobot) -> None:
    """7-DoF feet, no closures; the mass is the articulated robot's less the universal-joint crosses."""
    pb = lumped.client
    assert [pb.getNumJoints(f) for f in lumped._foot_ids] == [1] * lumped.n_legs
    assert pb.getNumConstraints() == 0
    assert lumped.closure_error_m() == 0.0
    with PyBulletRobot(ROBOT) as articulated:
        assert type(articulated) is PyBulletRobot
        ref = articulated.masses_kg()
    got = lumped.masses_kg()
    assert got["total"] == pytest.approx(ref["total"] - ref["crosses"], rel=1e-12)
    # the simulated bodies hold exactly that mass, shared as the leg model lumps it
    feet = lumped.n_legs * (lumped._foot_base_mass + lumped._foot_link_masses.sum())
    sim_mass = float(lumped._body_masses.sum()) + feet
    assert sim_mass == pytest.approx(got["total"], rel=1e-12)
    leg = ROBOT.leg
    assert lumped.platform_share_kg == pytest.approx(leg.piston_mass_kg + leg.cylinder_mass_kg / 3.0)
    assert lumped._foot_base_mass == pytest.approx(leg.platform_mass_kg + 6 * lumped.platform_share_kg)


def test_lengths_and_rates_read_agree_with_the_articulated_world(lumped: LumpedRobot) -> None:
    """Same pose in both worlds: the same lengths and true poses; in motion, rates = J_p^T true_twist."""
    body = lumped.standing_body_pose() + np.array([0.01, -0.02, 0.03, 0.02, -0.015, 0.05])
    feet = lumped.standing_foot_poses() + np.array([0.04, -0.03, 0.05, 0.03, -0.02, 0.04])
    with PyBulletRobot(ROBOT) as articulated:
        ref = articulated.reset(0.0, body, feet)
    got = lumped.reset(0.0, body, feet)
    for a, b in zip(got, ref, strict=True):
        # the articulated world's chains come from PyBullet's single-precision URDF import: 1e-7 m
        np.testing.assert_allclose(a.lengths_m, b.lengths_m, atol=1e-7)
        np.testing.assert_allclose(a.true_pose, b.true_pose, atol=1e-9)
    # random twists of every base (no loop to keep closed): rates are the Jacobian's exactly
    rng = np.random.default_rng(3)
    pb = lumped.client
    for mb in [lumped._body_id, *lumped._foot_ids]:
        pb.resetBaseVelocity(mb, (rng.normal(size=3) * 0.1).tolist(), (rng.normal(size=3) * 0.2).tolist())
    lumped._state_cache.clear()
    kin = Kinematics(ROBOT.leg)
    for s in lumped.read():
        twist = np.asarray(s.true_twist)
        assert np.abs(twist).max() > 1e-3
        ik = kin.inverse(np.asarray(s.true_pose))
        np.testing.assert_allclose(s.lengths_m, ik.lengths_m, atol=1e-12)
        np.testing.assert_allclose(s.rates_mps, kin.jacobian(ik).T @ twist, atol=1e-12)


def test_read_hands_out_the_kernels_outputs_leg_by_leg_in_fresh_arrays(lumped: LumpedRobot) -> None:
    """read() cuts the kernel's lengths, rates and leg frames per leg, bit for bit, into arrays of its own."""
    got = lumped.read()
    geo, n = lumped._geometry(), lumped.n_legs
    lengths, rates = lumped._out(geo, 1, (n, 6)), lumped._out(geo, 2, (n, 6))
    frames = lumped._out(geo, 3, (n, 12))
    for k, s in enumerate(got):
        assert s.t_s == lumped.t_s
        for value, want in ((s.lengths_m, lengths[k]), (s.rates_mps, rates[k]), (s.true_pose, frames[k, :6]),
                            (s.true_twist, frames[k, 6:])):
            assert value.shape == (6,) and np.array_equal(value, want)
            assert value.flags.writeable and not np.shares_memory(value, geo)
    pose, twist = lumped.body_state()
    body = lumped._out(geo, 6, (12,))
    assert np.array_equal(pose, body[:6]) and np.array_equal(twist, body[6:])
    assert not np.shares_memory(pose, geo) and not np.shares_memory(pose, twist)


def test_a_standing_robot_holds_on_its_static_thrusts(lumped: LumpedRobot) -> None:
    """Standing under LengthHold around sim.world_statics' thrusts: the thrusts stay the statics'.

    Tolerances from the physics: the body's weight balance is closed to float rounding
    (below 1e-9 of the 6377 N carried); the ground carries the whole weight to 1e-6 relative (the
    contact solver's residual); the hold law's correction, K (l_ref - l) with K = 2e4 N/m,
    stays below 1 N when the legs move by less than 50 um.
    """
    lumped.reset(0.0)
    static = lumped.static_thrusts_n()
    sensors = lumped.read()
    law = LengthHold(static, np.array([s.lengths_m for s in sensors]), stiffness_npm=2e4, damping_nspm=1e3)
    p0 = lumped.body_state()[0]
    for _ in range(500):
        lumped.apply(law.update(lumped.read()))
        lumped.advance()
    applied = lumped.actuator_forces_n()
    assert np.abs(applied - static).max() < 1.0
    assert np.abs(lumped.body_state()[0][:3] - p0[:3]).max() < 5e-5
    balance = lumped.weight_carried_n()
    masses = lumped.masses_kg()
    assert balance.total_weight_n == pytest.approx(masses["total"] * GRAVITY_MPS2)
    assert balance.contact_normal_n == pytest.approx(balance.total_weight_n, rel=1e-6)
    # the body side: thrusts up = body and payload + the cylinders' share on the body
    lumped.apply(static)
    assert abs(lumped.weight_carried_n().residual_n) < 1e-9 * balance.carried_weight_n
    assert lumped.weight_carried_n().actuator_hang_n == pytest.approx(
        36 * lumped.body_share_kg * GRAVITY_MPS2)


def test_a_tick_queries_each_physics_state_once(lumped: LumpedRobot, monkeypatch: pytest.MonkeyPatch) -> None:
    """Per control period the 14 base queries are made once per physics step, no more.

    The state a period ends on is measured after the advance (body, contacts), read by the next
    tick's ``read`` and used by its first sub-step's wrenches: nothing moves in between, so
    that one query serves all three; the later sub-steps each query the state the step before left.
    """
    from sim.bullet_plant import BulletPlant

    plant = BulletPlant(lumped, ROBOT)
    thrust = lumped.static_thrusts_n()
    calls = {"pose": 0, "velocity": 0}
    pose, velocity = pybullet.getBasePositionAndOrientation, pybullet.getBaseVelocity

    def counted(key, fn):  # noqa: ANN001, ANN202
        def call(*args):  # noqa: ANN002, ANN202
            calls[key] += 1
            return fn(*args)
        return call

    monkeypatch.setattr(pybullet, "getBasePositionAndOrientation", counted("pose", pose))
    monkeypatch.setattr(pybullet, "getBaseVelocity", counted("velocity", velocity))
    ticks, bases = 5, 1 + lumped.n_legs
    for _ in range(ticks):
        plant.read()
        plant.state()
        plant.apply(thrust)
        plant.advance()
    per_tick = lumped.config.substeps * bases
    assert calls == {"pose": ticks * per_tick, "velocity": ticks * per_tick}


def test_friction_opposes_the_rates_as_the_articulated_law() -> None:
    """The friction applied is actuator_friction_n on the rates and thrusts read (1e-12 relative; one sub-step,
    so that the friction of the step is the friction at the state read).
    """
    with PyBulletRobot(ROBOT, LUMPED, substeps=1) as lumped:
        _friction_check(lumped)


def _friction_check(lumped: LumpedRobot) -> None:
    lumped.reset(0.0)
    static = lumped.static_thrusts_n()
    for _ in range(20):
        lumped.apply(static + 30.0)
        lumped.advance()
    q, rates = lumped.joint_states()
    lumped.apply(static)
    lumped.advance()
    want = actuator_friction_n(ROBOT.leg, LUMPED.stribeck_velocity_mps, rates, static, lumped._slope[:, None])
    np.testing.assert_allclose(lumped.friction_forces_n(), want, rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_a_short_tripod_walk_keeps_the_targets() -> None:
    """0.3 s standing and 0.7 s of the faster arch's tripod (400 kg) in the lumped profile: no fall, no
    QP fallback, swing tracking within the 1 mm target, closures 0.
    """
    from sim.scenario import parse_scenario
    from sim.walk import run_walk
    from tests.test_walk_targets import fast_tripod

    spec = fast_tripod(1.0)
    spec["world"] = {"physics": "lumped"}
    m, walk = run_walk(parse_scenario(spec, "fast-tripod"))
    assert walk.world.config.physics == "lumped"
    assert not m["fell"] and m["qp_failures"] == 0
    assert m["force_max_n"] < m["force_limit_n"]
    assert m["swing_rms_mm"] <= 1.0
    assert m["roll_max_deg"] <= 1.0 and m["pitch_max_deg"] <= 1.0
    assert m["closure_mm_max"] == 0.0
    w = np.asarray(walk.run.trace.stance_w)
    assert (w <= 0.0).any()                                # a tripod swung


def test_the_lumped_foot_urdf_has_no_chains() -> None:
    from sim.urdf import urdf_texts

    body, foot = urdf_texts(ROBOT, LUMPED)
    assert "u0_x" not in foot and 'name="wheel"' in foot and 'name="housings"' in body


def test_the_export_lists_force_elements_and_no_closures(lumped: LumpedRobot, tmp_path) -> None:  # noqa: ANN001
    """export_urdf of the lumped world: its body and foot load in PyBullet, 36 force elements, no closure."""
    import json

    from sim._quiet import bullet_client, quiet_stdout
    from sim.urdf import export_urdf

    paths = export_urdf(lumped, tmp_path / "model")
    doc = json.loads((tmp_path / "model" / "naza_closures.json").read_text())
    assert doc["leg_model"] == "lumped" and doc["closures"] == [] and len(doc["force_elements"]) == 36
    assert doc["dof"]["foot_multibody"] == 7
    with quiet_stdout():
        pb = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        foot = pb.loadURDF(paths["foot"], flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        body = pb.loadURDF(paths["body"], flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        assert pb.getNumJoints(foot) == 1
        mass = sum(pb.getDynamicsInfo(body, j)[0] for j in range(-1, pb.getNumJoints(body)))
        assert mass == pytest.approx(float(lumped._body_masses.sum()), rel=1e-12)
    finally:
        pb.disconnect()


@pytest.mark.slow
def test_the_lumped_profiles_swing_loop_does_not_oscillate() -> None:
    """1 s of the default scenario in the lumped profile (the walk starts at 0.5 s: three legs swing).

    The bounds of the fast profile's test (tests/test_physics_profiles.py), from the physics: the
    period-2 amplitude of a swing foot's position <= 0.1 um, of a swing leg's thrust <= 10 N
    (the friction preload); over the 60 s default scenario the lumped legs' largest is 1.1 N.
    """
    from sim.physics_check import swing_oscillation
    from sim.scenario import load_scenario
    from sim.walk import WalkRun, walk_metrics

    sc = load_scenario("tripod").with_overrides(duration_s=1.0, physics="lumped")
    walk = WalkRun(sc)
    try:
        walk.execute()
        metrics = walk_metrics(walk)
        arrays = walk.run.trace.arrays()
    finally:
        walk.close()
    assert metrics["physics"] == "lumped" and metrics["qp_failures"] == 0 and not metrics["fell"]
    assert metrics["closure_mm_max"] == 0.0
    osc = swing_oscillation(arrays)
    assert osc["swing_windows"] >= 1000
    assert osc["swing_osc_foot_um_max"] <= 0.1
    assert osc["swing_osc_thrust_n_max"] <= sc.robot.leg.friction_preload_n


def test_the_feet_report_the_platform_frame_and_roll_straight(lumped: LumpedRobot) -> None:
    """Each foot's base frame is its URDF platform frame (no principal-axis turn), so the wheels roll along +x.

    PyBullet reports a base's inertial frame; the lumped platform's moments are equal about x and
    y, and a product of inertia of rounding size once turned that frame by 45 degrees (the robot
    drove diagonally in wheel mode). Ramped to 2 rad/s over 0.2 s, 0.4 s in all, under LengthHold, the body
    moves along the world x axis: sideways by under 2 % of the distance (the ramp's transient).
    """
    pb = lumped.client
    for foot in lumped._foot_ids:
        assert pb.getDynamicsInfo(foot, -1)[4] == (0.0, 0.0, 0.0, 1.0)
    lumped.reset(0.0)
    sensors = lumped.read()
    law = LengthHold(lumped.static_thrusts_n(), np.array([s.lengths_m for s in sensors]), stiffness_npm=2e4,
                     damping_nspm=1e3)
    p0 = lumped.body_state()[0]
    for tick in range(1, 801):
        for k in range(lumped.n_legs):
            lumped.set_wheel_mode(k, "velocity", 2.0 * min(1.0, tick / 400))
        lumped.apply(law.update(lumped.read()))
        lumped.advance()
    d = lumped.body_state()[0][:2] - p0[:2]
    assert d[0] > 0.01, d                                 # the 30 N m hubs accelerate 837 kg at about 1.4 m/s^2
    assert abs(d[1]) < 0.02 * d[0], d
