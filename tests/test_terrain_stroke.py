"""The legs' stroke on the walked terrain scenarios: the body raise, footholds kept out of marked bands.

step-up-10 used to stop at 8.6 s (leg 2's actuator 2 at its 0.85 m minimum) and obstacle at 9.2 s (its
0.16 m arch beyond the stroke). The kinematic replay below runs the real walking host and the gait
adaptation (robot.terrain_gait) with the legs following their references exactly and each wheel's
contact from its circle against the scenario's boxes: the actuator lengths it gives are those of the
references the leg MPCs track (within 0.05 mm on these runs), with no physics. docs/walking.md, "The
legs' stroke" and "Stepping over an obstacle", has the reasoning and the runs on the legs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from gait.config import GaitConfig
from gait.footholds import keep_out_bands, make_planner
from legs.errors import ConfigError
from legs.kinematics import Kinematics
from robot.config import RobotConfig
from robot.frames import foot_world_from_leg
from robot.host import HostController
from robot.supervisor import HostSupervisor
from robot.terrain_gait import TerrainAdaptConfig, TerrainAdaptiveHost
from robot.tick import PlantState
from sim.scenario import Scenario, ScenarioError, load_scenario, parse_scenario
from sim.terrain import ground_height_m, wheel_climb_push_n, wheel_climbable_m, wheel_reach_m

DT = 5e-4


# ---- the kinematic replay -------------------------------------------------------------------------
def _wheel_gap_m(scenario: Scenario, x: float, y: float, bottom: float, r: float) -> float:
    """Smallest gap (m) between a wheel (its lowest point at ``bottom``, centre above ``x, y``) and the ground.

    The boxes' top edges count against the wheel's circle in the x-z plane (the boxes run across the path).
    """
    gap = bottom - ground_height_m(scenario.world.terrain, x, y)
    cz = bottom + r
    for s in scenario.world.terrain.steps:
        x0, x1 = s.centre_m[0] - 0.5 * s.size_m[0], s.centre_m[0] + 0.5 * s.size_m[0]
        if abs(y - s.centre_m[1]) > 0.5 * s.size_m[1] or x0 < x < x1:
            continue
        for xe in (x0, x1):
            if abs(xe - x) < r and s.height_m > cz - math.sqrt(r * r - (xe - x) ** 2):
                gap = min(gap, math.hypot(xe - x, s.height_m - cz) - r)
    return gap


def replay(scenario: Scenario, seconds: float, config: TerrainAdaptConfig | None = None,
           every: int = 10) -> dict[str, Any]:
    """The host and the gait adaptation on ``scenario`` for ``seconds``, the legs on their references.

    Returns the shortest and longest actuator length of every leg's reference (sampled every ``every``
    ticks) with the time of the shortest, the touchdowns (time, leg, wheel x, the ground there), the
    smallest gap of a wheel in the air to a box's edge, and the adaptation stage.
    """
    robot = scenario.robot
    kin = Kinematics(robot.leg)
    n = robot.n_legs
    body = np.array([0.0, 0.0, robot.standing_height_m(), 0.0, 0.0, 0.0])
    feet = np.array([foot_world_from_leg(robot, i, body, robot.leg.neutral_pose()) for i in range(n)])
    host = HostController(robot, scenario.gait, scenario.mission(), config=scenario.host)
    host.reset(0.0, body, feet)
    stage = TerrainAdaptiveHost(HostSupervisor(host), robot, DT, config or scenario.terrain_gait)
    r, drop = robot.wheel_radius_m, robot.foot_to_wheel_contact_m()
    contacts = np.ones(n, dtype=bool)
    shortest, longest, t_short = np.full(n, np.inf), np.full(n, -np.inf), np.zeros(n)
    touchdowns: list[tuple[float, int, float, float]] = []
    body_z, modes, ref_step = [], [], []
    prev_poses: np.ndarray | None = None
    air_gap = math.inf
    est = body.copy()
    for k in range(int(round(seconds / DT))):
        t = k * DT
        hs = stage.step(PlantState(t, contacts.copy(), est, np.zeros(6), np.full(n, 1000.0)))
        est = np.asarray(hs.body_ref, dtype=float)
        body_z.append(est[2])
        modes.append(hs.mode)
        poses = np.array([np.asarray(ref.pose, dtype=float)[:3] for ref in hs.targets])
        ref_step.append(0.0 if prev_poses is None else float(np.max(np.abs(poses - prev_poses))))
        prev_poses = poses
        cmd = est.copy()                       # the body the legs' references are relative to
        cmd[2] += stage._fb[0]
        cmd[3:5] += stage._fb[1:]
        for i in range(n):
            pose = np.asarray(hs.targets[i].pose, dtype=float)
            if k % every == 0:
                lengths = kin.inverse(pose).lengths_m
                if lengths.min() < shortest[i]:
                    shortest[i], t_short[i] = lengths.min(), t
                longest[i] = max(longest[i], lengths.max())
            w = foot_world_from_leg(robot, i, cmd, pose)
            gap = _wheel_gap_m(scenario, w[0], w[1], w[2] - drop, r)
            touching = gap <= 1e-4
            if touching and not contacts[i]:
                touchdowns.append((t, i, float(w[0]), ground_height_m(scenario.world.terrain, w[0], w[1])))
            if not touching and hs.mode == "walking" and scenario.world.terrain.steps:
                air_gap = min(air_gap, gap)
            contacts[i] = touching
    return {"shortest": shortest, "t_shortest": t_short, "longest": longest, "touchdowns": touchdowns,
            "air_gap": air_gap, "stage": stage, "body_z": np.array(body_z), "modes": modes,
            "ref_step": np.array(ref_step)}


# ---- settings ---------------------------------------------------------------------------------------
def test_terrain_gait_settings_are_refused_by_key_with_their_range() -> None:
    base = {"duration_s": 1.0}
    with pytest.raises(ScenarioError,
                       match=r"\[terrain_gait\].*body_raise_m must be a number in \[0, 0.1\] m, got 0.2"):
        parse_scenario({**base, "terrain_gait": {"body_raise_m": 0.2}}, "x.toml")
    with pytest.raises(ScenarioError, match=r"body_raise_m must be a number in \[0, 0.1\] m, got -0.01"):
        parse_scenario({**base, "terrain_gait": {"body_raise_m": -0.01}}, "x.toml")
    with pytest.raises(ScenarioError, match=r"body_raise_s must be a finite time > 0 s, got 0"):
        parse_scenario({**base, "terrain_gait": {"body_raise_s": 0}}, "x.toml")
    with pytest.raises(ScenarioError,
                       match=r"keep_out_x_m must be \[x0_m, x1_m\] pairs .* x0_m < x1_m, got \[\[2.0, 1.0\]\]"):
        parse_scenario({**base, "terrain_gait": {"keep_out_x_m": [[2.0, 1.0]]}}, "x.toml")
    with pytest.raises(ScenarioError, match=r"unknown terrain_gait keys \['raise'\]"):
        parse_scenario({**base, "terrain_gait": {"raise": 0.05}}, "x.toml")
    planner = make_planner(GaitConfig(), RobotConfig().hips_m())
    for bad in ([[1.0, float("nan")]], [[1, 2], [3]], [1.0, 2.0], [["2.5", "3"]], [[True, 2]]):
        with pytest.raises(ConfigError, match=r"keep-out bands must be \[x0_m, x1_m\] pairs"):
            planner.set_keep_out(bad)
    with pytest.raises(ConfigError, match=r"must not overlap .* got \[\[2.0, 2.6\], \[1.0, 2.1\]\]"):
        planner.set_keep_out([[2.0, 2.6], [1.0, 2.1]])
    assert keep_out_bands([[2.0, 2.6], [1.0, 1.9]]).tolist() == [[1.0, 1.9], [2.0, 2.6]]   # in ascending order
    # the defaults change nothing: no raise, no band
    assert TerrainAdaptConfig().body_raise_m == 0.0 and TerrainAdaptConfig().keep_out_x_m == ()


@pytest.mark.parametrize("name", ["step-up-10", "obstacle", "compound"])
def test_the_changed_scenarios_parse(name: str) -> None:
    sc = load_scenario(name)
    assert sc.name == name
    # what each file sets of the adaptation (compound: the defaults, no raise and no band)
    raise_m, bands = {"step-up-10": (0.05, ((0.9486, 1.235),)), "obstacle": (0.06, ((2.514, 2.907),)),
                      "compound": (0.0, ())}[name]
    assert sc.terrain_gait.body_raise_m == raise_m and sc.terrain_gait.keep_out_x_m == bands


def test_the_obstacle_is_beyond_the_wheels_and_its_band_keeps_every_wheel_off_it() -> None:
    sc = load_scenario("obstacle")
    robot = sc.robot
    (beam,) = sc.world.terrain.steps
    h, r = beam.height_m, robot.wheel_radius_m
    # the wheels cannot roll over it: a hub's drive (torque over radius) and the push of the four wheels
    # behind the two that meet it (their drives, shared by two) lift a wheel over 2.2 cm at most
    drive = sc.world.wheel_torque_limit_nm / r
    load = robot.weight_n() / robot.n_legs
    climbable = wheel_climbable_m(r, load, drive, push_n=(robot.n_legs - 2) * drive / 2)
    assert climbable < 0.03 and h > 3 * climbable
    assert wheel_climb_push_n(r, h, load, drive) > (robot.n_legs - 1) * drive     # not even all five pushing
    # the band: the beam's footprint widened by the wheel's reach at its height, with a margin
    (band,) = sc.terrain_gait.keep_out_x_m
    near, far = beam.centre_m[0] - 0.5 * beam.size_m[0], beam.centre_m[0] + 0.5 * beam.size_m[0]
    reach = wheel_reach_m(r, h)
    assert band[0] <= near - reach - 0.01 and band[1] >= far + reach + 0.01
    # the arch clears the beam (the wheel's bottom over it near the apex of the step over it)
    assert sc.gait.arch.height_m >= h + 0.03


def test_wheel_reach_and_climb() -> None:
    assert wheel_reach_m(0.15, 0.15) == 0.15 and wheel_reach_m(0.15, 0.3) == 0.15
    assert wheel_reach_m(0.15, 0.06) == pytest.approx(0.12)         # 0.15^2 = 0.09^2 + 0.12^2
    assert wheel_climb_push_n(0.15, 0.0, 1000.0, 200.0) == 0.0
    assert wheel_climb_push_n(0.15, 0.2, 1000.0, 200.0) == math.inf   # above the axle, the drive below the load
    # the push grows with the height; the climbable height inverts it
    pushes = [wheel_climb_push_n(0.15, h, 1000.0, 200.0) for h in (0.02, 0.05, 0.1, 0.14)]
    assert pushes == sorted(pushes)
    h = wheel_climbable_m(0.15, 1000.0, 200.0, 500.0)
    assert wheel_climb_push_n(0.15, h, 1000.0, 200.0) == pytest.approx(500.0, rel=1e-6)


# ---- the planner's keep-out bands -----------------------------------------------------------------
def _footholds(bands: list[list[float]] | None, seconds: float = 56.0) -> list[np.ndarray]:
    """Every foot's footholds (world xy at each touchdown, the walk's start frame) of a tripod walk."""
    planner = make_planner(GaitConfig(), RobotConfig().hips_m())
    planner.reset(0.0)
    planner.start(0.0, np.array([0.053333, 0.0, 0.0]))
    if bands:
        planner.set_keep_out(bands)
    held: list[list[np.ndarray]] = [[] for _ in range(6)]
    for k in range(1, int(seconds / 0.005)):
        ph = planner.update(k * 0.005).phase
        for i in np.flatnonzero(ph.touched_down):
            held[i].append(planner._foot_w[i].copy())
    return [np.array(h) for h in held]


def test_footholds_keep_out_of_a_band_and_step_over_it() -> None:
    band = [2.514, 2.907]                       # the obstacle scenario's (the walk there starts 1.35 m on)
    plain = _footholds(None)
    kept = _footholds([[band[0] - 1.35, band[1] - 1.35]])
    for i in range(6):
        x = kept[i][:, 0] + 1.35
        assert not np.any((x > band[0] + 1e-9) & (x < band[1] - 1e-9)), f"leg {i} stood in the band"
        assert np.any(x <= band[0] + 1e-9) and np.any(x >= band[1] - 1e-9)    # it stepped over the band
        moved = np.abs(kept[i][:, 0] - plain[i][:, 0])
        # one foothold a foot moves, by at most (band - 0.16) / 2 where the band sits in the obstacle
        # scenario (docs/walking.md: 0.117 m); every other foothold is the plan's
        assert np.count_nonzero(moved > 1e-9) == 1 and moved.max() <= 0.118
        assert np.allclose(kept[i][:, 1], plain[i][:, 1])


# ---- the body raise and the stroke -----------------------------------------------------------------
@pytest.mark.slow
def test_step_up_10_keeps_its_stroke_past_where_it_stopped() -> None:
    """The replay of step-up-10 for 10 s: with the scenario's raise every actuator stays above its 0.85 m
    minimum with margin; without it leg 2 closes an actuator past the minimum near 8.7 s (the run on the
    legs stopped at 8.6 s).
    """
    sc = load_scenario("step-up-10")
    cfg = sc.terrain_gait
    assert cfg.body_raise_m > 0.0
    before = replay(sc, 10.0, TerrainAdaptConfig())
    assert before["shortest"][2] < sc.robot.leg.length_min_m
    assert 8.0 < before["t_shortest"][2] < 9.0
    after = replay(sc, 10.0)
    # 2 cm of the 0.40 m stroke to spare: what the references ask; the legs track them within 0.05 mm
    assert np.all(after["shortest"] > sc.robot.leg.length_min_m + 0.02)
    assert np.all(after["longest"] < sc.robot.leg.length_max_m - 0.1)
    # no wheel came down on the step's edge: every touchdown is on the ground below or on the top
    for t, i, x, ground in after["touchdowns"]:
        if 0.9 < x < 1.3:
            assert x < 1.105 - 0.14 or x > 1.105 + 0.02, (t, i, x, ground)


@pytest.mark.slow
def test_the_raise_is_taken_in_before_the_first_touchdown_and_given_back_after_the_walk() -> None:
    """Flat ground, a 6 cm raise: the body is up before the first feet land (3.5 s), stays up through the
    stop's last steps (lowered while feet swing and land, it took their stroke and jolted their landings),
    and comes down once the walk has handed over to standing, with no step in its reference or the legs'.

    The stop comes at 5 s, between two holds of the gait (a stop during a hold is checked too, in
    robot.host_walking: a command then takes effect at the planner's clock).
    """
    sc = parse_scenario({"duration_s": 30.0, "terrain_gait": {"body_raise_m": 0.06},
                         "timeline": [{"t_s": 0.5, "action": "walk", "gait": "tripod", "vx_mps": 0.053333},
                                      {"t_s": 5.0, "action": "stop"}]}, "raise.toml")
    out = replay(sc, 21.0, every=100)
    z = out["body_z"] - sc.robot.standing_height_m()
    walking = np.array([m == "walking" for m in out["modes"]])
    assert z[int(3.0 / DT)] == pytest.approx(0.06, abs=5e-4)          # up 2.5 s after the start
    assert not walking[-1]                                              # the stop finished
    end = int(np.flatnonzero(walking)[-1])
    # still up when it handed over (over the found ground's mean: the played contacts close within 0.1 mm)
    assert z[end] == pytest.approx(0.06, abs=5e-4)
    # then down at the hand-over's pace (0.06 m at 10 mm/s: 6 s), with no step in the body's reference
    # or the legs' (a swing foot moves 0.05 mm in a tick at 0.1 m/s)
    assert abs(z[-1]) < 1e-12
    assert np.max(np.abs(np.diff(z))) / DT <= max(1.875 * 0.06 / 2.5, 1.875 * 0.01) * (1 + 1e-6)
    assert np.max(out["ref_step"][end - 5:]) < 0.1 * DT


@pytest.mark.slow
def test_step_up_10_on_the_legs_walks_past_where_it_stopped() -> None:
    """9.5 s of step-up-10 on the legs in PyBullet (realistic sensors, 400 kg): past the 8.6 s where its
    run stopped out of stroke, with the front right foot on the step's top since 5.7 s.
    """
    from sim.walk import run_walk

    m, _ = run_walk(load_scenario("step-up-10").with_overrides(duration_s=9.5))
    assert m["fell"] is False
    assert m["roll_error_deg_max"] <= 2.0 and m["pitch_error_deg_max"] <= 2.0     # the target
    assert m["stance_slip_mm_max"] <= 10.0                                           # the target
    assert m["touchdowns"]["missed_steps"] == 0
