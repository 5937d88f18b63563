"""The typed configuration of the gait package: foot arch, jerk limits, foot planner.

Every quantity is SI with its unit in the field name; every dataclass is frozen and checks
its fields in ``__post_init__`` (messages name the field and the value); ``from_mapping``
builds one from a TOML table and refuses unknown keys by name. TOML is read only at the
entry point, never here. Defaults are the paper's arch (320 mm x 80 mm in 3 s) and limits
chosen above that arch's peaks (see ``docs/gait.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Mapping, TypeVar

from legs.config import CONTROL_PERIOD_S
from legs.errors import ConfigError, check_non_negative, check_number, check_positive, reject_unknown_keys

GAIT_NAMES: tuple[str, ...] = ("tripod", "ripple", "wave")
"""Named gaits :func:`gait.patterns.make_gait` knows."""

_T = TypeVar("_T")


def _positive_triple(name: str, value: object) -> None:
    if not isinstance(value, tuple) or len(value) != 3:
        raise ConfigError(f"{name} must be a tuple of 3 numbers (x, y, z), got {value!r}")
    for k, v in enumerate(value):
        check_positive(f"{name}[{k}]", v)


def _from_mapping(cls: type[_T], data: Mapping[str, Any], what: str, tuples: tuple[str, ...] = ()) -> _T:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{what} config must be a mapping (a TOML table), got {type(data).__name__}")
    reject_unknown_keys(data, (f.name for f in fields(cls)), f"{what} config")  # type: ignore[arg-type]
    kwargs = dict(data)
    for name in tuples:
        if name in kwargs and isinstance(kwargs[name], list):
            kwargs[name] = tuple(kwargs[name])
    return cls(**kwargs)


@dataclass(frozen=True)
class CycloidConfig:
    """One foot arch (the swing of one foot over the ground).

    The defaults are the paper's arch: 320 mm wide, 80 mm high, 3 s per arch, forward.
    """

    stride_m: float = 0.32
    """Arch width: horizontal distance from lift-off to touchdown over the ground (m, >= 0)."""
    height_m: float = 0.08
    """Apex height of the arch above the straight line lift-off to touchdown (m, > 0)."""
    duration_s: float = 3.0
    """Time of one arch, lift-off to touchdown: the swing duration (s, > 0)."""
    heading_rad: float = 0.0
    """Direction of the arch in the horizontal plane, from +x towards +y (rad): 0 forward,
    pi/2 sideways to the left, a tangent angle when turning."""

    def __post_init__(self) -> None:
        check_non_negative("stride_m", self.stride_m)
        check_positive("height_m", self.height_m)
        check_positive("duration_s", self.duration_s)
        check_number("heading_rad", self.heading_rad)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "CycloidConfig":
        """Build from a mapping (a TOML table), refusing unknown keys by name."""
        return _from_mapping(cls, data, "cycloid")


@dataclass(frozen=True)
class SmoothingConfig:
    """Jerk limits of every foot reference (Ruckig, 3 DoF x, y, z in the leg frame).

    The defaults sit above the peaks of the paper's arch (0.32 m/s, 0.49 m/s^2, 1.9 m/s^3,
    see ``docs/gait.md``) so the nominal arch passes unchanged and only transitions or
    over-fast commands are limited.
    """

    max_velocity_mps: tuple[float, float, float] = (0.5, 0.5, 0.5)
    """Velocity limit of the foot per axis x, y, z (m/s)."""
    max_acceleration_mps2: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Acceleration limit of the foot per axis x, y, z (m/s^2)."""
    max_jerk_mps3: tuple[float, float, float] = (4.0, 4.0, 4.0)
    """Jerk limit of the foot per axis x, y, z (m/s^3)."""
    control_period_s: float = CONTROL_PERIOD_S
    """Period at which references are produced (s): one :meth:`FootSmoother.update` per period.
    Defaults to the robot's ``legs.config.CONTROL_PERIOD_S``; another value suits the smoother on its
    own (tests, benchmarks), and a scenario refuses one that differs from the robot's period."""
    ruckig_period_s: float = CONTROL_PERIOD_S
    """Period of a new Ruckig segment (s): an integer multiple of ``control_period_s``; the
    ticks in between are sampled on the same jerk-limited segment (exact interpolation)."""
    recovery_rate_per_s: float = 2.0
    """Bandwidth of the way back to the nominal when the limits cut it off (1/s): position,
    velocity and acceleration loops at 1x, 3x and 9x this rate."""

    def __post_init__(self) -> None:
        for name in ("max_velocity_mps", "max_acceleration_mps2", "max_jerk_mps3"):
            _positive_triple(name, getattr(self, name))
        for name in ("control_period_s", "ruckig_period_s", "recovery_rate_per_s"):
            check_positive(name, getattr(self, name))
        ratio = self.ruckig_period_s / self.control_period_s
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ConfigError(
                f"ruckig_period_s ({self.ruckig_period_s}) must be an integer multiple >= 1 of "
                f"control_period_s ({self.control_period_s}), got ratio {ratio:.6g}"
            )

    @property
    def ticks_per_segment(self) -> int:
        """Control ticks per Ruckig segment (``ruckig_period_s / control_period_s``)."""
        return int(round(self.ruckig_period_s / self.control_period_s))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "SmoothingConfig":
        """Build from a mapping (a TOML table), refusing unknown keys by name."""
        return _from_mapping(cls, data, "smoothing",
                             ("max_velocity_mps", "max_acceleration_mps2", "max_jerk_mps3"))


