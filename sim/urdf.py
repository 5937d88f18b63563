"""URDF text of the PyBullet models: the actuator chains of both worlds and the robot's export.

Both worlds build their actuators as U-P chains written by :func:`chain_urdf`: hanging from
the leg's base plate in :class:`sim.pybullet_leg.PyBulletLegPlant` (cylinder first, piston
tip at the platform), rising from each platform in :class:`sim.pybullet_robot.PyBulletRobot`
(piston rod first, cylinder end at the body). :func:`urdf_texts` is the robot's body and foot,
:func:`export_urdf` writes them with the closures (docs/pybullet-robot.md).
"""

from __future__ import annotations

import json
import math
import os
from typing import TYPE_CHECKING

import numpy as np

from legs.config import LegConfig
from legs.kinematics import Kinematics
from legs.rotation import matrix_to_rpy, rpy_to_matrix
from robot.config import RobotConfig
from sim.bullet_common import TINY_INERTIA_KGM2, TINY_MASS_KG, ActuatorBody, BulletSettings, write_text
from sim.world_config import PyBulletRobotConfig

if TYPE_CHECKING:
    from sim.pybullet_robot import PyBulletRobot

TINY_PAYLOAD_SIDE_M = 0.01
"""Smallest side of the payload box when payload_height_m is 0 (m)."""


# Actuator chains (both worlds) ------------------------------------------------------------
def chain_frames(leg: LegConfig, rising: bool = False) -> list[np.ndarray]:
    """Chain frames Q_i ``(3, 3)``: z along the neutral actuator direction, x horizontal.

    Args:
        leg: the leg.
        rising: False: in N, z from a_i down to b_i (the leg's chains hang from its base);
            True: in the platform frame B, z from b_i up to a_i (the robot's chains rise).
    """
    ik = Kinematics(leg).inverse(leg.neutral_pose())
    frames = []
    for n in ik.unit:
        z = -n if rising else n
        x = np.cross(np.array([0.0, 0.0, 1.0]), z)
        x /= np.linalg.norm(x)
        frames.append(np.column_stack([x, np.cross(z, x), z]))
    return frames


def chain_urdf(leg: LegConfig, dims: BulletSettings, act: ActuatorBody, parent_link: str, joints_m: np.ndarray,
               frames: list[np.ndarray], prefix: str = "", rising: bool = False) -> list[str]:
    """URDF lines of one leg's six U-P chains starting at ``parent_link``.

    Chain i: revolute ``{prefix}u{i}_x`` (parent to ``{prefix}cross{i}``), revolute
    ``{prefix}u{i}_y`` (to the first actuator link), prismatic ``{prefix}p{i}`` (to the second,
    whose frame origin is the chain's far end). Hanging (``rising`` False): the cylinder
    housing first, then the piston rod ending at its tip. Rising: the piston rod first, then
    the cylinder housing ending at its upper end. The joint-to-joint length is the prismatic
    position plus ``length_min_m``; a positive joint force extends the actuator.

    Args:
        leg: the leg (masses, stroke, limits).
        dims: actuator sizes and whether the stroke has end stops.
        act: the actuators' mass distribution.
        parent_link: the link the chains start from.
        joints_m: U-joint centres ``(6, 3)`` in the parent link's frame (m).
        frames: chain frames ``(3, 3)`` in the parent link's frame (:func:`chain_frames`).
        prefix: prefix of every joint and link name.
        rising: the chains' direction (see above).
    """
    stroke = leg.length_max_m - leg.length_min_m
    lower, upper = (0.0, stroke) if dims.stroke_limits else (1.0, -1.0)   # lower > upper: no limit
    cylinder = ("cylinder", act.cylinder_mass_kg, act.cylinder_com_m, act.cylinder_inertia_kgm2,
                dims.cylinder_radius_m, dims.cylinder_length_m)
    piston = ("piston", act.piston_mass_kg, act.piston_com_m, act.piston_inertia_kgm2, dims.piston_radius_m,
              dims.piston_length_m)
    (first, m1, com1, i1, r1, l1), (second, m2, com2, i2, r2, l2) = (piston, cylinder) if rising else (cylinder, piston)
    parts: list[str] = []
    for i in range(leg.n_actuators):
        parts += [
            f'  <joint name="{prefix}u{i}_x" type="continuous">', f'    <parent link="{parent_link}"/>',
            f'    <child link="{prefix}cross{i}"/>',
            f'    <origin xyz="{_fmt(joints_m[i])}" rpy="{_fmt(matrix_to_rpy(frames[i]))}"/>',
            '    <axis xyz="1 0 0"/>', '  </joint>',
            f'  <link name="{prefix}cross{i}">', inertial_xml(TINY_MASS_KG, 0.0, (TINY_INERTIA_KGM2,) * 2),
            '  </link>',
            f'  <joint name="{prefix}u{i}_y" type="continuous">', f'    <parent link="{prefix}cross{i}"/>',
            f'    <child link="{prefix}{first}{i}"/>', '    <origin xyz="0 0 0" rpy="0 0 0"/>',
            '    <axis xyz="0 1 0"/>', '  </joint>',
            f'  <link name="{prefix}{first}{i}">', inertial_xml(m1, com1, i1), visual_xml(com1, r1, l1), '  </link>',
            f'  <joint name="{prefix}p{i}" type="prismatic">', f'    <parent link="{prefix}{first}{i}"/>',
            f'    <child link="{prefix}{second}{i}"/>', f'    <origin xyz="0 0 {leg.length_min_m!r}" rpy="0 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{lower!r}" upper="{upper!r}" effort="{leg.thrust_limit_n!r}" '
            f'velocity="{leg.leg_speed_limit_mps!r}"/>', '  </joint>',
            f'  <link name="{prefix}{second}{i}">', inertial_xml(m2, -com2, i2), visual_xml(-com2, r2, l2),
            '  </link>',
        ]
    return parts


