"""The physics profiles of the robot's world: names, settings, the reference unchanged, the fast one's physics.

The reference profile's standing run is compared, to round-off (REPLAY_ATOL), with a recording
made by the code before the profiles existed (tests/data/reference_physics_stand.npz).
Regenerate it, on the commit before a change to the reference physics, with

    PYTHONPATH=<worktree of that commit> python tests/test_physics_profiles.py --regenerate

(the class defaults of PyBulletRobotConfig are the reference profile's, so the same code runs
on both sides).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data" / "reference_physics_stand.npz"
STAND_TICKS = 200
"""Control periods of the recorded standing run (0.1 s)."""


def stand_record(config: object | None = None, ticks: int = STAND_TICKS) -> dict[str, np.ndarray]:
    """The robot (400 kg) standing under the bench's force law: body state, actuator states, closures."""
    from robot.config import RobotConfig
    from sim.length_hold import LengthHold
    from sim.pybullet_robot import PyBulletRobot

    with PyBulletRobot(RobotConfig(payload_kg=400.0), config) as robot:   # type: ignore[arg-type]
        sensors = robot.read()
        law = LengthHold(robot.static_thrusts_n(), np.array([s.lengths_m for s in sensors]), stiffness_npm=2e4,
                         damping_nspm=1e3)
        body, joints = [], []
        for _ in range(ticks):
            robot.apply(law.update(robot.read()))
            robot.advance()
            pose, twist = robot.body_state()
            q, dq = robot.joint_states()
            body.append(np.concatenate([pose, twist]))
            joints.append(np.stack([q, dq]))
        return {"body": np.array(body), "joints": np.array(joints), "closures_m": robot.closure_errors_m()}


# Names ----------------------------------------------------------------------------------
def test_the_profiles_and_their_settings() -> None:
    from sim.world_config import DEFAULT_PHYSICS_PROFILE, PHYSICS_PROFILES, PyBulletRobotConfig

    assert sorted(PHYSICS_PROFILES) == ["fast", "lumped", "reference"] and DEFAULT_PHYSICS_PROFILE == "lumped"
    ref = PHYSICS_PROFILES["reference"]
    assert (ref.substeps, ref.solver_iterations) == (2, 50)
    # the class defaults are the reference profile: every world built without a profile is unchanged
    assert PyBulletRobotConfig().with_physics("reference") == PyBulletRobotConfig()
    fast = PyBulletRobotConfig().with_physics("fast")
    iterations = PHYSICS_PROFILES["fast"].solver_iterations
    assert (fast.physics, fast.substeps, fast.solver_iterations) == ("fast", 1, iterations)
    assert fast.physics_summary() == {"physics": "fast", "substeps": 1, "solver_iterations": iterations}
    assert (fast.leg_model, PyBulletRobotConfig().leg_model) == ("articulated", "articulated")
    lumped = PyBulletRobotConfig().with_physics("lumped")
    assert (lumped.leg_model, lumped.substeps, lumped.solver_iterations) == ("lumped", 3, 50)


@pytest.mark.parametrize("bad", ["turbo", "", "Fast", 3, None])
def test_a_bad_profile_name_is_refused_naming_it_and_the_choices(bad: object) -> None:
    from legs.errors import ConfigError
    from sim.world_config import PyBulletRobotConfig, physics_profile

    pattern = rf"unknown physics profile {repr(bad)!s}.*\['fast', 'lumped', 'reference'\]".replace("(", r"\(")
    with pytest.raises(ConfigError, match=pattern):
        physics_profile(bad)
    with pytest.raises(ConfigError, match=pattern):
        PyBulletRobotConfig(physics=bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=pattern):
        PyBulletRobotConfig().with_physics(bad)  # type: ignore[arg-type]


