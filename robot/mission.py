"""A scenario's timeline: what the operator commands the host to do, and when.

A :class:`Mission` is a list of :class:`MissionStep` sorted by time. Every tick the host
calls :meth:`Mission.due` and performs the steps whose time has come, in order, exactly once;
running the same mission on the same clock therefore gives the same commands, in one process
or spread over nodes.

Actions (``MissionStep.action``) and their arguments:

=============  ==========================================================================
``walk``       start walking (or change the twist while walking): ``gait`` (tripod, ripple,
               wave), ``vx_mps``, ``vy_mps``, ``yaw_rate_radps``
``twist``      change the walking twist: ``vx_mps``, ``vy_mps``, ``yaw_rate_radps``
``switch``     switch gait while walking: ``gait``
``stop``       finish the steps under way and stand (walking), or brake (wheels)
``wheel``      drive on the wheels, legs holding posture: ``vx_mps``, ``yaw_rate_radps``
``posture``    blend the body pose while standing or on wheels: ``dz_m``, ``roll_deg``,
               ``pitch_deg`` (relative to the standing pose), ``duration_s``
=============  ==========================================================================
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from legs.errors import ConfigError

ACTIONS: dict[str, tuple[str, ...]] = {
    "walk": ("gait", "vx_mps", "vy_mps", "yaw_rate_radps"),
    "twist": ("vx_mps", "vy_mps", "yaw_rate_radps"),
    "switch": ("gait",),
    "stop": (),
    "wheel": ("vx_mps", "yaw_rate_radps"),
    "posture": ("dz_m", "roll_deg", "pitch_deg", "duration_s"),
}
"""Every action and the arguments it accepts (all optional; numbers default to 0)."""

GAITS = ("tripod", "ripple", "wave")


@dataclass(frozen=True)
class MissionStep:
    """One timed command."""

    t_s: float
    action: str
    args: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.t_s, (int, float)) or isinstance(self.t_s, bool) or not math.isfinite(self.t_s) \
                or self.t_s < 0.0:
            raise ConfigError(f"timeline t_s must be a finite number >= 0, got {self.t_s!r}")
        if self.action not in ACTIONS:
            raise ConfigError(f"timeline action must be one of {sorted(ACTIONS)}, got {self.action!r}")
        allowed = ACTIONS[self.action]
        unknown = sorted(set(self.args) - set(allowed))
        if unknown:
            raise ConfigError(f"timeline action {self.action!r} at t = {self.t_s} s: unknown keys {unknown}; "
                              f"known keys: {list(allowed)}")
        for key, value in self.args.items():
            if key == "gait":
                if value not in GAITS:
                    raise ConfigError(f"timeline gait must be one of {list(GAITS)}, got {value!r}")
            elif not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ConfigError(f"timeline {self.action}.{key} must be a finite number, got {value!r}")
        if self.action == "posture" and float(self.args.get("duration_s", 1.0)) <= 0.0:
            raise ConfigError(f"timeline posture.duration_s must be > 0, got {self.args['duration_s']!r}")

    def number(self, key: str, default: float = 0.0) -> float:
        """A numeric argument (``default`` when absent)."""
        return float(self.args.get(key, default))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "MissionStep":
        """From a TOML table ``{t_s = ..., action = "...", <args>}``."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"a timeline entry must be a table, got {type(data).__name__}")
        for key in ("t_s", "action"):
            if key not in data:
                raise ConfigError(f"a timeline entry needs {key!r}; got keys {sorted(data)}")
        args = {k: v for k, v in data.items() if k not in ("t_s", "action")}
        return cls(t_s=data["t_s"], action=data["action"], args=args)


class Mission:
    """A sorted timeline consumed tick by tick."""

    def __init__(self, steps: Iterable[MissionStep] = ()) -> None:
        self.steps = tuple(sorted(steps, key=lambda s: s.t_s))
        self._next = 0

    def reset(self) -> None:
        """Start again from the first step."""
        self._next = 0

    def any_due(self, t_s: float) -> bool:
        """True if :meth:`due` would return a step at ``t_s``."""
        return self._next < len(self.steps) and self.steps[self._next].t_s <= t_s + 5e-7

    def due(self, t_s: float) -> list[MissionStep]:
        """Steps whose time is <= ``t_s`` and that have not been returned yet, in order."""
        out = []
        # half a microsecond of slack: a step at t = 1.5 s is due on the tick stamped 1.4999999999
        while self._next < len(self.steps) and self.steps[self._next].t_s <= t_s + 5e-7:
            out.append(self.steps[self._next])
            self._next += 1
        return out

    @property
    def end_s(self) -> float:
        """Time of the last step (0 for an empty mission)."""
        return self.steps[-1].t_s if self.steps else 0.0
