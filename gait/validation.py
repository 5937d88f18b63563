"""Validation: foot references checked against every leg's workspace and the smoothing limits.

:class:`WorkspaceGuard` checks references against each leg's workspace
(:meth:`legs.kinematics.Kinematics.inverse_checked`) before they are sent; :func:`validate_plan`
samples a whole planned walk (a sequence of :class:`WalkCommand`, applied by
:func:`apply_command`) up front
and refuses it with :class:`gait.errors.GaitWorkspaceError` / :class:`gait.errors.GaitLimitError`,
or returns a :class:`PlanReport`. Per-leg arrays are ``(n_legs, ...)`` (``docs/gait.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gait.config import GAIT_NAMES, GaitConfig
from gait.errors import GaitLimitError, GaitWorkspaceError
from gait.footholds import FootPlanner, make_planner
from gait.scheduler import GaitMode
from legs.config import DEFAULT_LEG, LegConfig
from legs.errors import ConfigError, WorkspaceError
from legs.kinematics import Kinematics


class WorkspaceGuard:
    """Checks foot references against every leg's workspace before they are sent.

    Args:
        n_legs: number of legs.
        leg: leg configuration (the same for all legs).
        leg_names: names quoted in errors; ``"leg i"`` when omitted.
    """

    def __init__(self, n_legs: int, leg: LegConfig = DEFAULT_LEG, leg_names: Sequence[str] | None = None) -> None:
        if not isinstance(n_legs, int) or isinstance(n_legs, bool) or n_legs < 1:
            raise ConfigError(f"n_legs must be an integer >= 1, got {n_legs!r}")
        names = [f"leg {i}" for i in range(n_legs)] if leg_names is None else list(leg_names)
        if len(names) != n_legs:
            raise ConfigError(f"leg_names must hold {n_legs} names, got {len(names)}")
        self.n_legs = n_legs
        self.leg_names = names
        self._kin = [Kinematics(leg, name) for name in names]
        self._pose = np.zeros(6)

    def check(self, t_s: float, positions_m: np.ndarray, context: str = "") -> None:
        """Raise :class:`GaitWorkspaceError` if any foot position ``(n_legs, 3)`` is outside.

        The pose checked is [x, y, z, 0, 0, 0] in the leg frame (stroke, joint cones and
        conditioning, as :meth:`Kinematics.inverse_checked`).
        """
        pos = np.asarray(positions_m, dtype=float)
        if pos.shape != (self.n_legs, 3):
            raise ConfigError(f"positions_m must have shape ({self.n_legs}, 3), got {pos.shape}")
        for i, kin in enumerate(self._kin):
            self._pose[:3] = pos[i]
            try:
                kin.inverse_checked(self._pose)
            except WorkspaceError as exc:
                raise GaitWorkspaceError.from_workspace_error(
                    exc, leg_index=i, leg_name=self.leg_names[i], t_s=t_s, context=context) from exc


@dataclass(frozen=True)
class WalkCommand:
    """One command of a planned walk.

    Attributes:
        t_s: when (s, from the plan's reset at 0).
        action: ``"start"`` (with ``twist``), ``"twist"`` (new ``twist``), ``"switch"`` (to
            ``gait``) or ``"stop"``.
        twist: [vx_mps, vy_mps, yaw_rate_radps] for start and twist.
        gait: gait name for switch.
    """

    t_s: float
    action: str
    twist: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gait: str = ""

    def __post_init__(self) -> None:
        if not (isinstance(self.t_s, (int, float)) and math.isfinite(self.t_s) and self.t_s >= 0.0):
            raise ConfigError(f"t_s must be a finite number >= 0, got {self.t_s!r}")
        if self.action not in ("start", "twist", "switch", "stop"):
            raise ConfigError(f"action must be start, twist, switch or stop, got {self.action!r}")
        if self.action == "switch" and self.gait not in GAIT_NAMES:
            raise ConfigError(f"switch needs a gait of {GAIT_NAMES}, got {self.gait!r}")


@dataclass(frozen=True)
class PlanReport:
    """What :func:`validate_plan` saw.

    Attributes:
        duration_s: simulated plan time (s).
        samples: samples checked.
        min_stance_legs: fewest legs on the ground at any sample.
        max_reach_m: largest horizontal foot offset from its hip (m).
        peak_velocity_mps: largest |velocity| per axis x, y, z over all legs ``(3,)``.
        peak_acceleration_mps2: largest |acceleration| per axis ``(3,)``.
        peak_jerk_mps3: largest |mean jerk over a sample| per axis ``(3,)``.
        ended_standing: the plan ended standing (after a stop).
        final_body_pose: body pose at the end ``(3,)`` [x_m, y_m, yaw_rad].
    """

    duration_s: float
    samples: int
    min_stance_legs: int
    max_reach_m: float
    peak_velocity_mps: np.ndarray
    peak_acceleration_mps2: np.ndarray
    peak_jerk_mps3: np.ndarray
    ended_standing: bool
    final_body_pose: np.ndarray


def apply_command(planner: FootPlanner, command: WalkCommand) -> None:
    """Apply one :class:`WalkCommand` to a planner at its time."""
    if command.action == "start":
        planner.start(command.t_s, command.twist)
    elif command.action == "twist":
        planner.set_twist(command.t_s, command.twist)
    elif command.action == "switch":
        planner.switch_gait(command.t_s, command.gait)
    else:
        planner.stop(command.t_s)


def validate_plan(commands: Sequence[WalkCommand], leg_bases_m: np.ndarray, config: GaitConfig | None = None,
                  leg: LegConfig = DEFAULT_LEG, sample_period_s: float = 0.01, end_t_s: float | None = None,
                  settle_limit_s: float = 120.0, check_limits: bool = True,
                  leg_yaw_rad: Sequence[float] | np.ndarray | None = None) -> PlanReport:
    """Sample a whole planned walk up front and refuse it if any reference would be unsafe.

    A fresh scheduler and planner (from ``config``) run the commands from a reset at t = 0,
    sampled every ``sample_period_s``; every sample's foot references are checked against
    every leg's workspace and, with ``check_limits``, against the smoothing limits of
    ``config.smoothing`` (|velocity|, |acceleration| and the mean jerk over a sample, per
    axis). The run ends at ``end_t_s``, or when omitted once standing after the last command
    (at most ``settle_limit_s`` after it).

    Args:
        commands: the walk, in time order.
        leg_bases_m: leg base positions in the body frame ``(n_legs, 3)`` (m).
        config: gait configuration; defaults when omitted.
        leg: leg configuration for the workspace.
        sample_period_s: sample period (s).
        end_t_s: end of the check (s); see above when omitted.
        settle_limit_s: longest run after the last command when ``end_t_s`` is omitted (s).
        check_limits: also check the smoothing limits.
        leg_yaw_rad: yaw of each leg frame relative to the body ``(n_legs,)`` (rad), zeros if omitted.

    Returns:
        A :class:`PlanReport`.

    Raises:
        GaitWorkspaceError: a foot would leave its workspace (names leg, time and limit).
        GaitLimitError: a foot reference would exceed a smoothing limit.
    """
    cfg = config if config is not None else GaitConfig()
    cmds = sorted(commands, key=lambda c: c.t_s)
    if not (isinstance(sample_period_s, (int, float)) and math.isfinite(sample_period_s) and sample_period_s > 0):
        raise ConfigError(f"sample_period_s must be a finite number > 0, got {sample_period_s!r}")
    planner = make_planner(cfg, leg_bases_m, leg, leg_yaw_rad)
    guard = WorkspaceGuard(planner.n_legs, leg)
    limits = cfg.smoothing
    v_lim = np.asarray(limits.max_velocity_mps)
    a_lim = np.asarray(limits.max_acceleration_mps2)
    j_lim = np.asarray(limits.max_jerk_mps3)
    last_cmd = cmds[-1].t_s if cmds else 0.0
    t_end = end_t_s if end_t_s is not None else last_cmd + settle_limit_s
    targets = planner.reset(0.0)
    peak_v, peak_a, peak_j = np.zeros(3), np.zeros(3), np.zeros(3)
    prev_acc = targets.accelerations_mps2.copy()
    min_stance = planner.n_legs
    max_reach = 0.0
    k, samples, next_cmd = 0, 0, 0
    t = 0.0
    ended_standing = False
    while True:
        guard.check(t, targets.positions_m, context="validate_plan")
        samples += 1
        reach = float(np.max(np.hypot(targets.positions_m[:, 0], targets.positions_m[:, 1])))
        max_reach = max(max_reach, reach)
        min_stance = min(min_stance, targets.phase.n_stance)
        if k > 0:
            jerk = (targets.accelerations_mps2 - prev_acc) / sample_period_s
            for name, values, lim, peak in (("max_velocity_mps", targets.velocities_mps, v_lim, peak_v),
                                            ("max_acceleration_mps2", targets.accelerations_mps2, a_lim, peak_a),
                                            ("max_jerk_mps3", jerk, j_lim, peak_j)):
                mag = np.abs(values)
                np.maximum(peak, mag.max(axis=0), out=peak)
                if check_limits and np.any(mag > lim):
                    i, ax = np.unravel_index(int(np.argmax(mag / lim)), mag.shape)
                    raise GaitLimitError(
                        f"gait refused: leg {i} at t={t:.4f} s needs |{'xyz'[ax]}| {mag[i, ax]:.4g} above "
                        f"{name}={tuple(lim.tolist())}", leg_index=int(i), t_s=t, limit=name)
        prev_acc[:] = targets.accelerations_mps2
        if end_t_s is None and next_cmd >= len(cmds) and t >= last_cmd and \
                planner.scheduler.mode is GaitMode.STANDING:
            ended_standing = True
            break
        if t >= t_end - 1e-12:
            break
        k += 1
        t_next = min(k * sample_period_s, t_end)
        while next_cmd < len(cmds) and cmds[next_cmd].t_s <= t_next + 1e-12:
            apply_command(planner, cmds[next_cmd])
            next_cmd += 1
        t = t_next
        targets = planner.update(t)
    ended_standing = ended_standing or planner.scheduler.mode is GaitMode.STANDING
    return PlanReport(t, samples, min_stance, max_reach, peak_v, peak_a, peak_j, ended_standing,
                      planner.body_pose.copy())


__all__ = ["PlanReport", "WalkCommand", "WorkspaceGuard", "apply_command", "validate_plan"]