def _fmt(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)


def inertial_xml(mass_kg: float, com_z_m: float, inertia: tuple[float, float]) -> str:
    """URDF inertial element: centre of mass on the link's z axis, (transverse, axial) inertia."""
    it, ia = inertia
    return (f'    <inertial><origin xyz="0 0 {com_z_m!r}" rpy="0 0 0"/><mass value="{mass_kg!r}"/>'
            f'<inertia ixx="{it!r}" ixy="0" ixz="0" iyy="{it!r}" iyz="0" izz="{ia!r}"/></inertial>')


def visual_xml(centre_z_m: float, radius_m: float, length_m: float) -> str:
    """URDF visual element: a cylinder along the link's z axis (for rendering only)."""
    return (f'    <visual><origin xyz="0 0 {centre_z_m!r}"/><geometry><cylinder radius="{radius_m!r}" '
            f'length="{length_m!r}"/></geometry></visual>')


# The robot ---------------------------------------------------------------------------------
def wheel_axle_m(robot: RobotConfig) -> float:
    """Distance from the platform centroid down to the wheel's axle (m)."""
    return robot.wheel_offset_m + robot.wheel_radius_m


def lumped_body_share_kg(leg: LegConfig) -> float:
    """The share of one actuator's mass the lumped legs put at its body joint a_i (kg).

    :meth:`legs.config.LegConfig.lumped_actuator_mass_kg` (piston plus a third of the cylinder,
    the leg model's lumping) goes to the platform joint b_i; the rest of the cylinder, two
    thirds, stays at a_i on the body, so that the robot weighs what it weighs articulated.
    """
    return leg.cylinder_mass_kg + leg.piston_mass_kg - leg.lumped_actuator_mass_kg()


