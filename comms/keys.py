"""The Zenoh key space of one robot: every topic, liveliness token and queryable, named once.

Everything lives under ``naza/<robot>/`` (the default robot is ``naza``)::

    naza/<robot>/body/state            body state            host -> monitors     100 Hz
    naza/<robot>/gait/phase            gait phase            host -> monitors     100 Hz
    naza/<robot>/leg/<i>/status        leg status            leg i -> monitors    100 Hz
    naza/<robot>/leg/<i>/sensors       leg sensors           plant -> leg i       2 kHz, lockstep
    naza/<robot>/leg/<i>/cmd           leg command           leg i -> plant       2 kHz, lockstep
    naza/<robot>/leg/<i>/ref           leg reference         host -> leg i        sample and hold
    naza/<robot>/node/<name>/health    node health           node -> monitors     on change
    naza/<robot>/node/<name>/info      node info (queryable) node -> whoever asks
    naza/<robot>/alive/<name>          liveliness token      one per node

:data:`TOPICS` holds the same table as data (``docs/comms.md`` is generated from it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

PREFIX: str = "naza"
"""First chunk of every key."""

DEFAULT_ROBOT: str = "naza"
"""Robot name used when none is given."""

MAX_NAME_LENGTH: int = 64
"""Longest robot or node name (characters)."""

_FORBIDDEN = {"/": "'/'", "*": "'*'", "$": "'$'", "?": "'?'", "#": "'#'"}


class KeyNameError(ValueError):
    """A robot name, node name or leg index cannot be used in a key."""


def validate_name(value: object, what: str = "name") -> str:
    """Check that ``value`` can be one chunk of a Zenoh key.

    Args:
        value: the candidate name.
        what: what the name is ("robot name", "node name"), quoted in the error.

    Returns:
        The name, unchanged.

    Raises:
        KeyNameError: not a string, empty, too long, or holding ``/``, ``*``, ``$``, ``?``,
            ``#`` or whitespace.
    """
    if not isinstance(value, str):
        raise KeyNameError(f"{what} must be a string, got {value!r}")
    if not value:
        raise KeyNameError(f"{what} must not be empty")
    if len(value) > MAX_NAME_LENGTH:
        raise KeyNameError(f"{what} {value!r} is longer than {MAX_NAME_LENGTH} characters")
    for ch in value:
        if ch in _FORBIDDEN:
            raise KeyNameError(
                f"{what} {value!r} contains {_FORBIDDEN[ch]}; names may not hold '/', '*', '$', '?', '#' or spaces"
            )
        if ch.isspace() or not ch.isprintable():
            raise KeyNameError(
                f"{what} {value!r} contains whitespace or a control character {ch!r}; "
                "names may not hold '/', '*', '$', '?', '#' or spaces"
            )
    return value


def validate_leg_index(value: object) -> int:
    """Check a leg index (an integer >= 0, not a bool).

    Raises:
        KeyNameError: otherwise, quoting the value.
    """
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise KeyNameError(f"leg index must be an integer >= 0, got {value!r}")
    return value


def group_chunk(legs: Sequence[int]) -> str:
    """The key chunk ``<a>-<b>`` of the consecutive legs a..b (one leg: ``<a>-<a>``).

    Raises:
        KeyNameError: no legs, or legs that are not consecutive and ascending.
    """
    idx = [validate_leg_index(i) for i in legs]
    if not idx or idx != list(range(idx[0], idx[0] + len(idx))):
        raise KeyNameError(f"a leg group is one run of consecutive legs in ascending order, got {list(legs)}")
    return f"{idx[0]}-{idx[-1]}"


def check_leg_groups(groups: Sequence[Sequence[int]], n_legs: int) -> list[list[int]]:
    """``groups`` as lists, checked: runs of consecutive legs that cover legs ``0..n_legs-1`` once, in order.

    Raises:
        ValueError: otherwise, quoting the groups.
    """
    out = [list(g) for g in groups]
    try:
        for g in out:
            group_chunk(g)
    except ValueError as exc:
        raise ValueError(f"leg groups {out}: {exc}") from None
    if [i for g in out for i in g] != list(range(n_legs)):
        raise ValueError(f"leg groups {out} must cover legs 0..{n_legs - 1} once each, in order")
    return out


def _is_group_chunk(chunk: str) -> bool:
    a, sep, b = chunk.partition("-")
    return bool(sep) and a.isdigit() and b.isdigit() and int(a) <= int(b)


@dataclass(frozen=True)
class Topic:
    """One row of the key-space table."""

    kind: str
    """Message kind of :mod:`comms.schema` (``"liveliness"`` for tokens)."""
    pattern: str
    """Key pattern with ``<robot>``, ``<i>`` (leg index) and ``<name>`` (node name) holes."""
    direction: str
    """Who publishes to whom."""
    rate: str
    """Nominal rate."""


TOPICS: tuple[Topic, ...] = (
    Topic("body_state", "naza/<robot>/body/state", "host -> monitors", "100 Hz (StatusPublisher rate)"),
    Topic("gait_phase", "naza/<robot>/gait/phase", "host -> monitors", "100 Hz (StatusPublisher rate)"),
    Topic("leg_status", "naza/<robot>/leg/<i>/status", "leg node i -> monitors", "100 Hz (simulated clock)"),
    Topic("leg_sensors", "naza/<robot>/leg/<i>/sensors", "plant -> leg node i", "every tick (2 kHz), lockstep"),
    Topic("leg_cmd", "naza/<robot>/leg/<i>/cmd", "leg node i -> plant", "every tick (2 kHz), lockstep"),
    Topic("leg_ref", "naza/<robot>/leg/<i>/ref", "host -> leg node i", "any rate, sample and hold"),
    Topic("leg_target", "naza/<robot>/leg/<i>/target", "host node -> leg node i", "every tick (2 kHz), lockstep"),
    Topic("group_sensors", "naza/<robot>/group/<a>-<b>/sensors", "plant -> the leg process of legs a..b",
          "every tick (2 kHz), lockstep"),
    Topic("group_cmd", "naza/<robot>/group/<a>-<b>/cmd", "the leg process of legs a..b -> plant",
          "every tick (2 kHz), lockstep"),
    Topic("legs_target", "naza/<robot>/legs/target", "host node -> every leg process", "every tick (2 kHz), lockstep"),
    Topic("plant_state", "naza/<robot>/plant/state", "plant -> host node", "every tick (2 kHz), lockstep"),
    Topic("host_cmd", "naza/<robot>/host/cmd", "host node -> plant", "every tick (2 kHz), lockstep"),
    Topic("node_health", "naza/<robot>/node/<name>/health", "every node -> monitors", "on change"),
    Topic("node_info", "naza/<robot>/node/<name>/info", "queryable of every node", "on query"),
    Topic("liveliness", "naza/<robot>/alive/<name>", "liveliness token of every node", "while the node lives"),
)
"""The key space as data, one row per key pattern."""


@dataclass(frozen=True)
class KeyInfo:
    """What a concrete key names (see :meth:`Keys.parse`)."""

    kind: str
    """Message kind (as in :data:`TOPICS`)."""
    leg: int | None = None
    """Leg index for ``leg/<i>/...`` keys."""
    node: str | None = None
    """Node name for ``node/<name>/...`` and ``alive/<name>`` keys; the legs ``<a>-<b>`` of ``group/...`` keys."""


_LEG_KINDS = {"status": "leg_status", "sensors": "leg_sensors", "cmd": "leg_cmd", "ref": "leg_ref",
              "target": "leg_target"}
_NODE_KINDS = {"health": "node_health", "info": "node_info"}


@dataclass(frozen=True)
class Keys:
    """Key builder for one robot.

    Args:
        robot: robot name, one key chunk (validated).
    """

    robot: str = DEFAULT_ROBOT
    """Robot name."""

    def __post_init__(self) -> None:
        validate_name(self.robot, "robot name")

    @property
    def root(self) -> str:
        """``naza/<robot>``."""
        return f"{PREFIX}/{self.robot}"

    @property
    def body_state(self) -> str:
        """Body state topic."""
        return f"{self.root}/body/state"

    @property
    def gait_phase(self) -> str:
        """Gait phase topic."""
        return f"{self.root}/gait/phase"

    def leg_status(self, leg: int) -> str:
        """Status topic of leg ``leg``."""
        return f"{self.root}/leg/{validate_leg_index(leg)}/status"

    def leg_sensors(self, leg: int) -> str:
        """Sensors topic of leg ``leg`` (plant -> leg node)."""
        return f"{self.root}/leg/{validate_leg_index(leg)}/sensors"

    def leg_cmd(self, leg: int) -> str:
        """Command topic of leg ``leg`` (leg node -> plant)."""
        return f"{self.root}/leg/{validate_leg_index(leg)}/cmd"

    def leg_ref(self, leg: int) -> str:
        """Reference topic of leg ``leg`` (host -> leg node)."""
        return f"{self.root}/leg/{validate_leg_index(leg)}/ref"

    def leg_target(self, leg: int) -> str:
        """Per-tick reference topic of leg ``leg`` (host node -> leg node, lockstep)."""
        return f"{self.root}/leg/{validate_leg_index(leg)}/target"

    def group_sensors(self, legs: Sequence[int]) -> str:
        """Readings of the consecutive legs ``legs`` in one message (plant -> their leg process, lockstep)."""
        return f"{self.root}/group/{group_chunk(legs)}/sensors"

    def group_cmd(self, legs: Sequence[int]) -> str:
        """Commands of the consecutive legs ``legs`` in one message (their leg process -> plant, lockstep)."""
        return f"{self.root}/group/{group_chunk(legs)}/cmd"

    @property
    def legs_target(self) -> str:
        """Every leg's per-tick reference in one message (host node -> the leg processes, lockstep)."""
        return f"{self.root}/legs/target"

    @property
    def plant_state(self) -> str:
        """Robot state per tick (plant -> host node, lockstep)."""
        return f"{self.root}/plant/state"

    @property
    def host_cmd(self) -> str:
        """Wheel commands per tick (host node -> plant, lockstep)."""
        return f"{self.root}/host/cmd"

    def node_health(self, name: str) -> str:
        """Health topic of node ``name``."""
        return f"{self.root}/node/{validate_name(name, 'node name')}/health"

    def node_info(self, name: str) -> str:
        """Info queryable of node ``name``."""
        return f"{self.root}/node/{validate_name(name, 'node name')}/info"

    def alive(self, name: str) -> str:
        """Liveliness token of node ``name``."""
        return f"{self.root}/alive/{validate_name(name, 'node name')}"

    # wildcards -------------------------------------------------------------------
    @property
    def any_leg_status(self) -> str:
        """Every leg's status: ``naza/<robot>/leg/*/status``."""
        return f"{self.root}/leg/*/status"

    @property
    def any_node_health(self) -> str:
        """Every node's health."""
        return f"{self.root}/node/*/health"

    @property
    def any_node_info(self) -> str:
        """Every node's info queryable."""
        return f"{self.root}/node/*/info"

    @property
    def any_alive(self) -> str:
        """Every node's liveliness token."""
        return f"{self.root}/alive/*"

    @property
    def everything(self) -> str:
        """Every key of this robot: ``naza/<robot>/**``."""
        return f"{self.root}/**"

    def parse(self, key: str) -> KeyInfo | None:
        """What a concrete key of this robot names, or None when it is not one of ours.

        Args:
            key: a concrete key (no wildcards), e.g. ``naza/naza/leg/3/status``.
        """
        prefix = self.root + "/"
        if not key.startswith(prefix):
            return None
        parts = key[len(prefix):].split("/")
        if parts == ["body", "state"]:
            return KeyInfo("body_state")
        if parts == ["gait", "phase"]:
            return KeyInfo("gait_phase")
        if parts == ["plant", "state"]:
            return KeyInfo("plant_state")
        if parts == ["host", "cmd"]:
            return KeyInfo("host_cmd")
        if parts == ["legs", "target"]:
            return KeyInfo("legs_target")
        if len(parts) == 3 and parts[0] == "group" and parts[2] in ("sensors", "cmd") and _is_group_chunk(parts[1]):
            return KeyInfo(f"group_{parts[2]}", node=parts[1])
        if len(parts) == 3 and parts[0] == "leg" and parts[2] in _LEG_KINDS and parts[1].isdigit():
            return KeyInfo(_LEG_KINDS[parts[2]], leg=int(parts[1]))
        if len(parts) == 3 and parts[0] == "node" and parts[2] in _NODE_KINDS:
            return KeyInfo(_NODE_KINDS[parts[2]], node=parts[1])
        if len(parts) == 2 and parts[0] == "alive":
            return KeyInfo("liveliness", node=parts[1])
        return None

    def node_of_alive(self, key: str) -> str | None:
        """Node name of a liveliness key ``naza/<robot>/alive/<name>`` (None for other keys)."""
        info = self.parse(key)
        return info.node if info is not None and info.kind == "liveliness" else None
