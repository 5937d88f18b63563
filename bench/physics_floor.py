"""The floor of the robot's physics step: what one PyBullet step costs, and what each part of it costs.

Called by ``python bench/robot_rtf.py --floor``. The robot stands on flat ground with the
default scenario's 400 kg payload under the bench's force law (``sim.length_hold.LengthHold``,
K = 2e4 N/m, D = 1e3 N s/m); after a settling period every ``stepSimulation`` is timed alone
(median over the steps, on this thread's CPU time by default: other processes on a shared
machine inflate wall time, not CPU time), every case built first and timed round-robin so that
the machine's load falls on all alike. The world's Python around the step (the friction law,
the joint query and the six motor-force calls) is not in these figures: the per-tick stage table
(``--stages-only``) shows it.

Cases:

* the solver-iteration sweep at one 0.5 ms step (the ``fast`` profile's step) and at 0.25 ms
  (two of them per tick: the ``reference`` profile);
* the 36 loop closures (108 rows) removed, at 1, 20 and 50 iterations: the closures' share;
* 108 extra rows: every actuator chain joint's default velocity motor (PyBullet creates one
  per joint) given a force limit of 1e-12 N instead of 0, at 1, 20 and 50 iterations. A motor
  whose force limit is exactly 0 makes no row (Bullet's ``btMultiBodyJointMotor`` returns early
  at zero impulse): this shows what they would cost if they were solved;
* the lumped legs (the ``lumped`` profile's model, sim/lumped_robot.py) at one 0.5 ms step of
  the profile's iterations: each foot only its platform and wheel (7 DoF instead of 25), no
  closures, the six actuators as force elements (one force and one torque per base per step).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from robot.config import RobotConfig
from sim._quiet import pybullet
from sim.length_hold import LengthHold
from sim.pybullet_robot import PyBulletRobot
from sim.world_config import PHYSICS_PROFILES, PyBulletRobotConfig

ROWS_PER_CLOSURE = 3
"""A point-to-point constraint has three rows."""


class _Case:
    """One standing robot, settled, with rows removed or added, ready to time its steps."""

    def __init__(self, robot_config: RobotConfig, config: PyBulletRobotConfig, settle: int = 100,
                 closures: bool = True, motor_force_n: float = 0.0) -> None:
        self.robot = robot = PyBulletRobot(robot_config, config)
        pb = robot.client
        sensors = robot.read()
        self.law = LengthHold(robot.static_thrusts_n(), np.array([s.lengths_m for s in sensors]),
                              stiffness_npm=2e4, damping_nspm=1e3)
        for _ in range(settle):
            robot.apply(self.law.update(robot.read()))
            robot.advance()
        if motor_force_n:
            for foot in robot._foot_ids:
                joints = [j for j in range(pb.getNumJoints(foot)) if j != robot._wheel]
                pb.setJointMotorControlArray(foot, joints, pybullet.VELOCITY_CONTROL,
                                             forces=[motor_force_n] * len(joints))
        self.closures = closures
        if not closures:
            for cid in robot._constraint_ids:
                pb.removeConstraint(cid)
        self.contact_points = len(pb.getContactPoints())
        self.times: list[float] = []

    def time_steps(self, steps: int, now: Callable[[], float]) -> None:
        """Time ``steps`` stepSimulation calls, the force law's thrusts set before each."""
        robot = self.robot
        pb = robot.client
        for _ in range(steps):
            robot.apply(self.law.update(robot.read()))
            forces = robot.actuator_forces_n().tolist()
            for leg, foot in enumerate(robot._foot_ids):
                pb.setJointMotorControlArray(foot, robot._pr, pybullet.TORQUE_CONTROL, forces=forces[leg])
            t0 = now()
            pb.stepSimulation()
            self.times.append(now() - t0)
            robot._state_cache.clear()

    def figures(self) -> dict[str, Any]:
        closure = self.robot.closure_error_m() if self.closures else float("nan")
        return {"step_us": float(np.median(self.times) * 1e6), "contact_points": self.contact_points,
                "closure_m": closure, "steps": len(self.times)}