def point_masses_inertia(mass_kg: float, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre ``(3,)`` and inertia ``(3, 3)`` about it of equal point masses at ``points_m`` ``(N, 3)``."""
    pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
    centre = pts.mean(axis=0)
    rel = pts - centre
    inertia = mass_kg * (np.sum(rel * rel) * np.eye(3) - rel.T @ rel)
    return centre, inertia


INERTIA_ROUNDING = 1e-12
"""Products of inertia below this fraction of the largest moment are written as 0: PyBullet
diagonalises a URDF inertia, and a product of rounding size (1e-18) on equal moments would
turn the link's inertial frame, which is a base's reported frame, by 45 degrees."""


def _inertia_xml(mass_kg: float, origin_m: np.ndarray, inertia: np.ndarray) -> str:
    i = np.array(inertia, dtype=float)
    off = ~np.eye(3, dtype=bool)
    i[off & (np.abs(i) < INERTIA_ROUNDING * float(np.abs(np.diag(i)).max()))] = 0.0
    return (f'    <inertial><origin xyz="{_fmt(origin_m)}" rpy="0 0 0"/><mass value="{mass_kg!r}"/>'
            f'<inertia ixx="{float(i[0, 0])!r}" ixy="{float(i[0, 1])!r}" ixz="{float(i[0, 2])!r}" '
            f'iyy="{float(i[1, 1])!r}" iyz="{float(i[1, 2])!r}" izz="{float(i[2, 2])!r}"/></inertial>')


def urdf_texts(robot: RobotConfig, config: PyBulletRobotConfig) -> tuple[str, str]:
    """URDF texts of the body and of one foot, for the config's leg model.

    Articulated: the body (body box and payload) and the foot (platform, wheel, six chains).
    Lumped (:func:`lumped_urdf_texts`): the body with its share of the actuators, the foot
    of platform (with its share) and wheel.
    """
    if config.leg_model == "lumped":
        return lumped_urdf_texts(robot, config)
    return _articulated_urdf_texts(robot, config)


def lumped_urdf_texts(robot: RobotConfig, config: PyBulletRobotConfig) -> tuple[str, str]:
    """URDF texts of the lumped legs' body and foot (docs/pybullet-robot.md, the lumped legs).

    The body: the articulated body plus a fixed link ``housings`` holding, as point masses at
    the 36 body joints a_i, the cylinders' share :func:`lumped_body_share_kg` (no link when it
    is 0). The foot: the platform carrying, at its six joints b_i, the leg model's lumped mass
    (piston plus a third of the cylinder, :meth:`legs.config.LegConfig.moving_inertia_kgm2`),
    and the wheel; no chains.
    """
    leg = robot.leg
    body_urdf, foot_urdf = _articulated_urdf_texts(robot, config)
    share = lumped_body_share_kg(leg)
    if share > 0.0:
        hips = robot.hips_m()
        a_m = leg.base_joints_m()
        points = np.array([hips[k] + a_m @ robot.hip_rotation(k).T for k in range(robot.n_legs)])
        total = share * points.shape[0] * points.shape[1]
        centre, inertia = point_masses_inertia(share, points)
        housings = ['  <joint name="housings_mount" type="fixed">', '    <parent link="body"/>',
                    '    <child link="housings"/>', '    <origin xyz="0 0 0" rpy="0 0 0"/>', '  </joint>',
                    '  <link name="housings">', _inertia_xml(total, centre, inertia), '  </link>']
        body_urdf = body_urdf.replace("</robot>\n", "\n".join(housings) + "\n</robot>\n")
    plat_mass = leg.moving_mass_kg(actuators=True)
    plat = f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{leg.platform_mass_kg!r}"/>'
    start = foot_urdf.index(plat)
    end = foot_urdf.index("\n", start)
    foot_urdf = (foot_urdf[:start] + _inertia_xml(plat_mass, np.zeros(3), leg.moving_inertia_kgm2(actuators=True))
                 + foot_urdf[end:])
    cut = foot_urdf.index('  <joint name="u0_x"')
    return body_urdf, foot_urdf[:cut] + "</robot>\n"


def _articulated_urdf_texts(robot: RobotConfig, config: PyBulletRobotConfig) -> tuple[str, str]:
    cfg, leg = config, robot.leg
    sx, sy, sz = robot.body_size_m
    ixx, iyy, izz = (float(v) for v in robot.body_inertia_kgm2())
    box = f'<box size="{sx!r} {sy!r} {sz!r}"/>'
    parts = ['<?xml version="1.0"?>', '<robot name="naza_body">', '  <link name="body">',
             f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{robot.body_mass_kg!r}"/>'
             f'<inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" izz="{izz!r}"/></inertial>',
             f'    <visual><origin xyz="0 0 0"/><geometry>{box}</geometry></visual>',
             f'    <collision><origin xyz="0 0 0"/><geometry>{box}</geometry></collision>', '  </link>']
    if robot.payload_kg > 0.0:
        side = max(2.0 * robot.payload_height_m, TINY_PAYLOAD_SIDE_M)
        inertia = robot.payload_kg * side * side / 6.0                 # cube about its centre
        z = 0.5 * sz + robot.payload_height_m
        parts += ['  <joint name="payload_mount" type="fixed">', '    <parent link="body"/>',
                  '    <child link="payload"/>', f'    <origin xyz="0 0 {z!r}" rpy="0 0 0"/>', '  </joint>',
                  '  <link name="payload">',
                  f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{robot.payload_kg!r}"/>'
                  f'<inertia ixx="{inertia!r}" ixy="0" ixz="0" iyy="{inertia!r}" iyz="0" izz="{inertia!r}"/>'
                  '</inertial>',
                  f'    <visual><origin xyz="0 0 0"/><geometry><box size="{side!r} {side!r} {side!r}"/>'
                  '</geometry></visual>', '  </link>']
    parts.append('</robot>')
    px, py, pz = leg.platform_inertia_kgm2
    r, w, mw = robot.wheel_radius_m, robot.wheel_width_m, robot.wheel_mass_kg
    i_axle, i_trans = 0.5 * mw * r * r, mw * (3.0 * r * r + w * w) / 12.0
    cyl = f'<cylinder radius="{r!r}" length="{w!r}"/>'
    tread = cyl if cfg.wheel_collision == "cylinder" else f'<sphere radius="{r!r}"/>'     # a crowned tyre
    half_pi = repr(0.5 * math.pi)
    foot = ['<?xml version="1.0"?>', '<robot name="naza_foot">', '  <link name="platform">',
            f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{leg.platform_mass_kg!r}"/>'
            f'<inertia ixx="{px!r}" ixy="0" ixz="0" iyy="{py!r}" iyz="0" izz="{pz!r}"/></inertial>',
            f'    <visual><origin xyz="0 0 0"/><geometry><cylinder radius="{0.5 * leg.platform_diameter_m!r}" '
            'length="0.02"/></geometry></visual>', '  </link>',
            '  <joint name="wheel" type="continuous">', '    <parent link="platform"/>',
            '    <child link="wheel"/>',
            f'    <origin xyz="0 0 {-wheel_axle_m(robot)!r}" rpy="0 0 0"/>', '    <axis xyz="0 1 0"/>', '  </joint>',
            '  <link name="wheel">',
            f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mw!r}"/>'
            f'<inertia ixx="{i_trans!r}" ixy="0" ixz="0" iyy="{i_axle!r}" iyz="0" izz="{i_trans!r}"/></inertial>',
            f'    <visual><origin xyz="0 0 0" rpy="{half_pi} 0 0"/><geometry>{cyl}</geometry></visual>',
            f'    <collision><origin xyz="0 0 0" rpy="{half_pi} 0 0"/><geometry>{tread}</geometry></collision>',
            '  </link>']
    foot += chain_urdf(leg, cfg, ActuatorBody.from_configs(leg, cfg), "platform", leg.platform_joints_m(),
                       chain_frames(leg, rising=True), rising=True)
    foot.append('</robot>')
    return "\n".join(parts) + "\n", "\n".join(foot) + "\n"


def export_urdf(world: PyBulletRobot, directory: str | os.PathLike[str]) -> dict[str, str]:
    """Write the model: the open-chain body, one foot, and the closures beside them.

    For the lumped legs the foot is its platform and wheel, the JSON lists no closures and the
    36 force elements (body point in the body frame, platform point in the platform frame).

    Files in ``directory`` (created): ``naza_body.urdf`` (body box and payload;
    floating base), ``naza_foot.urdf`` (platform, wheel and six chains, loaded once per
    leg) and ``naza_closures.json`` (the 36 spherical joints: cylinder link and point in
    its link frame and in its centre-of-mass frame, body point, plus each foot's standing
    pose and the degree-of-freedom count). Load both URDFs with
    ``flags=URDF_USE_INERTIA_FROM_FILE``.

    Args:
        world: the world whose model and standing pose are written.
        directory: the folder (created).

    Returns:
        Paths by role: ``body``, ``foot``, ``closures``.
    """
    folder = os.fspath(directory)
    os.makedirs(folder, exist_ok=True)
    paths = {"body": os.path.join(folder, "naza_body.urdf"), "foot": os.path.join(folder, "naza_foot.urdf"),
             "closures": os.path.join(folder, "naza_closures.json")}
    body_urdf, foot_urdf = urdf_texts(world.robot, world.config)
    body_pose = world.standing_body_pose()
    hips = world.robot.hips_m()
    r_b = rpy_to_matrix(*body_pose[3:])
    feet = []
    for k, pose in enumerate(world.standing_foot_poses()):
        r_n = r_b @ world.robot.hip_rotation(k)
        p = body_pose[:3] + r_b @ hips[k] + r_n @ pose[:3]
        feet.append({"leg": k, "name": f"foot{k}", "urdf": os.path.basename(paths["foot"]),
                     "standing_position_m": p.tolist(), "standing_rpy_rad": matrix_to_rpy(r_n).tolist()})
    n, m = world.n_legs, world.n_actuators
    closures: list[dict[str, object]] = [{"type": "point2point", "leg": k, "actuator": i,
                 "parent": f"foot{k}", "parent_urdf": os.path.basename(paths["foot"]),
                 "parent_link": f"cylinder{i}", "parent_point_link_frame_m": [0.0, 0.0, 0.0],
                 "parent_point_com_frame_m": [0.0, 0.0, world.actuator.cylinder_com_m],
                 "child": "body", "child_urdf": os.path.basename(paths["body"]), "child_link": "body",
                 "child_point_link_frame_m": world.body_joints_m[k, i].tolist(),
                 "child_point_com_frame_m": world.body_joints_m[k, i].tolist()}
                for k in range(n) for i in range(m)]
    if world.config.leg_model == "lumped":
        # no chains: the actuators are force elements between the body and platform joints
        b_m = world.leg.platform_joints_m()
        elements = [{"type": "force_element", "leg": k, "actuator": i,
                     "body_point_m": world.body_joints_m[k, i].tolist(), "platform_point_m": b_m[i].tolist()}
                    for k in range(n) for i in range(m)]
        closures, dof = [], {"body_multibody": 6, "foot_multibody": 7, "coordinates": 6 + 7 * n,
                             "closure_equations": 0, "mechanism": 6 + n * m + n}
    else:
        elements, dof = [], {"body_multibody": 6, "foot_multibody": 7 + 3 * m, "coordinates": 6 + n * (7 + 3 * m),
                             "closure_equations": 3 * n * m, "mechanism": 6 + n * m + n}
    doc = {
        "leg_model": world.config.leg_model,
        "force_elements": elements,
        "standing_body_pose": body_pose.tolist(),
        "feet": feet,
        "closures": closures,
        "length_offsets_m": world.length_offsets_m.tolist(),
        "wheel_joint": "wheel",
        "dof": dof,
    }
    write_text(paths["body"], body_urdf)
    write_text(paths["foot"], foot_urdf)
    write_text(paths["closures"], json.dumps(doc, indent=2) + "\n")
    return paths


__all__ = ["INERTIA_ROUNDING", "TINY_PAYLOAD_SIDE_M", "chain_frames", "chain_urdf", "export_urdf", "inertial_xml",
           "lumped_body_share_kg", "lumped_urdf_texts", "point_masses_inertia", "urdf_texts", "visual_xml",
           "wheel_axle_m"]
