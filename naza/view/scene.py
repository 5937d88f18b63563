"""What the 3D view draws: the robot's geometry once (:func:`scene_json`) and one pose per frame (:class:`Framer`).

The geometry comes from the robot model alone: the body box, the hips (``robot.config``), every
leg's base and platform joint circles (``legs.config``), the wheels; the poses from a run's records
(body pose, every foot's measured pose in its leg frame, the host's references, the thrusts, the
stance weights). Every actuator's two joint points are placed in the world with the leg's inverse
kinematics (:class:`legs.kinematics.Kinematics`): base joint a_j in the leg frame N, platform
joint r + R b_j, both carried to the world by the body pose and the hip (``robot.frames``).

A frame (one JSON object) holds, with poses in the world frame (z up, m, rad)::

    t          plant time (s)
    mode       the robot mode
    body       body pose [x, y, z, roll, pitch, yaw]; body_rot its rotation, row-major (9,)
    body_ref   the host's body pose reference (6,)
    legs[i]    base (6, 3) and plat (6, 3) joint points, len (6,) actuator lengths (m),
               foot (3,) platform centroid, foot_rot (9,), ref (3,) the foot reference,
               thrust (6,) (N), stance the stance weight (1 carrying, 0 swinging)

A series row (:data:`SERIES_COLUMNS`) is the light part the plots and the body path need.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from legs.kinematics import Kinematics
from legs.rotation import rpy_to_matrix
from robot.config import RobotConfig

SERIES_COLUMNS: tuple[str, ...] = ("t", "x", "y", "z", "roll", "pitch", "yaw", "x_ref", "y_ref", "z_ref",
                                   "roll_ref", "pitch_ref", "yaw_ref")
"""The fixed columns of a series row; the per-leg ones follow: ``thrust_max_<i>`` then ``stance_<i>``."""


@dataclass(frozen=True)
class ActuatorLook:
    """How an actuator is drawn: a cylinder housing from the base joint, a piston rod to the platform joint.

    The defaults are the PyBullet robot's (``sim.bullet_common.BulletSettings``); a caller that
    has the world's settings passes them.
    """

    cylinder_length_m: float = 0.80
    """Length of the cylinder housing from its base joint (m)."""
    cylinder_radius_m: float = 0.04
    """Radius of the cylinder housing (m)."""
    piston_length_m: float = 0.45
    """Length of the piston rod, ending at the platform joint (m)."""
    piston_radius_m: float = 0.015
    """Radius of the piston rod (m)."""

    def __post_init__(self) -> None:
        for name in ("cylinder_length_m", "cylinder_radius_m", "piston_length_m", "piston_radius_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"ActuatorLook.{name} must be a number > 0, got {v!r}")


@dataclass(frozen=True)
class SceneSpec:
    """Everything the view draws that does not move.

    Attributes:
        robot: the robot model.
        name: the scenario's name (the page's title).
        terrain: the ground as :func:`terrain_json` describes it.
        actuator: how actuators are drawn.
    """

    robot: RobotConfig
    name: str = ""
    terrain: dict[str, Any] = field(default_factory=lambda: {"kind": "flat"})
    actuator: ActuatorLook = field(default_factory=ActuatorLook)


def terrain_json(terrain: Any) -> dict[str, Any]:
    """The ground for the page, from an object shaped like ``sim.world_config.Terrain`` (or None: flat).

    Returns ``{"kind": "flat"}``, ``{"kind": "steps", "steps": [{centre_m, size_m, height_m, yaw_rad}]}``
    or ``{"kind": "heightfield", "heights_m": rows along y of columns along x, "cell_size_m",
    "origin_m"}`` (the field centred on ``origin_m``, as PyBullet places it).
    """
    if terrain is None or terrain.kind == "flat":
        return {"kind": "flat"}
    if terrain.kind == "steps":
        return {"kind": "steps", "steps": [{"centre_m": list(s.centre_m), "size_m": list(s.size_m),
                                            "height_m": float(s.height_m), "yaw_rad": float(s.yaw_rad)}
                                           for s in terrain.steps]}
    if terrain.kind == "heightfield":
        return {"kind": "heightfield", "heights_m": np.asarray(terrain.heights_m, dtype=float).round(5).tolist(),
                "cell_size_m": float(terrain.cell_size_m), "origin_m": list(terrain.origin_m)}
    raise ValueError(f"terrain kind {terrain.kind!r} is not one the view can draw (flat, steps, heightfield)")


def scene_json(spec: SceneSpec, mode: str, **extra: Any) -> dict[str, Any]:
    """The page's scene description: geometry, terrain, limits; ``mode`` is ``live`` or ``replay``."""
    robot, leg = spec.robot, spec.robot.leg
    return {
        "mode": mode,
        "name": spec.name,
        "n_legs": robot.n_legs,
        "n_actuators": leg.n_actuators,
        "body_size_m": list(robot.body_size_m),
        "payload_kg": robot.payload_kg,
        "payload_side_m": _payload_side_m(robot),
        "payload_height_m": robot.payload_height_m,
        "hips_m": robot.hips_m().tolist(),
        "platform_radius_m": 0.5 * leg.platform_diameter_m,
        "base_radius_m": 0.5 * leg.base_diameter_m,
        "wheel_radius_m": robot.wheel_radius_m,
        "wheel_width_m": robot.wheel_width_m,
        "wheel_axle_m": robot.wheel_offset_m + robot.wheel_radius_m,
        "thrust_limit_n": leg.thrust_limit_n,
        "length_min_m": leg.length_min_m,
        "length_max_m": leg.length_max_m,
        "actuator": {k: getattr(spec.actuator, k) for k in
                     ("cylinder_length_m", "cylinder_radius_m", "piston_length_m", "piston_radius_m")},
        "terrain": spec.terrain,
        "series_columns": series_columns(robot.n_legs),
        **extra,
    }