def test_scenarios_take_the_profile_from_world_physics() -> None:
    from sim.scenario import ScenarioError, load_scenario, parse_scenario

    sc = load_scenario("tripod")
    assert (sc.world.physics, sc.world.substeps, sc.world.leg_model) == ("lumped", 3, "lumped")
    fast = parse_scenario({"name": "x", "duration_s": 1.0, "world": {"physics": "fast"}}, "x.toml")
    assert (fast.world.physics, fast.world.substeps, fast.world.solver_iterations) == ("fast", 1, 20)
    # a key given beside the profile overrides it
    own = parse_scenario({"name": "x", "duration_s": 1.0, "world": {"physics": "fast", "solver_iterations": 30}},
                         "x.toml")
    assert (own.world.physics, own.world.substeps, own.world.solver_iterations) == ("fast", 1, 30)
    with pytest.raises(ScenarioError, match=r"x\.toml: \[world\]: unknown physics profile 'turbo'; choose one of "
                       r"\['fast', 'lumped', 'reference'\]"):
        parse_scenario({"name": "x", "duration_s": 1.0, "world": {"physics": "turbo"}}, "x.toml")
    assert sc.with_overrides(physics="reference").world == replace(sc.world, physics="reference", substeps=2,
                                                                    solver_iterations=50)
    with pytest.raises(ScenarioError, match=r"--physics turbo: unknown physics profile 'turbo'"):
        sc.with_overrides(physics="turbo")


