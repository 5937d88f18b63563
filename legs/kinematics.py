"""Stewart leg kinematics: inverse, Jacobian J_p, forward (Newton on SO(3)), workspace.

Shapes: poses ``(6,)`` [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad] of the platform
centroid C in frame N; per-actuator arrays ``(6,)`` or ``(6, 3)`` (row i = actuator i).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from legs import kernels
from legs.config import LegConfig
from legs.errors import SingularJacobianError, WorkspaceError, require_finite
from legs.rotation import matrix_to_rpy, rpy_to_matrix


def condition_1norm(matrix: np.ndarray, inverse: np.ndarray) -> float:
    """1-norm condition number ||M||_1 ||M^-1||_1 of a square matrix given its inverse."""
    return float(np.abs(matrix).sum(axis=0).max() * np.abs(inverse).sum(axis=0).max())


class LegIK(NamedTuple):
    """Inverse kinematics of one pose.

    Attributes:
        position_m: platform centroid r in N, ``(3,)``.
        rotation: R (B to N), ``(3, 3)``.
        lengths_m: actuator lengths l_i, ``(6,)``.
        unit: unit vectors n_i (base to platform joint) in N, ``(6, 3)``.
        rho_m: rho_i = R b_i in N, ``(6, 3)``.
    """

    position_m: np.ndarray
    rotation: np.ndarray
    lengths_m: np.ndarray
    unit: np.ndarray
    rho_m: np.ndarray


class Kinematics:
    """Kinematics of one leg with geometry from a :class:`LegConfig`.

    Args:
        config: the leg's configuration.
        leg_name: name quoted in error messages (for example ``"leg 3"``).
    """

    def __init__(self, config: LegConfig, leg_name: str = "leg") -> None:
        self.config = config
        self.leg_name = leg_name
        self.base_m = np.ascontiguousarray(config.base_joints_m(), dtype=float)
        self.platform_m = np.ascontiguousarray(config.platform_joints_m(), dtype=float)
        self._cos_base = math.cos(math.radians(config.base_cone_limit_deg))
        self._cos_platform = math.cos(math.radians(config.platform_cone_limit_deg))

    @property
    def cone_cosines(self) -> tuple[float, float]:
        """Cosines of the base and the platform joint cone limits (the workspace check's bounds)."""
        return self._cos_base, self._cos_platform

    # Inverse ------------------------------------------------------------------------
    def inverse_rt(self, position_m: np.ndarray, rotation: np.ndarray) -> LegIK:
        """IK from position ``(3,)`` and rotation matrix ``(3, 3)``."""
        n = self.base_m.shape[0]
        lengths, unit, rho = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
        kernels.inverse_kinematics(self.base_m, self.platform_m, np.asarray(position_m, dtype=float),
                                   np.asarray(rotation, dtype=float), lengths, unit, rho)
        return LegIK(position_m, rotation, lengths, unit, rho)

    def inverse(self, pose: np.ndarray) -> LegIK:
        """IK of a pose ``(6,)``: lengths, unit vectors and rho (no workspace check)."""
        require_finite(f"{self.leg_name} pose", pose)
        return self.inverse_rt(np.asarray(pose[:3], dtype=float), rpy_to_matrix(pose[3], pose[4], pose[5]))

    # Jacobian -----------------------------------------------------------------------
    @staticmethod
    def jacobian(ik: LegIK) -> np.ndarray:
        """J_p ``(6, 6)`` = [n_1 .. n_6; rho_1 x n_1 .. rho_6 x n_6] (columns per actuator).

        Leg velocities: ldot = J_p^T [rdot; omega]; platform wrench of thrusts f: J_p f.
        """
        jac = np.empty((6, ik.unit.shape[0]))
        kernels.jacobian(ik.unit, ik.rho_m, jac)
        return jac

    # Workspace ----------------------------------------------------------------------
    def check_workspace(self, ik: LegIK, jacobian: np.ndarray | None = None, condition: bool = True) -> None:
        """Raise :class:`WorkspaceError` if the IK violates stroke, cone or conditioning limits.

        Args:
            ik: inverse kinematics of the pose to check.
            jacobian: J_p at that pose if already computed.
            condition: also check cond(J_p) (skipped in the control loop, where the model
                build refuses a singular J_p at the measured pose and plans are validated
                up front).
        """
        cfg = self.config
        kind, i, value = kernels.workspace_violation(ik.lengths_m, ik.unit, ik.rotation, cfg.length_min_m,
                                                     cfg.length_max_m, self._cos_base, self._cos_platform)
        if kind == 1:
            raise WorkspaceError(
                f"{self.leg_name}: actuator {i} length {value:.4f} m is below the "
                f"stroke limit length_min_m={cfg.length_min_m} m"
            )
        if kind == 2:
            raise WorkspaceError(
                f"{self.leg_name}: actuator {i} length {value:.4f} m is above the "
                f"stroke limit length_max_m={cfg.length_max_m} m"
            )
        # base normal in N is -z (legs hang down); platform normal is R's -z axis
        if kind == 3:
            self._raise_cone("base", i, value, cfg.base_cone_limit_deg)
        if kind == 4:
            self._raise_cone("platform", i, value, cfg.platform_cone_limit_deg)
        if not condition:
            return
        jac = self.jacobian(ik) if jacobian is None else jacobian
        try:
            cond = condition_1norm(jac, np.linalg.inv(jac))
        except np.linalg.LinAlgError:
            cond = math.inf
        if not cond <= cfg.condition_limit:
            raise WorkspaceError(
                f"{self.leg_name}: Jacobian condition number {cond:.1f} exceeds "
                f"condition_limit={cfg.condition_limit}"
            )

    def _raise_cone(self, joint: str, i: int, cos_angle: float, limit_deg: float) -> None:
        """Raise :class:`WorkspaceError` for actuator ``i`` whose angle at a joint exceeds its cone.

        Args:
            joint: ``"base"`` or ``"platform"``, quoted with the config field ``{joint}_cone_limit_deg``.
            i: the actuator.
            cos_angle: cosine of its angle to that joint's normal.
            limit_deg: the cone limit (deg), quoted in the message.
        """
        angle = math.degrees(math.acos(max(-1.0, min(1.0, cos_angle))))
        raise WorkspaceError(
            f"{self.leg_name}: actuator {i} {joint} joint angle {angle:.2f} deg exceeds "
            f"{joint}_cone_limit_deg={limit_deg}"
        )

    def inverse_checked(self, pose: np.ndarray, condition: bool = True) -> LegIK:
        """IK of a pose ``(6,)`` that raises :class:`WorkspaceError` outside the workspace."""
        ik = self.inverse(pose)
        self.check_workspace(ik, condition=condition)
        return ik

    def in_workspace(self, pose: np.ndarray) -> bool:
        """True if the pose ``(6,)`` passes every workspace check."""
        try:
            self.inverse_checked(pose)
        except WorkspaceError:
            return False
        return True

    # Forward ------------------------------------------------------------------------
    def forward(
        self,
        lengths_m: np.ndarray,
        guess_pose: np.ndarray | None = None,
        tol_m: float = 1e-10,
        max_iterations: int = 30,
    ) -> "ForwardResult":
        """Forward kinematics: lengths ``(6,)`` -> pose, by Newton iteration on SO(3).

        Each iteration solves J_p^T [dr; dphi] = l_meas - l(r, R) and updates
        r += dr, R = exp(dphi) R. Converged when max |l - l_meas| <= tol_m.

        Args:
            lengths_m: measured actuator lengths ``(6,)``.
            guess_pose: warm start ``(6,)``; the neutral pose when omitted.
            tol_m: residual tolerance on every length (m).
            max_iterations: iteration budget.

        Returns:
            A :class:`ForwardResult` with status and iteration count (never raises on
            non-convergence: the caller reads the status).
        """
        require_finite(f"{self.leg_name} lengths", lengths_m)
        guess = self.config.neutral_pose() if guess_pose is None else guess_pose
        return self.forward_rt(lengths_m, np.array(guess[:3], dtype=float),
                               rpy_to_matrix(guess[3], guess[4], guess[5]), tol_m, max_iterations)

    def forward_rt(
        self,
        lengths_m: np.ndarray,
        position_m: np.ndarray,
        rotation: np.ndarray,
        tol_m: float = 1e-10,
        max_iterations: int = 30,
    ) -> "ForwardResult":
        """As :meth:`forward`, warm-started from a position ``(3,)`` and rotation ``(3, 3)``."""
        r = np.array(position_m, dtype=float)
        rot = np.array(rotation, dtype=float)
        n = self.base_m.shape[0]
        lengths, unit, rho = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
        code, iterations, err = kernels.forward_kinematics(
            self.base_m, self.platform_m, np.asarray(lengths_m, dtype=float), r, rot, float(tol_m),
            int(max_iterations), lengths, unit, rho, np.empty((6, n)))
        return ForwardResult(FK_STATUSES[code], iterations, err, LegIK(r, rot, lengths, unit, rho))


class FKStatus(enum.Enum):
    """Outcome of a forward-kinematics solve."""

    CONVERGED = "converged"
    DIVERGED = "diverged"
    MAX_ITERATIONS = "max_iterations"
    SINGULAR = "singular"


FK_STATUSES = {kernels.FK_CONVERGED: FKStatus.CONVERGED, kernels.FK_DIVERGED: FKStatus.DIVERGED,
              kernels.FK_MAX_ITERATIONS: FKStatus.MAX_ITERATIONS, kernels.FK_SINGULAR: FKStatus.SINGULAR}


@dataclass(frozen=True)
class ForwardResult:
    """Forward kinematics result.

    Attributes:
        status: converged, diverged, max_iterations or singular.
        iterations: Newton iterations used.
        residual_m: max |l(pose) - l_meas| at the returned pose.
        ik: inverse kinematics at the returned pose (position, rotation, n_i, rho_i).
    """

    status: FKStatus
    iterations: int
    residual_m: float
    ik: LegIK

    @property
    def converged(self) -> bool:
        """True when the status is CONVERGED."""
        return self.status is FKStatus.CONVERGED

    @property
    def pose(self) -> np.ndarray:
        """Pose ``(6,)`` of the result."""
        return np.concatenate([self.ik.position_m, matrix_to_rpy(self.ik.rotation)])


def checked_solve_transpose(jacobian: np.ndarray, rhs: np.ndarray, condition_limit: float, leg_name: str) -> np.ndarray:
    """Solve J_p^T x = rhs, refusing a singular or ill-conditioned J_p.

    Raises:
        SingularJacobianError: cond(J_p) > condition_limit or not finite.
    """
    try:
        cond = condition_1norm(jacobian, np.linalg.inv(jacobian))
    except np.linalg.LinAlgError:
        cond = math.inf
    if not cond <= condition_limit:
        raise SingularJacobianError(
            f"{leg_name}: J_p condition number {cond:.3g} exceeds condition_limit={condition_limit}; "
            "refusing to invert it"
        )
    return np.linalg.solve(jacobian.T, rhs)
