"""What the view's tests share: a recorded run directory written by the project's own writers.

:func:`write_run_dir` moves the default robot through a made-up but physical-looking motion (the
body walking forward and swaying, the feet on arches in the leg frames, thrusts that follow the
stance) and writes it with ``robot.trace.write_trace_csv`` and ``sim.summary.write_json``, as
``naza walk --out`` does, so the replay reads exactly the format a real run leaves.
"""

from __future__ import annotations

import os

import numpy as np

from robot.config import RobotConfig
from robot.trace import write_trace_csv
from sim.summary import write_json


def motion(robot: RobotConfig, t: np.ndarray) -> dict[str, np.ndarray]:
    """Trace arrays ``t -> body_pose, body_twist, body_ref, foot_ref, foot_act, thrust_n, contact, stance_w``.

    Legs 0, 2, 4 and 1, 3, 5 swing in turns (period 2 s): 0.1 m forward, 0.06 m up at mid-swing.
    """
    n, legs = len(t), robot.n_legs
    z0 = robot.standing_height_m()
    body = np.zeros((n, 6))
    body[:, 0] = 0.05 * t
    body[:, 2] = z0 + 0.01 * np.sin(2 * np.pi * t)
    body[:, 3] = 0.02 * np.sin(np.pi * t)
    body[:, 4] = 0.015 * np.cos(np.pi * t)
    body[:, 5] = 0.1 * t
    ref = body.copy()
    ref[:, 3:5] = 0.0
    phase = (t[:, None] + np.array([0.0 if i % 2 == 0 else 1.0 for i in range(legs)])[None, :]) % 2.0
    swing = phase < 1.0                                            # (n, legs)
    s = np.where(swing, phase, 0.0)
    foot = np.zeros((n, legs, 6))
    foot[:, :, 2] = robot.leg.neutral_pose()[2]
    foot[:, :, 0] = np.where(swing, -0.05 + 0.1 * s, 0.05 - 0.1 * (phase - 1.0))
    foot[:, :, 2] += np.where(swing, 0.06 * np.sin(np.pi * s), 0.0)
    foot[:, :, 3] = 0.02 * np.sin(2 * np.pi * phase)
    foot_ref = foot + 0.001
    thrust = np.where(swing[:, :, None], 60.0, 900.0) * (1.0 + 0.1 * np.arange(robot.leg.n_actuators))[None, None, :]
    twist = np.gradient(body, t, axis=0) if n > 1 else np.zeros_like(body)
    return {"t_s": t, "body_pose": body, "body_twist": twist, "body_ref": ref, "foot_ref": foot_ref, "foot_act": foot,
            "thrust_n": thrust,
            "contact": ~swing, "stance_w": (~swing).astype(float)}


def write_run_dir(path: str, robot: RobotConfig | None = None, duration_s: float = 4.0,
                  dt_s: float = 0.005) -> dict[str, np.ndarray]:
    """A run directory (``walk.csv``, ``summary.json``) of :func:`motion`; returns the arrays written."""
    robot = robot or RobotConfig(payload_kg=400.0)
    os.makedirs(path, exist_ok=True)
    t = np.round(np.arange(0.0, duration_s, dt_s), 6)
    a = motion(robot, t)
    write_trace_csv(a, os.path.join(path, "walk.csv"), every=1)
    write_json({"scenario": "tripod", "payload_kg": robot.payload_kg, "force_limit_n": robot.leg.thrust_limit_n,
                "duration_s": duration_s}, os.path.join(path, "summary.json"))
    return a