@pytest.mark.parametrize("command", [["walk", "--no-zenoh"], ["stand", "--duration", "0.01"]])
def test_the_cli_refuses_a_bad_profile_without_a_traceback(command: list[str],
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    from naza.cli import main

    assert main([*command, "--physics", "turbo"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"naza {command[0]}: error:") and "'turbo'" in err, err
    assert "['fast', 'lumped', 'reference']" in err, err
    assert "Traceback" not in err


def test_a_stand_case_refuses_a_bad_profile() -> None:
    from legs.errors import ConfigError
    from sim.stand import StandCase

    assert StandCase().physics == "lumped"
    with pytest.raises(ConfigError, match="unknown physics profile 'turbo'"):
        StandCase(physics="turbo")


# Physics --------------------------------------------------------------------------------
REPLAY_ATOL = {"body": 1e-10, "joints": 1e-9, "closures_m": 1e-12}
"""Largest difference from the recording allowed per array (m, rad, m/s, rad/s).

The same code is bit-identical to the recording on the machine that made it, but not across CPUs:
on an AMD EPYC the recording made on an Intel Xeon differs from tick 0 at round-off (body 1.8e-13,
joints 3.0e-12, closures 4.8e-16), from the floating point of the libraries below PyBullet. The
smallest real change to the reference physics, one solver iteration more or less (49 or 51 instead
of 50), moves them by 3.9e-8 / 4.2e-7 / 8.0e-10: the bounds sit two to three orders of magnitude
below that and as far above the round-off."""


def test_the_reference_profile_replays_the_recording() -> None:
    from sim.world_config import PyBulletRobotConfig

    with np.load(DATA) as f:
        recorded = {k: f[k] for k in f.files}
    got = stand_record(PyBulletRobotConfig().with_physics("reference"))
    assert sorted(recorded) == sorted(REPLAY_ATOL)
    for key, value in recorded.items():
        diff = float(np.max(np.abs(got[key] - value)))
        assert diff <= REPLAY_ATOL[key], (key, diff)


def test_the_fast_profile_closes_the_loops_and_its_swing_loop_does_not_oscillate() -> None:
    """1 s of the default scenario in the fast profile (the walk starts at 0.5 s: three legs swing).

    Tolerances, from the physics:
    * closure error <= 1 um, the fidelity guard's bound (the 60 s run stays below 0.5 um);
    * period-2 amplitude of a swing foot's position <= 0.1 um: a tenth of the closure error the
      solver leaves, so below what the physics resolves; an oscillation that grows (x1.3 per
      sample, docs/robot.md) passes it within some 40 samples of starting at 1 nm;
    * period-2 amplitude of a swing leg's thrust <= 10 N, the actuators' friction preload (the
      force a thrust must change by before an actuator at rest moves): the reference profile's
      largest over the 60 s default scenario is 1.9 N, a grown oscillation saturates at the
      1500 N limit.
    """
    from sim.physics_check import swing_oscillation
    from sim.scenario import load_scenario
    from sim.walk import WalkRun, walk_metrics

    sc = load_scenario("tripod").with_overrides(duration_s=1.0, physics="fast")
    walk = WalkRun(sc)
    try:
        walk.execute()
        metrics = walk_metrics(walk)
        assert walk.world.closure_error_m() <= 1e-6
        arrays = walk.run.trace.arrays()
    finally:
        walk.close()
    assert metrics["physics"] == "fast" and metrics["substeps"] == 1
    assert metrics["qp_failures"] == 0 and not metrics["fell"]
    assert metrics["closure_mm_max"] <= 1e-3
    osc = swing_oscillation(arrays)
    assert osc["swing_windows"] >= 1000                   # three legs, about 0.4 s each in the air
    assert osc["swing_osc_foot_um_max"] <= 0.1
    assert osc["swing_osc_thrust_n_max"] <= sc.robot.leg.friction_preload_n


def test_one_step_oscillates_with_a_tenth_of_the_legs_input_rate_weight() -> None:
    """The measure's negative control on real physics: R = 1e-4 (the single leg's) at one 0.5 ms step.

    docs/robot.md: with R = 1e-4 the swing loop at one physics step is a period-2 oscillation that
    grows until the thrusts saturate (measured: 350 N of amplitude 0.12 s into the walk, the
    1500 N limit reached); the robot's R = 1e-3 removes it. Bound: ten times the friction
    preload (100 N), ten times the fast profile's own bound and far above what a stable loop
    shows (1.5 N over 60 s).
    """
    import dataclasses

    from gait.config import GaitConfig
    from gait.patterns import speed_for_stride
    from legs.controller import ControllerConfig
    from legs.mpc import MpcConfig
    from robot.config import RobotConfig
    from robot.controller import RobotControllerConfig
    from sim.physics_check import swing_oscillation
    from sim.pybullet_robot import PyBulletRobot
    from sim.robot_run import RobotRun
    from sim.world_config import PyBulletRobotConfig

    robot = RobotConfig(payload_kg=400.0, leg=dataclasses.replace(RobotConfig().leg, thrust_limit_n=1500.0))
    legs = RobotControllerConfig(leg=ControllerConfig(mpc=MpcConfig(disturbance_observer=False,
                                                                    input_rate_weight=1e-4)))
    with PyBulletRobot(robot, PyBulletRobotConfig().with_physics("fast")) as world:
        run = RobotRun(robot, world, controller=legs)
        run.reset(world.standing_body_pose(), world.standing_foot_poses())
        run.run(0.3)
        run.host.start_walking(run.t_s, GaitConfig(), np.array([speed_for_stride(0.32, 3.0, 0.5), 0.0, 0.0]))
        run.run(0.25)
        osc = swing_oscillation(run.trace.arrays())
    assert osc["swing_osc_thrust_n_max"] > 10.0 * robot.leg.friction_preload_n


def test_the_oscillation_measure_finds_a_period_two_component() -> None:
    """A smooth swing plus a 2 N alternation is measured as 2 N; the smooth part alone as ~0."""
    from sim.physics_check import nyquist_amplitude

    t = np.arange(2000) * 5e-4
    smooth = 600.0 + 80.0 * np.sin(2.0 * np.pi * t / 3.0)
    alternating = 2.0 * (-1.0) ** np.arange(t.size)
    assert nyquist_amplitude(smooth + alternating) == pytest.approx(2.0, abs=1e-6)
    # the smooth part's second difference is 80 (2 pi / 3)^2 dt^2 ~ 1e-5 N, averaged away further
    assert nyquist_amplitude(smooth).max() < 1e-6


def main() -> int:
    """``--regenerate``: write tests/data/reference_physics_stand.npz with the code on the path."""
    if sys.argv[1:] != ["--regenerate"]:
        print(__doc__)
        return 2
    DATA.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(DATA, **stand_record())
    print(f"wrote {DATA}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
