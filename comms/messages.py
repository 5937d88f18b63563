"""The lockstep's messages as objects: what a plant, host or leg node puts on the wire and reads back.

Every function turns a :mod:`robot.tick` or :mod:`legs.interfaces` record into the fields of one
message of :mod:`comms.schema`, or the fields back into the record. JSON round-trips floats
exactly, so a record survives the trip bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from legs.interfaces import LegReference, LegSensors
from robot.tick import HostStep, WheelCommand


def sensors_message(tick: int, sensors: LegSensors, hold_thrust_n: np.ndarray) -> dict[str, Any]:
    """The ``leg_sensors`` fields of one reading (ground truth is not sent) and the leg's held thrust (N)."""
    return {"t_s": float(sensors.t_s), "tick": tick, "lengths_m": sensors.lengths_m, "rates_mps": sensors.rates_mps,
            "hold_thrust_n": hold_thrust_n}


def sensors_from_message(msg: Mapping[str, Any]) -> LegSensors:
    """A :class:`LegSensors` (no ground truth) from ``leg_sensors`` fields."""
    return LegSensors(msg["t_s"], np.array(msg["lengths_m"], dtype=float), np.array(msg["rates_mps"], dtype=float))


def wire_sensors(sensors: LegSensors) -> LegSensors:
    """What a leg node receives of a reading: t_s, lengths and rates, ground truth dropped."""
    return LegSensors(float(sensors.t_s), np.array(sensors.lengths_m, dtype=float),
                      np.array(sensors.rates_mps, dtype=float))


def reference_message(t_s: float, reference: LegReference) -> dict[str, Any]:
    """The ``leg_ref`` fields of a reference valid from ``t_s`` (s)."""
    return {"t_s": float(t_s), "pose": reference.pose, "pose_rate": reference.pose_rate,
            "leg_velocity_mps": reference.leg_velocity_mps}


def target_message(tick: int, t_s: float, reference: LegReference) -> dict[str, Any]:
    """The ``leg_target`` fields of the reference of tick ``tick`` at plant time ``t_s`` (s)."""
    return {"t_s": float(t_s), "tick": tick, "pose": reference.pose, "pose_rate": reference.pose_rate,
            "leg_velocity_mps": reference.leg_velocity_mps, "external_wrench_n": reference.external_wrench_n}


def host_cmd_message(tick: int, t_s: float, step: HostStep) -> dict[str, Any]:
    """The ``host_cmd`` fields of the host's decisions for tick ``tick`` at plant time ``t_s`` (s)."""
    return {"t_s": float(t_s), "tick": tick, "wheel_modes": list(step.wheels.modes),
            "wheel_speeds_radps": list(step.wheels.speeds_radps), "mode": step.mode, "body_ref": step.body_ref,
            "foot_ref": np.concatenate([r.pose for r in step.targets]), "stance_w": step.stance_w}


def host_step_from_message(msg: Mapping[str, Any], n_legs: int) -> HostStep:
    """A :class:`robot.tick.HostStep` from ``host_cmd`` fields (targets carry the poses only).

    Raises:
        ValueError: the per-leg arrays do not hold ``n_legs`` legs.
    """
    modes, speeds, stance = msg["wheel_modes"], msg["wheel_speeds_radps"], msg["stance_w"]
    foot = np.array(msg["foot_ref"], dtype=float)
    if len(modes) != n_legs or len(speeds) != n_legs or len(stance) != n_legs or foot.size != 6 * n_legs:
        raise ValueError(f"host command for {len(modes)} wheels, {len(stance)} stance weights and "
                         f"{foot.size // 6} feet; the robot has {n_legs} legs")
    foot = foot.reshape(n_legs, 6)
    return HostStep(tuple(LegReference(foot[i]) for i in range(n_legs)),
                    WheelCommand(tuple(modes), tuple(float(v) for v in speeds)), str(msg["mode"]),
                    np.array(msg["body_ref"], dtype=float), np.array(stance, dtype=float))


def hold_host_step(n_legs: int) -> HostStep:
    """What the plant records before the host's first command: wheels as reset, references unknown (NaN)."""
    return HostStep(tuple(LegReference(np.full(6, math.nan)) for _ in range(n_legs)),
                    WheelCommand(("locked",) * n_legs, (0.0,) * n_legs), "unknown", np.full(6, math.nan),
                    np.full(n_legs, math.nan))


def leg_cmd_message(tick: int, t_s: float, cmd: Any) -> dict[str, Any]:
    """The ``leg_cmd`` fields of a leg's command (a :class:`legs.interfaces.LegCommand`) for tick ``tick``."""
    return {"t_s": float(t_s), "tick": tick, "thrust_n": np.asarray(cmd.thrust_n, dtype=float),
            "solve_us": max(0.0, float(getattr(cmd, "solve_time_us", 0.0))), "ok": bool(getattr(cmd, "ok", True)),
            "status": str(getattr(cmd, "status", ""))[:128]}


def target_from_message(msg: Mapping[str, Any]) -> LegReference:
    """A :class:`LegReference` (external wrench included) from ``leg_target`` fields."""
    vel = msg["leg_velocity_mps"]
    wrench = msg["external_wrench_n"]
    return LegReference(np.array(msg["pose"], dtype=float), np.array(msg["pose_rate"], dtype=float),
                        None if vel is None else np.array(vel, dtype=float),
                        None if wrench is None else np.array(wrench, dtype=float))


def reference_from_message(msg: Mapping[str, Any]) -> LegReference:
    """A :class:`LegReference` from ``leg_ref`` fields."""
    vel = msg["leg_velocity_mps"]
    return LegReference(np.array(msg["pose"], dtype=float), np.array(msg["pose_rate"], dtype=float),
                        None if vel is None else np.array(vel, dtype=float))