@dataclass(frozen=True)
class PlannerConfig:
    """Options of the foot planner (body twist filter, footholds, stopping)."""

    twist_ramp_s: float = 3.0
    """Duration of the quintic blend from the current body twist to a newly commanded one (s);
    body acceleration peaks at 1.875 * change / twist_ramp_s."""
    stop_tolerance_m: float = 1e-3
    """When stopping, a foot closer than this to its final standing foothold takes no more step (m)."""
    prediction_step_s: float = 0.02
    """Integration step of the body-pose prediction used to place footholds (s)."""
    max_yaw_rate_radps: float = 1.0
    """Largest accepted commanded yaw rate (rad/s); larger commands are refused."""
    max_speed_mps: float = 1.0
    """Largest accepted commanded horizontal body speed (m/s); larger commands are refused."""

    def __post_init__(self) -> None:
        for f in fields(self):
            check_positive(f.name, getattr(self, f.name))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "PlannerConfig":
        """Build from a mapping (a TOML table), refusing unknown keys by name."""
        return _from_mapping(cls, data, "planner")


@dataclass(frozen=True)
class GaitConfig:
    """Everything the gait service needs, one table per component.

    The swing duration of every gait is ``arch.duration_s``; the gait cycle follows from the
    duty factor beta as ``cycle_s = arch.duration_s / (1 - beta)``.
    """

    gait: str = "tripod"
    """Gait at start: one of ``GAIT_NAMES``."""
    arch: CycloidConfig = field(default_factory=CycloidConfig)
    """The swing arch (its stride is the nominal one; the walking stride follows the twist)."""
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    """Jerk limits of the foot references."""
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    """Foot planner options."""

    def __post_init__(self) -> None:
        if self.gait not in GAIT_NAMES:
            raise ConfigError(f"gait must be one of {GAIT_NAMES}, got {self.gait!r}")
        for name, kind in (("arch", CycloidConfig), ("smoothing", SmoothingConfig), ("planner", PlannerConfig)):
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(f"{name} must be a {kind.__name__}, got {getattr(self, name)!r}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "GaitConfig":
        """Build from a mapping with optional sub-tables ``arch``, ``smoothing``, ``planner``."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"gait config must be a mapping (a TOML table), got {type(data).__name__}")
        reject_unknown_keys(data, (f.name for f in fields(cls)), "gait config")
        kwargs: dict[str, Any] = {}
        if "gait" in data:
            kwargs["gait"] = data["gait"]
        if "arch" in data:
            kwargs["arch"] = CycloidConfig.from_mapping(data["arch"])
        if "smoothing" in data:
            kwargs["smoothing"] = SmoothingConfig.from_mapping(data["smoothing"])
        if "planner" in data:
            kwargs["planner"] = PlannerConfig.from_mapping(data["planner"])
        return cls(**kwargs)


__all__ = ["GAIT_NAMES", "CycloidConfig", "GaitConfig", "PlannerConfig", "SmoothingConfig"]
