"""Contracts between a leg controller and whatever plays the leg: numpy, PyBullet or hardware.

Every periodic part has the same lifecycle: ``reset(t_s, ...)`` then ``update(t_s, ...)``
(controllers) or ``step(thrust_n)`` (plants), with the clock injected (the plant's time).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

AXES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
"""Pose axes in order: index i of a pose ``(6,)`` [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad]."""


@dataclass(frozen=True)
class LegSensors:
    """What a leg controller may measure (the encoders of the six actuators).

    Attributes:
        t_s: plant time of the reading (s).
        lengths_m: actuator lengths ``(6,)``.
        rates_mps: actuator velocities ``(6,)``.
        true_pose: ground-truth platform pose ``(6,)`` for evaluation only (None on hardware).
        true_twist: ground-truth [rdot; omega] ``(6,)`` for evaluation only (None on hardware).
    """

    t_s: float
    lengths_m: np.ndarray
    rates_mps: np.ndarray
    true_pose: np.ndarray | None = None
    true_twist: np.ndarray | None = None


@dataclass(frozen=True)
class LegReference:
    """Desired motion of the platform (foot) in the leg's base frame N.

    Attributes:
        pose: desired pose ``(6,)`` [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad].
        pose_rate: its time derivative ``(6,)`` (m/s and rad/s of the Euler angles).
        leg_velocity_mps: when given ``(6,)``, drive the velocity loop directly and skip
            the position loop (the paper's velocity-step tuning case).
        external_wrench_n: a measured wrench ``(6,)`` on the foot from outside the leg (the
            ground reaction in stance): [force (N); torque about the centroid (N m)] in the
            leg frame. It enters the model as a measured disturbance in v(k).
    """

    pose: np.ndarray
    pose_rate: np.ndarray = field(default_factory=lambda: np.zeros(6))
    leg_velocity_mps: np.ndarray | None = None
    external_wrench_n: np.ndarray | None = None


@dataclass(frozen=True)
class LegCommand:
    """Output of one control cycle.

    Attributes:
        thrust_n: actuator thrusts ``(6,)``, within limits.
        status: solver or loop status text ("solved", "fallback:...", "pi", "fk:...").
        ok: False when a fallback was applied this cycle.
        solve_time_us: wall time of the whole control step (microseconds).
        qp_iterations: OSQP iterations (0 for PI).
        fk_iterations: forward-kinematics Newton iterations this cycle.
        pose_estimate: platform pose from forward kinematics ``(6,)``.
        length_ref_m: desired lengths ``(6,)``.
        velocity_ref_mps: velocity-loop reference ``(6,)``.
    """

    thrust_n: np.ndarray
    status: str
    ok: bool
    solve_time_us: float
    qp_iterations: int
    fk_iterations: int
    pose_estimate: np.ndarray
    length_ref_m: np.ndarray
    velocity_ref_mps: np.ndarray


R = TypeVar("R")
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def record(cls: type[R], *values: Any) -> R:
    """``cls(*values)`` for a frozen dataclass without ``__post_init__``, built for the hot loop.

    The same object as the constructor's (every field given, in order), without the frozen
    dataclass's per-field ``object.__setattr__`` (about 0.7 us less for a :class:`LegCommand`).

    Raises:
        TypeError: not as many values as ``cls`` has fields, or ``cls`` has a ``__post_init__``.
    """
    names = _FIELD_NAMES.get(cls)
    if names is None:
        if hasattr(cls, "__post_init__") or hasattr(cls, "__slots__"):
            raise TypeError(f"record() builds plain frozen dataclasses only; {cls.__name__} has a "
                            "__post_init__ or __slots__")
        names = _FIELD_NAMES[cls] = tuple(f.name for f in fields(cls))  # type: ignore[arg-type]
    if len(values) != len(names):
        raise TypeError(f"{cls.__name__} has {len(names)} fields, got {len(values)} values")
    obj = object.__new__(cls)
    obj.__dict__.update(zip(names, values, strict=True))
    return obj


@runtime_checkable
class LegPlant(Protocol):
    """A leg to control: numpy rigid body, PyBullet multibody or the real leg."""

    sample_time_s: float
    """Control period the plant advances per step (s)."""

    def reset(self, t_s: float, pose: np.ndarray) -> LegSensors:
        """Place the platform at ``pose`` ``(6,)`` at rest at time ``t_s``; return the reading."""
        ...

    def step(self, thrust_n: np.ndarray) -> LegSensors:
        """Apply thrusts ``(6,)`` for one sample period and return the new reading."""
        ...


@runtime_checkable
class LegControllerProtocol(Protocol):
    """A leg controller: position loop plus a velocity loop (MPC or PI)."""

    name: str

    def reset(self, t_s: float, sensors: LegSensors) -> None:
        """Forget history and align with the current reading."""
        ...

    def update(self, t_s: float, reference: LegReference, sensors: LegSensors) -> LegCommand:
        """One control cycle at plant time ``t_s``."""
        ...
