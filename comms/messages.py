"""The lockstep's messages as objects: what a plant, host or leg node puts on the wire and reads back.

Every function turns a :mod:`robot.tick` or :mod:`legs.interfaces` record into the fields of one
message of :mod:`comms.schema`, or the fields back into the record. The binary form
(:mod:`comms.binary`) carries every float's bits and JSON its shortest exact repr, so a record
survives the trip bit for bit. Decoded arrays are lists (JSON) or read-only numpy arrays (binary):
every function here reads either.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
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


# ------------------------------------------------------------------------------------
# one message per group of legs (a leg process serving several legs)
def group_sensors_message(tick: int, legs: Sequence[int], sensors: Sequence[LegSensors],
                          hold_thrust_n: Sequence[np.ndarray]) -> dict[str, Any]:
    """The ``group_sensors`` fields of the readings of ``legs`` (index = leg) and their held thrusts (N)."""
    return {"t_s": float(sensors[legs[0]].t_s), "tick": tick, "legs": list(legs),
            "lengths_m": np.concatenate([sensors[i].lengths_m for i in legs]),
            "rates_mps": np.concatenate([sensors[i].rates_mps for i in legs]),
            "hold_thrust_n": np.concatenate([hold_thrust_n[i] for i in legs])}


def leg_sensors_of_group(msg: Mapping[str, Any], j: int, n_actuators: int) -> dict[str, Any]:
    """The ``leg_sensors`` fields of the ``j``-th leg of a ``group_sensors`` message."""
    a, b = j * n_actuators, (j + 1) * n_actuators
    return {"t_s": msg["t_s"], "tick": msg["tick"], "lengths_m": msg["lengths_m"][a:b],
            "rates_mps": msg["rates_mps"][a:b], "hold_thrust_n": msg["hold_thrust_n"][a:b]}


def group_cmd_message(tick: int, t_s: float, answers: Sequence[tuple[int, Mapping[str, Any]]]) -> dict[str, Any]:
    """The ``group_cmd`` fields of ``(leg, leg_cmd fields)`` pairs (:func:`leg_cmd_message`), ascending legs."""
    return {"t_s": float(t_s), "tick": tick, "legs": [leg for leg, _ in answers],
            "thrust_n": np.concatenate([np.asarray(m["thrust_n"], dtype=float) for _, m in answers])
            if answers else [],
            "solve_us": [float(m["solve_us"]) for _, m in answers], "ok": [bool(m["ok"]) for _, m in answers],
            "status": [str(m["status"]) for _, m in answers]}


def legs_target_message(tick: int, t_s: float, references: Sequence[LegReference]) -> dict[str, Any]:
    """The ``legs_target`` fields of every leg's reference (index = leg) for tick ``tick`` at ``t_s`` (s)."""
    zeros = np.zeros(6)
    vel = [r.leg_velocity_mps for r in references]
    wrench = [r.external_wrench_n for r in references]
    return {"t_s": float(t_s), "tick": tick, "pose": np.concatenate([r.pose for r in references]),
            "pose_rate": np.concatenate([r.pose_rate for r in references]),
            "velocity_given": [v is not None for v in vel],
            "leg_velocity_mps": np.concatenate([zeros if v is None else v for v in vel]),
            "wrench_given": [w is not None for w in wrench],
            "external_wrench_n": np.concatenate([zeros if w is None else w for w in wrench])}


def targets_from_legs_message(msg: Mapping[str, Any], legs: Sequence[int]) -> list[LegReference]:
    """The references of ``legs`` from ``legs_target`` fields (None where a leg's field was not given).

    Raises:
        ValueError: the message holds fewer legs than ``max(legs) + 1``, or its arrays disagree.
    """
    n = len(msg["velocity_given"])
    if (len(msg["wrench_given"]) != n or any(len(msg[k]) != 6 * n for k in
                                             ("pose", "pose_rate", "leg_velocity_mps", "external_wrench_n"))):
        raise ValueError(f"legs_target arrays disagree on the number of legs ({n} flags)")
    if max(legs) >= n:
        raise ValueError(f"legs_target for {n} legs; this process serves legs {list(legs)}")
    out = []
    for i in legs:
        a, b = 6 * i, 6 * i + 6
        out.append(LegReference(np.array(msg["pose"][a:b], dtype=float), np.array(msg["pose_rate"][a:b], dtype=float),
                                np.array(msg["leg_velocity_mps"][a:b], dtype=float) if msg["velocity_given"][i]
                                else None,
                                np.array(msg["external_wrench_n"][a:b], dtype=float) if msg["wrench_given"][i]
                                else None))
    return out
