"""The ground of the PyBullet robot's world: built from a :class:`sim.world_config.Terrain`, generated.

:func:`build_terrain` builds it in PyBullet; :func:`slope_heights` and :func:`rough_heights`
generate the height fields of the ``[world.terrain]`` kinds ``slope`` and ``rough``
(docs/walking.md); :func:`ground_height_m` is the ground's height at a point (where a robot starts).
"""

from __future__ import annotations

import math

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




# ------------------------------------------------------------------------------------
# generated ground: slopes and rough ground as height fields (pure numpy)
SLOPE_DIRECTIONS: tuple[str, ...] = ("up", "down", "across")
"""Which way a slope runs for a robot walking along +x: rising, falling, or rising to its left (+y)."""
SLOPE_MAX_DEG = 10.0
"""Steepest slope the scenarios accept (deg)."""
ROUGH_MAX_M = 0.05
"""Largest rough-ground amplitude accepted (m): within the legs' stroke with room for the swing."""


def _grid(size_m: tuple[float, float], cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    nx, ny = int(round(size_m[0] / cell_m)) + 1, int(round(size_m[1] / cell_m)) + 1
    x = (np.arange(nx) - (nx - 1) / 2) * cell_m
    y = (np.arange(ny) - (ny - 1) / 2) * cell_m
    return np.meshgrid(x, y)


def slope_heights(grade_deg: float, direction: str, start_m: float, length_m: float, size_m: tuple[float, float],
                  cell_size_m: float) -> np.ndarray:
    """Heights ``(ny, nx)`` (m, >= 0) of flat ground, a plane slope, flat ground again.

    ``up``: flat at 0 until ``x = start_m``, rising at ``grade_deg`` over ``length_m``, then a
    plateau. ``down``: a plateau at the slope's height until ``start_m``, falling to 0 over
    ``length_m``. ``across``: beyond ``x = start_m`` (faded in over ``length_m``) the ground
    rises toward +y at ``grade_deg`` through the level of the start at ``y = 0``; the whole field
    is lifted by half its width times the grade so it stays >= 0 (the robot starts on that level:
    :func:`ground_height_m`).
    """
    if direction not in SLOPE_DIRECTIONS:
        raise ValueError(f"slope direction must be one of {list(SLOPE_DIRECTIONS)}, got {direction!r}")
    xx, yy = _grid(size_m, cell_size_m)
    g = math.tan(math.radians(grade_deg))
    ramp = np.clip((xx - start_m) / length_m, 0.0, 1.0)            # 0 before, 1 after
    if direction == "up":
        return g * length_m * ramp
    if direction == "down":
        return g * length_m * (1.0 - ramp)
    half = 0.5 * size_m[1]
    return g * half + g * yy * ramp


def rough_heights(amplitude_m: float, correlation_m: float, size_m: tuple[float, float], cell_size_m: float,
                  flat_radius_m: float, seed: int) -> np.ndarray:
    """Heights ``(ny, nx)`` (m) of random rough ground within +-``amplitude_m`` of a mean level.

    White noise on the grid smoothed by a Gaussian of ``correlation_m`` (the size of a bump),
    scaled to a peak deviation of ``amplitude_m`` and lifted by ``amplitude_m`` so it is >= 0;
    the ground is level at that mean (``amplitude_m``) within ``flat_radius_m`` of the origin
    (the start), blended over one correlation length. Reproducible by ``seed``.
    """
    xx, yy = _grid(size_m, cell_size_m)
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(xx.shape)
    sigma = max(correlation_m / cell_size_m, 1e-9)
    half = int(math.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= k.sum()
    # separable Gaussian smoothing, reflecting at the edges
    pad = np.pad(noise, half, mode="reflect")
    pad = np.apply_along_axis(lambda r: np.convolve(r, k, mode="valid"), 1, pad)
    smooth = np.apply_along_axis(lambda c: np.convolve(c, k, mode="valid"), 0, pad)
    smooth = smooth / max(float(np.max(np.abs(smooth))), 1e-12) * amplitude_m
    r = np.hypot(xx, yy)
    fade = np.clip((r - flat_radius_m) / max(correlation_m, 1e-9), 0.0, 1.0)
    fade = fade * fade * (3 - 2 * fade)
    return amplitude_m + smooth * fade


def facet_deviation_m(terrain: Terrain) -> float:
    """Largest height difference (m) between PyBullet's surface of a height field and :func:`ground_height_m`.

    PyBullet splits every grid cell into two triangles; :func:`ground_height_m` interpolates the
    cell bilinearly. The two surfaces meet at the corners and differ most at the cell's centre,
    by a quarter of the cell's twist ``|h00 - h10 - h01 + h11|``. 0 for a terrain without a field.
    """
    if terrain.kind != "heightfield":
        return 0.0
    h = np.asarray(terrain.heights_m, dtype=float)
    return float(np.max(np.abs(h[:-1, :-1] - h[:-1, 1:] - h[1:, :-1] + h[1:, 1:]))) / 4.0


def facet_kink_rad(terrain: Terrain) -> float:
    """Largest change of slope (rad) from one grid cell of a height field to the next, along x or y.

    A rigid wheel rolling at speed v over a concave kink of angle a has its vertical velocity
    changed by about v a in one physics step: the impulse that the contact, not the tyre, then
    absorbs (docs/walking.md, wheel mode on rolling ground). 0 for a terrain without a field.
    """
    if terrain.kind != "heightfield":
        return 0.0
    h = np.asarray(terrain.heights_m, dtype=float)
    c = terrain.cell_size_m
    kinks = [np.abs(np.diff(np.arctan(np.diff(h, axis=a) / c), axis=a)) for a in (0, 1) if h.shape[a] > 2]
    return float(max((np.max(k) for k in kinks), default=0.0))


def ground_height_m(terrain: Terrain, x_m: float, y_m: float) -> float:
    """Height of the ground (m) at world ``(x_m, y_m)``: the plane, the boxes, the height field (bilinear)."""
    z = 0.0
    for step in terrain.steps:
        c, s_ = math.cos(-step.yaw_rad), math.sin(-step.yaw_rad)
        dx, dy = x_m - step.centre_m[0], y_m - step.centre_m[1]
        u, v = c * dx - s_ * dy, s_ * dx + c * dy
        if abs(u) <= 0.5 * step.size_m[0] and abs(v) <= 0.5 * step.size_m[1]:
            z = max(z, step.height_m)
    if terrain.kind == "heightfield":
        h = np.asarray(terrain.heights_m, dtype=float)
        ny, nx = h.shape
        cell = terrain.cell_size_m
        fx = (x_m - terrain.origin_m[0]) / cell + (nx - 1) / 2
        fy = (y_m - terrain.origin_m[1]) / cell + (ny - 1) / 2
        if 0 <= fx <= nx - 1 and 0 <= fy <= ny - 1:
            i0, j0 = min(int(fx), nx - 2), min(int(fy), ny - 2)
            a, b = fx - i0, fy - j0
            hz = ((1 - a) * (1 - b) * h[j0, i0] + a * (1 - b) * h[j0, i0 + 1] + (1 - a) * b * h[j0 + 1, i0]
                  + a * b * h[j0 + 1, i0 + 1])
            z = max(z, float(hz))
    return z


# ------------------------------------------------------------------------------------
# a wheel against an edge (the obstacle scenario's reasoning, docs/walking.md)
def wheel_reach_m(radius_m: float, height_m: float) -> float:
    """Horizontal distance (m) from a wheel's centre to where its rim is ``height_m`` above its ground contact.

    A wheel standing on the ground touches a step or a beam of that height once its centre comes within
    this distance of the face: ``sqrt(2 r h - h^2)`` below the axle, the radius at or above it.
    """
    r, h = float(radius_m), float(height_m)
    if not (r > 0.0 and h >= 0.0):
        raise ValueError(f"wheel radius must be > 0 and the height >= 0, got {radius_m!r} and {height_m!r}")
    return r if h >= r else math.sqrt(2.0 * r * h - h * h)


def wheel_climb_push_n(radius_m: float, height_m: float, load_n: float, drive_n: float) -> float:
    """Horizontal push (N) the body must add for a driven wheel to lift onto an edge of ``height_m`` (quasi-static).

    The wheel, pressed down with ``load_n`` by its leg, has left the lower ground and rests on the edge
    alone; the edge pushes it along the line to its axle, at ``theta`` from the vertical with
    ``cos(theta) = (r - h) / r``, and the hub drives it up the edge with ``drive_n`` (its torque over the
    radius, within friction). Lifting needs ``N cos(theta) + f sin(theta) = W`` and the leg to push
    ``P = N sin(theta) - f cos(theta)``: ``P = (W - f sin) tan - f cos``, never below 0. An edge at or
    above the axle lifts the wheel only if the drive alone carries the load (``inf`` otherwise).
    """
    r, h, w, f = float(radius_m), float(height_m), float(load_n), float(drive_n)
    if h <= 0.0:
        return 0.0
    if h >= r:
        return 0.0 if f >= w else math.inf
    cos_t = (r - h) / r
    sin_t = math.sqrt(1.0 - cos_t * cos_t)
    return max(0.0, (w - f * sin_t) * sin_t / cos_t - f * cos_t)


def wheel_climbable_m(radius_m: float, load_n: float, drive_n: float, push_n: float) -> float:
    """Highest edge (m) a driven wheel climbs with at most ``push_n`` of push (:func:`wheel_climb_push_n`)."""
    lo, hi = 0.0, float(radius_m)
    if wheel_climb_push_n(radius_m, hi, load_n, drive_n) <= push_n:
        return hi
    for _ in range(60):                           # bisection: the push grows with the height
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if wheel_climb_push_n(radius_m, mid, load_n, drive_n) <= push_n else (lo, mid)
    return lo


__all__ = ["ROUGH_MAX_M", "SLOPE_DIRECTIONS", "SLOPE_MAX_DEG", "build_terrain", "facet_deviation_m", "facet_kink_rad",
           "ground_height_m", "rough_heights", "slope_heights", "wheel_climb_push_n", "wheel_climbable_m",
           "wheel_reach_m"]
