"""The compiled leg-frame readings of sim/sensor_kernels.py against the numpy form they replaced."""

from __future__ import annotations

import numpy as np

from legs.rotation import cross_rows, exp_so3
from sim.sensor_kernels import leg_frame_states
from tests.conftest import random_count

REL = 1e-12


def _rotation(rng: np.random.Generator) -> np.ndarray:
    return exp_so3(rng.normal(size=3))


def ref_leg_frame_states(p_b, r_b, v_b, w_b, p_f, r_f, v_f, w_f, hip_rot, hip_in_leg):  # noqa: ANN001, ANN201
    """The numpy block PyBulletRobot.read() ran before the kernel."""
    r_nt = (r_b @ hip_rot).transpose(0, 2, 1)
    rel = p_f - p_b
    v_rel = v_f - v_b - cross_rows(np.broadcast_to(w_b, rel.shape), rel)
    r_rel = r_nt @ r_f
    out = np.empty((p_f.shape[0], 12))
    out[:, 0:3] = np.einsum("kij,kj->ki", r_nt, rel) - hip_in_leg
    out[:, 3] = np.arctan2(r_rel[:, 2, 1], r_rel[:, 2, 2])
    out[:, 4] = np.arcsin(np.clip(-r_rel[:, 2, 0], -1.0, 1.0))
    out[:, 5] = np.arctan2(r_rel[:, 1, 0], r_rel[:, 0, 0])
    out[:, 6:9] = np.einsum("kij,kj->ki", r_nt, v_rel)
    out[:, 9:12] = np.einsum("kij,kj->ki", r_nt, w_f - w_b)
    return out


def test_leg_frame_states_match_the_numpy_reference(rng: np.random.Generator) -> None:
    """Random body and feet states; per column max-norm agreement to 1e-12 of the column's size."""
    n = 6
    out = np.empty((n, 12))
    for _ in range(random_count(200)):
        p_b, v_b, w_b = rng.normal(size=3), rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.5
        r_b = _rotation(rng)
        p_f = p_b + rng.normal(size=(n, 3)) * 0.8
        r_f = np.array([_rotation(rng) for _ in range(n)])
        v_f, w_f = rng.normal(size=(n, 3)) * 0.3, rng.normal(size=(n, 3)) * 0.5
        hip_rot = np.array([exp_so3(np.array([0.0, 0.0, a])) for a in rng.uniform(-np.pi, np.pi, n)])
        hip_in_leg = rng.normal(size=(n, 3))
        leg_frame_states(p_b, r_b, v_b, w_b, p_f, r_f, v_f, w_f, hip_rot, hip_in_leg, out)
        ref = ref_leg_frame_states(p_b, r_b, v_b, w_b, p_f, r_f, v_f, w_f, hip_rot, hip_in_leg)
        for cols in (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)):
            scale = max(float(np.max(np.abs(ref[:, cols]))), 1e-300)
            assert float(np.max(np.abs(out[:, cols] - ref[:, cols]))) <= REL * scale


def test_copy_finite_copies_only_finite_arrays_and_names_the_first_bad_entry(rng: np.random.Generator) -> None:
    from sim.sensor_kernels import copy_finite

    for _ in range(random_count(50)):
        src = rng.normal(size=(6, 6)) * 1e3
        dst = rng.normal(size=(6, 6))
        before = dst.copy()
        if rng.random() < 0.5:           # a NaN or an inf somewhere: nothing copied, its index returned
            bad = rng.integers(0, 36, size=rng.integers(1, 4))
            src.flat[bad] = rng.choice([np.nan, np.inf, -np.inf], size=bad.size)
            assert copy_finite(src, dst) == int(np.flatnonzero(~np.isfinite(src))[0])
            assert np.array_equal(dst, before)
        else:
            assert copy_finite(src, dst) == -1
            assert np.array_equal(dst, src)
