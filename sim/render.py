"""Pictures of the PyBullet robot: TinyRenderer images, PNG files and the frames of a run.

The camera follows the body (:class:`sim.world_config.PyBulletRobotConfig` ``camera_*``).
:class:`FrameRecorder` is what :meth:`sim.pybullet_robot.PyBulletRobot.advance` calls every
``frame_period_s`` of simulated time: it writes a PNG into ``frames_dir`` and moves the GUI's
camera after the body. PNGs are written by matplotlib (``matplotlib.image.imsave``).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import matplotlib.image
import numpy as np

from sim._quiet import bullet_client, pybullet
from sim.world_config import PyBulletRobotConfig

if TYPE_CHECKING:
    from sim.pybullet_robot import PyBulletRobot

FIELD_OF_VIEW_DEG = 50.0
"""Vertical field of view of the rendering camera (deg)."""
NEAR_M, FAR_M = 0.05, 60.0
"""Clipping distances of the rendering camera (m)."""
FRAME_TIME_TOLERANCE_S = 1e-12
"""A frame is due when the plant time is within this of its time (s): float sums of the period."""


def render_rgb(world: PyBulletRobot, width: int = 640, height: int = 480) -> np.ndarray:
    """Image ``(height, width, 3)`` uint8 of the world from TinyRenderer, the camera following the body."""
    pb = world.client
    cfg = world.config
    target = world.body_state()[0][:3]
    view = pb.computeViewMatrixFromYawPitchRoll(cameraTargetPosition=target.tolist(),
                                                distance=cfg.camera_distance_m, yaw=cfg.camera_yaw_deg,
                                                pitch=cfg.camera_pitch_deg, roll=0.0, upAxisIndex=2)
    proj = pb.computeProjectionMatrixFOV(fov=FIELD_OF_VIEW_DEG, aspect=width / height, nearVal=NEAR_M, farVal=FAR_M)
    _, _, rgba, _, _ = pb.getCameraImage(width, height, view, proj, renderer=pybullet.ER_TINY_RENDERER,
                                         shadow=1, lightDirection=[1.0, 1.0, 2.0])
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()


def render_png(world: PyBulletRobot, path: str | os.PathLike[str], width: int = 640, height: int = 480) -> str:
    """Write a PNG of the world's current state (:func:`render_rgb`); return its path (folder created)."""
    out = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    matplotlib.image.imsave(out, render_rgb(world, width, height), format="png")
    return out


def colour_robot(pb: bullet_client.BulletClient, body_id: int, payload_link: int | None, foot_ids: list[int],
                 wheel: int, rods: list[int], housings: list[int]) -> None:
    """Colours of the robot for the GUI and the TinyRenderer frames.

    Args:
        pb: the world's client.
        body_id: the body multibody.
        payload_link: the body's payload link (None: no payload).
        foot_ids: the feet multibodies.
        wheel: the feet's wheel link.
        rods: the piston rod links of a foot (one per actuator).
        housings: the cylinder housing links of a foot (one per actuator).
    """
    pb.changeVisualShape(body_id, -1, rgbaColor=[0.35, 0.45, 0.6, 1])
    if payload_link is not None:
        pb.changeVisualShape(body_id, payload_link, rgbaColor=[0.7, 0.55, 0.3, 1])
    for foot in foot_ids:
        pb.changeVisualShape(foot, -1, rgbaColor=[0.9, 0.5, 0.15, 1])
        pb.changeVisualShape(foot, wheel, rgbaColor=[0.08, 0.08, 0.08, 1])
        for rod, housing in zip(rods, housings, strict=True):
            pb.changeVisualShape(foot, rod, rgbaColor=[0.8, 0.8, 0.82, 1])
            pb.changeVisualShape(foot, housing, rgbaColor=[0.25, 0.25, 0.28, 1])


class FrameRecorder:
    """The frames of a run: every ``frame_period_s``, a PNG into ``frames_dir`` and the GUI camera moved.

    Args:
        config: the world's options (``frames_dir``, ``frame_period_s``, ``frame_size_px``,
            ``gui`` and the camera).
    """

    def __init__(self, config: PyBulletRobotConfig) -> None:
        self.config = config
        self.next_s = 0.0
        """Plant time of the next frame (s)."""
        self.index = 0
        """Number of the next PNG file."""

    def reset(self, t_s: float) -> None:
        """Start again at plant time ``t_s`` (s): the next frame is due at once, numbered 0."""
        self.next_s = t_s
        self.index = 0

    def due(self, t_s: float) -> bool:
        """True when a frame is due at plant time ``t_s`` (s)."""
        return t_s >= self.next_s - FRAME_TIME_TOLERANCE_S

    def record(self, world: PyBulletRobot) -> None:
        """Write the frame (frames_dir), move the GUI's camera after the body, schedule the next frame."""
        cfg = self.config
        if cfg.frames_dir is not None:
            width, height = cfg.frame_size_px
            render_png(world, os.path.join(cfg.frames_dir, f"frame_{self.index:05d}.png"), width, height)
            self.index += 1
        self.next_s += cfg.frame_period_s
        if cfg.gui:
            target = world.body_state()[0][:3]
            world.client.resetDebugVisualizerCamera(cfg.camera_distance_m, cfg.camera_yaw_deg, cfg.camera_pitch_deg,
                                                    target.tolist())


__all__ = ["FrameRecorder", "colour_robot", "render_png", "render_rgb"]
