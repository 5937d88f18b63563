"""Closed-loop leg controller runs recorded as reference data: the controller's outputs, cycle by cycle.

Eight cases on the numpy leg plant (sim.leg_plant.NumpyLegPlant), chosen to take every branch of a
leg cycle: the dense path and OSQP (a tight thrust-rate limit, an unsettled start), OSQP's fallback,
stance with a measured wrench (the disturbance reset at each switch, the observer held or on), a
velocity reference, no feedforward, input delay (on a plant that delays the thrust as much: the
commands in flight predicted), and the PI loop.
Each row of a case: thrust (6), pose estimate (6), length reference (6), velocity reference (6),
QP iterations, FK iterations, ok, dense (1.0 when the dense path answered).

The file tests/data/leg_controller_reference.npz was first written at commit 2d6a5c3 (each step a
chain of small compiled calls and numpy glue), and written again at fd226f5 on an AMD EPYC when
the MPC's OSQP iteration cap went from 200 to 1000 (the recorded OSQP cycles of the unsettled
starts had stopped at 200), with::

    PYTHONPATH=<a worktree of the commit> python tests/leg_reference.py tests/data/leg_controller_reference.npz

and tests/test_kernels_fused.py replays the cases through today's controller (one compiled call per
cycle). Run it on a later commit to regenerate the file for that commit.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import numpy as np

from legs.config import LegConfig
from legs.controller import ControllerConfig, LegController
from legs.interfaces import LegReference
from legs.mpc import MpcConfig
from sim.leg_plant import NumpyLegPlant

CYCLES = 250
"""Control cycles per case (0.125 s: two stance/swing switches in the stance cases)."""


def cases() -> dict[str, tuple[ControllerConfig, str]]:
    """Name -> (controller settings, reference mode)."""
    base = ControllerConfig()
    return {
        "default": (base, "sine"),
        "stance": (base, "stance"),
        "velocity": (base, "velocity"),
        "delay": (ControllerConfig(input_delay_ticks=1), "gentle"),
        "no_feedforward": (ControllerConfig(position=replace(base.position, feedforward=False)), "sine"),
        "tight_rate": (ControllerConfig(mpc=MpcConfig(thrust_rate_limit_n=60.0)), "big"),
        "pi": (ControllerConfig(velocity_loop="pi-tuned"), "sine"),
        "stance_observer": (ControllerConfig(stance_observer=True), "stance"),
    }


def run_case(config: ControllerConfig, mode: str, cycles: int = CYCLES) -> np.ndarray:
    """The controller's outputs ``(cycles, 28)`` over one closed-loop run (rows: see the module docstring)."""
    leg = LegConfig()
    ctl = LegController(leg, config)
    plant = NumpyLegPlant(leg)
    neutral = leg.neutral_pose()
    s = plant.reset(0.0, neutral)
    ctl.reset(0.0, s)
    rows = []
    w = 2 * math.pi * 2.0
    ts = config.sample_time_s
    amp = {"big": 0.1, "gentle": 0.03}.get(mode, 0.0873)
    in_flight = [ctl.mpc.u_prev.copy() for _ in range(config.input_delay_ticks)]  # the bus's delay
    for k in range(cycles):
        t = k * ts
        pose, rate = neutral.copy(), np.zeros(6)
        pose[4] += amp * math.sin(w * t)
        rate[4] = amp * w * math.cos(w * t)
        if mode != "gentle":
            pose[2] += 0.01 * math.sin(3 * w * t)
            rate[2] = 0.03 * w * math.cos(3 * w * t)
        wrench = None
        if mode == "stance" and (k // 100) % 2 == 1:
            wrench = np.array([5.0, -3.0, 60.0 + 10.0 * math.sin(w * t), 0.5, -0.2, 0.1])
        velocity = np.full(6, 0.05 * math.sin(w * t)) if mode == "velocity" and k > 50 else None
        cmd = ctl.update(t, LegReference(pose, rate, velocity, wrench), s)
        rows.append(np.concatenate([cmd.thrust_n, cmd.pose_estimate, cmd.length_ref_m, cmd.velocity_ref_mps,
                                    [cmd.qp_iterations, cmd.fk_iterations, float(cmd.ok),
                                     float(cmd.status == "dense")]]))
        in_flight.append(cmd.thrust_n)
        s = plant.step(in_flight.pop(0))
    return np.array(rows)


def main(path: str) -> None:
    """Write every case's run to ``path`` (.npz)."""
    np.savez_compressed(path, **{name: run_case(cfg, mode) for name, (cfg, mode) in cases().items()})


if __name__ == "__main__":
    main(sys.argv[1])
