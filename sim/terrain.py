"""The ground of the PyBullet robot's world, built from a :class:`sim.world_config.Terrain`."""

from __future__ import annotations

import numpy as np

from sim._quiet import bullet_client, pybullet
from sim.world_config import Terrain


def build_terrain(pb: bullet_client.BulletClient, terrain: Terrain) -> list[int]:
    """Build the ground plane at z = 0 (collision plane, thin box for drawing) and the terrain's features.

    Args:
        pb: the world's client.
        terrain: what to build.

    Returns:
        The multibody ids of the ground, plane first (the bodies a wheel can touch).
    """
    plane_shape = pb.createCollisionShape(pybullet.GEOM_PLANE)
    plane_visual = pb.createVisualShape(pybullet.GEOM_BOX, halfExtents=[25.0, 25.0, 0.005],
                                        visualFramePosition=[0.0, 0.0, -0.005], rgbaColor=[0.75, 0.78, 0.72, 1])
    ids = [pb.createMultiBody(0.0, plane_shape, plane_visual, [0.0, 0.0, 0.0])]
    for step in terrain.steps:
        half = [0.5 * step.size_m[0], 0.5 * step.size_m[1], 0.5 * step.height_m]
        shape = pb.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        visual = pb.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[0.55, 0.5, 0.45, 1])
        ids.append(pb.createMultiBody(0.0, shape, visual, [step.centre_m[0], step.centre_m[1], half[2]],
                                      pb.getQuaternionFromEuler([0.0, 0.0, step.yaw_rad])))
    if terrain.kind == "heightfield":
        heights = np.asarray(terrain.heights_m, dtype=float)
        rows, cols = heights.shape
        shape = pb.createCollisionShape(pybullet.GEOM_HEIGHTFIELD,
                                        meshScale=[terrain.cell_size_m, terrain.cell_size_m, 1.0],
                                        heightfieldData=heights.ravel().tolist(),
                                        numHeightfieldRows=cols, numHeightfieldColumns=rows)
        # Bullet centres the field on the middle of its height range
        centre_z = 0.5 * (float(heights.min()) + float(heights.max()))
        ids.append(pb.createMultiBody(0.0, shape, -1, [terrain.origin_m[0], terrain.origin_m[1], centre_z]))
        pb.changeVisualShape(ids[-1], -1, rgbaColor=[0.55, 0.5, 0.45, 1])
    for body in ids:
        pb.changeDynamics(body, -1, lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0,
                          restitution=0.0)
    return ids


__all__ = ["build_terrain"]
