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
* a lighter leg model (not a profile; an estimate): each foot only its platform and wheel (7 DoF
  instead of 25), the chains' masses left out, no closures, the six actuators as pairs of
  external forces (72 ``applyExternalForce`` calls per step, timed too).
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from robot.config import RobotConfig
from sim._quiet import pybullet
from sim.length_hold import LengthHold
from sim.pybullet_robot import PyBulletRobot
from sim.urdf import urdf_texts
from sim.world_config import PyBulletRobotConfig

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
    """Cost (us) of a step of the lighter leg model: feet of platform and wheel, actuators as external forces.

    The feet are placed where the articulated robot stands them (same body, payload, wheels and
    terrain); the forces are the articulated robot's static thrusts along the actuator lines,
    applied on the body at a_i and on the foot at b_i. Only the cost is of interest: no
    controller holds this model, so it is timed over a short fall from the standing pose.

    Returns:
        The medians (us) of the stepSimulation, of the geometry (the actuator lines from the seven
        poses, numpy, ``geometry_us``) and of setting the forces: as 72 applyExternalForce calls
        (two per actuator, ``forces_us``) or as the net force and torque on each of the seven
        bases (14 calls with their numpy sums, ``net_wrench_us``; the two on alternate steps);
        the foot's degrees of freedom.
    """
    articulated = PyBulletRobot(robot_config, config)
    try:
        body_pos, body_quat = articulated.client.getBasePositionAndOrientation(articulated._body_id)
        feet = [articulated.client.getBasePositionAndOrientation(f) for f in articulated._foot_ids]
        thrusts = articulated.static_thrusts_n()
        a_body = articulated.body_joints_m
        b_plat = articulated._b_sim_m
    finally:
        articulated.close()
    body_urdf, foot_urdf = urdf_texts(robot_config, config)
    cut = foot_urdf.index("  <joint name=\"u0_x\"")
    light_foot = foot_urdf[:cut] + "</robot>\n"
    pb = _light_world(config)
    try:
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_USE_IMPLICIT_CYLINDER
        with tempfile.TemporaryDirectory(prefix="naza_light_") as tmp:
            paths = []
            for name, text in (("body", body_urdf), ("foot", light_foot)):
                paths.append(os.path.join(tmp, f"{name}.urdf"))
                with open(paths[-1], "w", encoding="utf-8") as fh:
                    fh.write(text)
            body = pb.loadURDF(paths[0], body_pos, body_quat, flags=flags)
            foot_ids = [pb.loadURDF(paths[1], p, q, flags=flags) for p, q in feet]
        for mb in [body, *foot_ids]:
            for link in range(-1, pb.getNumJoints(mb)):
                pb.changeDynamics(mb, link, linearDamping=0.0, angularDamping=0.0,
                                  activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING)
        for foot in foot_ids:
            pb.setJointMotorControl2(foot, 0, pybullet.VELOCITY_CONTROL, targetVelocity=0.0,
                                     force=articulated.config.brake_torque_nm)
        apply_force, apply_torque = pb.applyExternalForce, pb.applyExternalTorque
        get_pose, matrix = pb.getBasePositionAndOrientation, pb.getMatrixFromQuaternion
        world = pybullet.WORLD_FRAME
        times: dict[str, list[float]] = {"step": [], "geometry": [], "per_actuator": [], "net_wrench": []}
        n_legs = len(foot_ids)
        for k in range(settle + steps):
            t0 = now()
            # the geometry once: actuator lines (n_legs, 6, 3) in the world from the seven poses
            poses = [get_pose(mb) for mb in [body, *foot_ids]]
            pos = np.array([p for p, _ in poses])
            rot = np.array([matrix(q) for _, q in poses]).reshape(-1, 3, 3)
            a_w = pos[0] + a_body @ rot[0].T                                    # (n_legs, 6, 3)
            b_w = pos[1:, None, :] + np.einsum("kij,aj->kai", rot[1:], b_plat)  # (n_legs, 6, 3)
            d = b_w - a_w
            forces = d / np.linalg.norm(d, axis=2, keepdims=True) * thrusts[:, :, None]
            t1 = now()
            if k % 2 == 0:       # the per-actuator form: two calls per actuator
                for leg in range(n_legs):
                    for i in range(forces.shape[1]):
                        f = forces[leg, i].tolist()
                        apply_force(foot_ids[leg], -1, f, b_w[leg, i].tolist(), world)
                        apply_force(body, -1, [-v for v in f], a_w[leg, i].tolist(), world)
                key = "per_actuator"
            else:                # the net wrench on each of the seven bases: two calls each
                f_feet = forces.sum(axis=1)
                tau_feet = np.cross(b_w - pos[1:, None, :], forces).sum(axis=1)
                tau_body = -np.cross(a_w - pos[0], forces).sum(axis=(0, 1))
                for leg in range(n_legs):
                    apply_force(foot_ids[leg], -1, f_feet[leg].tolist(), pos[1 + leg].tolist(), world)
                    apply_torque(foot_ids[leg], -1, tau_feet[leg].tolist(), world)
                apply_force(body, -1, (-f_feet.sum(axis=0)).tolist(), pos[0].tolist(), world)
                apply_torque(body, -1, tau_body.tolist(), world)
                key = "net_wrench"
            t2 = now()
            pb.stepSimulation()
            t3 = now()
            if k >= settle:
                times["step"].append(t3 - t2)
                times["geometry"].append(t1 - t0)
                times[key].append(t2 - t1)
        med = {k: float(np.median(v) * 1e6) for k, v in times.items()}
        return {"step_us": med["step"], "geometry_us": med["geometry"], "forces_us": med["per_actuator"],
                "net_wrench_us": med["net_wrench"], "foot_dof": 6 + pb.getNumJoints(foot_ids[0])}
    finally:
        pb.disconnect()


def _light_world(config: PyBulletRobotConfig) -> Any:
    from legs.config import GRAVITY_MPS2
    from sim._quiet import bullet_client, quiet_stdout
    from sim.terrain import build_terrain

    with quiet_stdout():
        pb = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    pb.setGravity(0.0, 0.0, -GRAVITY_MPS2)
    pb.setTimeStep(config.sample_time_s / config.substeps)
    pb.setPhysicsEngineParameter(numSolverIterations=config.solver_iterations, numSubSteps=0,
                                 solverResidualThreshold=config.solver_residual_threshold, erp=config.erp,
                                 deterministicOverlappingPairs=1, contactERP=config.contact_erp,
                                 frictionERP=config.friction_erp, contactSlop=config.contact_slop_m)
    build_terrain(pb, config.terrain)
    return pb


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
        progress("lighter leg model")
    out["light"] = light_model_cost_us(robot_config, replace(fast, substeps=1), steps)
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
    print(f"\nlighter leg model (feet of {light['foot_dof']} DoF, no closures, actuators as external forces): "
          f"stepSimulation {light['step_us']:.0f} us; per step the actuator lines (numpy) {light['geometry_us']:.0f} "
          f"us, the forces {light['forces_us']:.0f} us as 72 applyExternalForce calls or "
          f"{light['net_wrench_us']:.0f} us as the net wrench on the seven bases (14 calls)")
    print(f"reference profile, physics steps per tick: {fig['reference_tick_us']:.0f} us")


__all__ = ["light_model_cost_us", "physics_floor", "print_floor", "step_costs_us"]