def step_costs_us(robot_config: RobotConfig, cases: dict[str, dict[str, Any]], steps: int = 300,
                  rounds: int = 10, now: Callable[[], float] = time.thread_time,
                  progress: Callable[[str], None] | None = None) -> dict[str, dict[str, Any]]:
    """Median cost of one physics step (us) of the standing robot, per case, timed round-robin.

    Every case is built and settled first; then ``rounds`` rounds time ``steps / rounds`` steps
    of each case in turn, so that the load of a shared machine falls on all cases alike.

    Args:
        robot_config: the robot.
        cases: per name the keywords of a case: ``config`` (the world: its ``substeps`` sets the
            step, ``solver_iterations`` the iterations), optionally ``closures=False`` (the 36
            loop closures removed after the settling) and ``motor_force_n`` (force limit of
            every chain joint's default velocity motor; 0 makes no rows).
        steps: timed steps per case.
        rounds: rounds of the round-robin.
        now: the clock.
        progress: called with a line per phase.
    """
    say = progress or (lambda _msg: None)
    built: dict[str, _Case] = {}
    try:
        for name, kwargs in cases.items():
            say(f"building {name}")
            built[name] = _Case(robot_config, **kwargs)
        per_round = max(1, steps // rounds)
        for r in range(rounds):
            say(f"round {r + 1} of {rounds}")
            for case in built.values():
                case.time_steps(per_round, now)
        return {name: case.figures() for name, case in built.items()}
    finally:
        for case in built.values():
            case.robot.close()


def light_model_cost_us(robot_config: RobotConfig, config: PyBulletRobotConfig, steps: int = 300,
                        settle: int = 50, now: Callable[[], float] = time.thread_time) -> dict[str, Any]:
    """Cost (us) of a physics step of the lumped legs (``sim.lumped_robot.LumpedRobot``) at ``config``'s step.

    The lumped world stands under the bench's force law; every ``stepSimulation`` is timed
    alone, and the rest of each physics step (the 14 base queries, the compiled geometry and
    friction, the 14 force and torque calls) as ``around_us``.

    Returns:
        The medians (us) of the stepSimulation (``step_us``) and of the world around it per
        step (``around_us``); the foot's degrees of freedom (``foot_dof``).
    """
    lumped = PyBulletRobot(robot_config, replace(config, physics="lumped"))
    try:
        sensors = lumped.read()
        law = LengthHold(lumped.static_thrusts_n(), np.array([s.lengths_m for s in sensors]),
                         stiffness_npm=2e4, damping_nspm=1e3)
        step = lumped._step_simulation
        times: list[float] = []

        def timed_step() -> None:
            t0 = now()
            step()
            times.append(now() - t0)

        lumped._step_simulation = timed_step
        advance: list[float] = []
        for k in range(settle + steps):
            lumped.apply(law.update(lumped.read()))
            t0 = now()
            lumped.advance()
            if k >= settle:
                advance.append(now() - t0)
        sub = lumped.config.substeps
        per_step = np.array(times[settle * sub:])
        around = np.array(advance) / sub - np.median(per_step)
        return {"step_us": float(np.median(per_step) * 1e6), "around_us": float(np.median(around) * 1e6),
                "foot_dof": 6 + lumped.client.getNumJoints(lumped._foot_ids[0])}
    finally:
        lumped.close()


def physics_floor(robot_config: RobotConfig, fast: PyBulletRobotConfig, reference: PyBulletRobotConfig,
                  iterations: tuple[int, ...] = (1, 5, 10, 15, 20, 30, 50), steps: int = 300,
                  progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every case of the module docstring; per case the median step (us) and, per tick, the physics (us)."""
    steps_of = {"0.5 ms step": 1, "0.25 ms step": 2}
    cases: dict[str, dict[str, Any]] = {}
    for label, substeps in steps_of.items():
        for n in iterations:
            cases[f"{label}/{n}"] = {"config": replace(fast, substeps=substeps, solver_iterations=n)}
    row_iterations = (1, 20, 50)
    for n in row_iterations:
        cfg = replace(fast, substeps=1, solver_iterations=n)
        cases[f"closures removed/{n}"] = {"config": cfg, "closures": False}
        cases[f"motor rows added/{n}"] = {"config": cfg, "motor_force_n": 1e-12}
    cases["reference"] = {"config": reference}
    got = step_costs_us(robot_config, cases, steps, progress=progress)
    out: dict[str, Any] = {"steps": steps, "iterations": list(iterations), "sweep": {}, "rows": {}}
    for label, substeps in steps_of.items():
        out["sweep"][label] = [{"iterations": n, **got[f"{label}/{n}"],
                                "tick_us": got[f"{label}/{n}"]["step_us"] * substeps} for n in iterations]
    for n in row_iterations:
        out["rows"][n] = {"closures_removed_us": got[f"closures removed/{n}"]["step_us"],
                          "motor_rows_added_us": got[f"motor rows added/{n}"]["step_us"]}
    if progress:
        progress("lumped legs")
    lumped = PHYSICS_PROFILES["lumped"]
    one_step = replace(fast, substeps=1, solver_iterations=lumped.solver_iterations)
    out["light"] = light_model_cost_us(robot_config, one_step, steps)
    out["light"]["iterations"] = lumped.solver_iterations
    out["reference_tick_us"] = got["reference"]["step_us"] * reference.substeps
    return out


def print_floor(fig: dict[str, Any], closures: int) -> None:
    """Print the floor tables of :func:`physics_floor`."""
    rows = closures * ROWS_PER_CLOSURE
    print(f"\nPhysics floor: one stepSimulation of the standing robot (400 kg), median of {fig['steps']} steps "
          "per case (cases timed round-robin), this thread's CPU time")
    print(f"{'iterations':>10}  " + "  ".join(f"{label:>42}" for label in fig["sweep"]))
    labels = list(fig["sweep"])
    for j, n in enumerate(fig["iterations"]):
        cells = []
        for label in labels:
            s = fig["sweep"][label][j]
            cells.append(f"{s['step_us']:>5.0f} us/step {s['tick_us']:>5.0f} us/tick "
                         f"closure {s['closure_m'] * 1e6:5.2f} um")
        print(f"{n:>10}  " + "  ".join(f"{c:>42}" for c in cells))
    half = fig["sweep"][labels[0]]
    first, last = half[0], half[-1]
    per_iter = (last["step_us"] - first["step_us"]) / (last["iterations"] - first["iterations"])
    print(f"per solver iteration (0.5 ms step, {first['iterations']} -> {last['iterations']}): {per_iter:.1f} us; "
          f"a step at {first['iterations']} iteration: {first['step_us']:.0f} us (the fixed cost plus one pass); "
          f"contact points {first['contact_points']}")
    print(f"\n{'iterations':>10}  {'all rows':>9}  {'closures removed':>17}  {'per closure row':>15}  "
          f"{'+108 motor rows':>15}  {'per motor row':>13}")
    sweep = {s["iterations"]: s["step_us"] for s in half}
    for n, r in fig["rows"].items():
        full = sweep.get(int(n), float("nan"))
        print(f"{n:>10}  {full:>9.0f}  {r['closures_removed_us']:>17.0f}  "
              f"{(full - r['closures_removed_us']) / rows:>15.2f}  {r['motor_rows_added_us']:>15.0f}  "
              f"{(r['motor_rows_added_us'] - full) / 108:>13.2f}")
    light = fig["light"]
    print(f"\nlumped legs (physics profile lumped; feet of {light['foot_dof']} DoF, no closures, actuators as "
          f"force elements), "
          f"one 0.5 ms step of {light['iterations']} iterations: stepSimulation {light['step_us']:.0f} us, "
          f"the world around it {light['around_us']:.0f} us (14 base queries, the compiled geometry, "
          "14 force and torque calls)")
    print(f"reference profile, physics steps per tick: {fig['reference_tick_us']:.0f} us")


__all__ = ["light_model_cost_us", "physics_floor", "print_floor", "step_costs_us"]
