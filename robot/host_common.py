"""What the host's modes share: the mode enum, the output record, the error, statics and rates."""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from legs.config import GRAVITY_MPS2
from legs.interfaces import LegReference
from robot import host_kernels
from robot.config import RobotConfig
from robot.statics import centre_of_mass_body_m

RATE_STEP_S = 1e-4
"""Time step of the central difference that gives every reference's rate (s)."""


class HostStateError(RuntimeError):
    """A command the host cannot carry out in its current mode (named in the message)."""


class RobotMode(enum.Enum):
    """Robot-level state."""

    STANDING = "standing"
    WALKING = "walking"
    WHEEL = "wheel"
    SAFE_STOP = "safe_stop"


@dataclass
class HostOutput:
    """What the host sends out every tick."""

    references: list[LegReference]
    """Every leg's reference."""
    wheel_modes: tuple[str, ...]
    """Per wheel: ``locked`` or ``velocity``."""
    wheel_speeds_radps: np.ndarray
    """Per wheel: commanded speed relative to its platform (rad/s; 0 when locked)."""


def toward_zero(x, step: float):  # noqa: ANN001, ANN201
    """``x`` (a float or an array) moved toward 0 by at most ``step``, landing exactly on 0."""
    return np.sign(x) * np.maximum(np.abs(x) - step, 0.0) if isinstance(x, np.ndarray) else \
        math.copysign(max(abs(x) - step, 0.0), x)


def central_rate(pose_at: Callable[[float], np.ndarray], t_s: float) -> np.ndarray:
    """Rate ``(6,)`` of ``pose_at`` at ``t_s`` by central difference over ``RATE_STEP_S``."""
    plus = pose_at(t_s + RATE_STEP_S)
    minus = pose_at(t_s - RATE_STEP_S)
    return (plus - minus) / (2.0 * RATE_STEP_S)


class StanceStatics:
    """Static ground-reaction wrenches of the stance legs, solved again only when they change.

    Args:
        robot: the robot model.
        refresh_m_rad: the body or a foot must move by more than this (m, rad) since the last
            solve, or the stance set change, for a new solve (the statics change by far less
            than the MPC notices in between).
    """

    def __init__(self, robot: RobotConfig, refresh_m_rad: float) -> None:
        self.robot = robot
        self.refresh_m_rad = refresh_m_rad
        self._key: np.ndarray | None = None
        """The stance weights ``(n_legs,)`` of the last solve (None: none since the last clear)."""
        self._body: np.ndarray | None = None
        self._feet: np.ndarray | None = None
        self._wrenches = np.zeros((robot.n_legs, 6))
        # the robot model's constants of the solve (robot.statics: centre of mass, contacts, weight)
        self._hip_rotations = np.ascontiguousarray(np.array([robot.hip_rotation(i) for i in range(robot.n_legs)],
                                                            dtype=float))
        self._com_body = np.ascontiguousarray(centre_of_mass_body_m(robot), dtype=float)
        self._wheel_drop_m = float(robot.foot_to_wheel_contact_m())
        self._weight_n = float(robot.total_mass_kg() * GRAVITY_MPS2)
        self._ground = np.zeros((robot.n_legs, 3))

    def clear(self) -> None:
        """Forget the last solve."""
        self._key = None

    def wrenches(self, body: np.ndarray, stance: np.ndarray, feet: np.ndarray) -> np.ndarray:
        """Wrenches ``(n_legs, 6)`` in leg frames: body pose ``(6,)``, weights ``(n_legs,)``, feet ``(n_legs, 6)``.

        Raises:
            ValueError: an argument of another shape (the compiled solve does not check its indices).
        """
        stance = np.asarray(stance, dtype=float)
        n = self.robot.n_legs
        if np.shape(body) != (6,) or stance.shape != (n,) or np.shape(feet) != (n, 6):
            raise ValueError(f"stance statics: body pose {np.shape(body)}, stance weights {stance.shape} and feet "
                             f"{np.shape(feet)} must be (6,), ({n},) and ({n}, 6)")
        if (self._key is not None and self._body is not None and self._feet is not None
                and host_kernels.statics_unchanged(stance, self._key, body, self._body, feet, self._feet,
                                                   self.refresh_m_rad)):
            return self._wrenches
        key = stance.copy()
        # robot.statics.ground_reactions_n and foot_wrench_in_leg_n per stance leg, in one compiled call
        # (a new array: the references handed out before keep the wrenches they were given)
        out = np.empty((self.robot.n_legs, 6))
        host_kernels.stance_wrenches(np.ascontiguousarray(body, dtype=float), np.ascontiguousarray(feet, dtype=float),
                                     key, self._hip_rotations, self._com_body, self._wheel_drop_m, self._weight_n,
                                     self._ground, out)
        self._feet = feet.copy()
        self._key, self._body, self._wrenches = key, body.copy(), out
        return out