def _payload_side_m(robot: RobotConfig) -> float:
    # the PyBullet robot's payload cube (sim/urdf.py): centred payload_height_m above the body top,
    # so its side is twice that; drawn only when there is a payload
    return max(2.0 * robot.payload_height_m, 0.01) if robot.payload_kg > 0 else 0.0


def series_columns(n_legs: int) -> list[str]:
    """Names of a series row's columns for ``n_legs`` legs."""
    return [*SERIES_COLUMNS, *(f"thrust_max_{i}" for i in range(n_legs)), *(f"stance_{i}" for i in range(n_legs))]


class Framer:
    """Turns a record's arrays into frames and series rows for one robot.

    Args:
        robot: the robot model.
    """

    def __init__(self, robot: RobotConfig) -> None:
        self.robot = robot
        self.kin = [Kinematics(robot.leg, f"leg {i}") for i in range(robot.n_legs)]
        self._base = np.asarray(robot.leg.base_joints_m(), dtype=float)

    def frame(self, t_s: float, body_pose: np.ndarray, body_ref: np.ndarray, foot_act: np.ndarray,
              foot_ref: np.ndarray, thrust_n: np.ndarray, stance: np.ndarray, mode: str = "") -> dict[str, Any]:
        """One frame (see the module docstring).

        Args:
            t_s: plant time (s).
            body_pose: body pose ``(6,)`` (world).
            body_ref: body pose reference ``(6,)`` (world; NaN where the host gave none).
            foot_act: every foot's measured pose in its leg frame ``(n_legs, 6)``.
            foot_ref: every foot's reference pose in its leg frame ``(n_legs, 6)``.
            thrust_n: thrusts ``(n_legs, n_actuators)`` (N).
            stance: stance weights ``(n_legs,)`` in [0, 1].
            mode: the robot mode.
        """
        robot = self.robot
        body_pose = np.asarray(body_pose, dtype=float)
        r_b = rpy_to_matrix(*body_pose[3:])
        p_b = body_pose[:3]
        legs = []
        for i in range(robot.n_legs):
            r_h, hip = robot.hip_rotation(i), robot.hips_m()[i]
            r_bh = r_b @ r_h
            o = p_b + r_b @ hip                                   # leg frame origin in the world
            pose = np.asarray(foot_act[i], dtype=float)
            ik = self.kin[i].inverse(pose)
            base = o + self._base @ r_bh.T                         # a_j
            plat = o + (ik.position_m[None, :] + ik.rho_m) @ r_bh.T    # r + R b_j
            ref = np.asarray(foot_ref[i][:3], dtype=float)
            legs.append({
                "base": _round(base), "plat": _round(plat), "len": _round(ik.lengths_m),
                "foot": _round(o + r_bh @ ik.position_m), "foot_rot": _round((r_bh @ ik.rotation).ravel()),
                "ref": _round(o + r_bh @ ref) if np.all(np.isfinite(ref)) else None,
                "thrust": _round(thrust_n[i], 3), "stance": _num(stance[i]),
            })
        return {"t": float(t_s), "mode": str(mode), "body": [float(v) for v in body_pose],
                "body_rot": _round(r_b.ravel()), "body_ref": [_num(v) for v in body_ref], "legs": legs}

    def series_row(self, t_s: float, body_pose: np.ndarray, body_ref: np.ndarray, thrust_n: np.ndarray,
                   stance: np.ndarray) -> list[float | None]:
        """One series row (:func:`series_columns`): body and reference, each leg's largest |thrust|, stance."""
        thrust_max = np.max(np.abs(np.asarray(thrust_n, dtype=float)), axis=1)
        return [float(t_s), *(_num(v) for v in body_pose), *(_num(v) for v in body_ref),
                *(_num(v) for v in thrust_max), *(_num(v) for v in stance)]


def _num(v: Any) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _round(a: np.ndarray, digits: int = 9) -> list[Any]:
    """A float array as (nested) lists, rounded to ``digits`` decimals (nm for metres: far below a pixel)."""
    return np.round(np.asarray(a, dtype=float), digits).tolist()
