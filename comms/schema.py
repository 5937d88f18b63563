"""Every message on the wire, documented as data (field, type, unit), with strict JSON codecs.

A payload is one JSON object: ``{"schema": "naza.<kind>", "v": <version>, <fields>...}``.
:func:`encode` validates before sending, :func:`decode` validates what arrives and raises a
:class:`MessageError` that names the field and the problem (malformed JSON, oversized payload,
wrong schema name or version, missing or extra field, wrong type, wrong array length, NaN or
infinity, out of range, not one of the allowed values). :class:`RejectCounter` counts the
rejections per (key, problem) and logs the first of each, so that a subscriber never raises.

Arrays follow ``docs/conventions.md``: poses and twists ``(6,)`` [x, y, z, roll, pitch, yaw],
per-actuator arrays ``(N_ACTUATORS,)`` (actuator i at index i), per-leg arrays ``(n_legs,)``.
``docs/comms.md`` carries one table per message, generated from :data:`MESSAGES`
(``python -m comms.docs`` rewrites it).
"""

from __future__ import annotations

import json
import logging
import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from legs.config import N_ACTUATORS

POSE_SIZE: int = 6
"""Entries of a pose ``[x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad]`` and of a twist."""

MAX_PAYLOAD_BYTES: int = 64 * 1024
"""Largest payload :func:`decode` accepts by default (bytes)."""

MAX_LEGS: int = 64
"""Upper bound of per-leg arrays (the robot has six; the bound only refuses absurd payloads)."""

SCHEMA_PREFIX: str = "naza."
"""The ``schema`` field of a payload is this prefix plus the message kind."""

HEALTH_STATES: tuple[str, ...] = ("starting", "ok", "degraded", "stopping", "error")
"""Allowed ``state`` values of a node health message."""

_POSE_UNITS = "m, m, m, rad, rad, rad"
_TWIST_UNITS = "m/s, m/s, m/s, rad/s, rad/s, rad/s"

log = logging.getLogger(__name__)


class MessageError(ValueError):
    """A message does not match its schema.

    Attributes:
        kind: message kind ("leg_cmd", ...).
        field: offending field ("" for the whole payload).
        problem: short problem code: ``size``, ``json``, ``schema``, ``version``, ``missing``,
            ``extra``, ``type``, ``length``, ``nonfinite``, ``range``, ``choice``, ``kind``.
        detail: what is wrong, without the kind and field.
    """

    def __init__(self, kind: str, field: str, problem: str, detail: str) -> None:
        self.kind = kind
        self.field = field
        self.problem = problem
        self.detail = detail
        where = f"field {field!r}" if field else "payload"
        super().__init__(f"{kind} message: {where}: {detail} [{problem}]")


@dataclass(frozen=True)
class Field:
    """One field of a message.

    ``type`` is one of ``float`` (finite JSON number), ``int`` (JSON integer), ``str``,
    ``bool``, ``float[]``, ``int[]``, ``bool[]``, ``str[]`` (arrays; ``choices`` applies to each
    string of a ``str[]``) or ``object`` (a JSON object of
    finite values, for free-form parameters).
    """

    name: str
    """Key in the JSON object."""
    type: str
    """Value type (see the class docstring)."""
    unit: str
    """SI unit ("-" when dimensionless; a comma list for arrays of mixed units)."""
    description: str
    """One line for the docs."""
    length: int | None = None
    """Exact length of an array (None: between min_length and max_length)."""
    min_length: int = 0
    """Shortest array or string."""
    max_length: int = 256
    """Longest array or string."""
    minimum: float | None = None
    """Smallest allowed number (each array element)."""
    maximum: float | None = None
    """Largest allowed number (each array element)."""
    choices: tuple[str, ...] | None = None
    """Allowed strings."""
    nullable: bool = False
    """``null`` is allowed (meaning: unknown or not given)."""

    def type_text(self) -> str:
        """The type as the docs print it, e.g. ``float[6]`` or ``bool[1..64]``."""
        if self.type.endswith("[]"):
            size = str(self.length) if self.length is not None else f"{self.min_length}..{self.max_length}"
            text = f"{self.type[:-2]}[{size}]"
        else:
            text = self.type
        bounds = []
        if self.minimum is not None:
            bounds.append(f">= {self.minimum:g}")
        if self.maximum is not None:
            bounds.append(f"<= {self.maximum:g}")
        if bounds:
            text += " " + ", ".join(bounds)
        if self.choices:
            text += " (" + " \\| ".join(self.choices) + ")"
        if self.nullable:
            text += " or null"
        return text


@dataclass(frozen=True)
class MessageSpec:
    """The schema of one message kind."""

    kind: str
    """Short name ("leg_cmd"); the payload's ``schema`` is ``naza.<kind>``."""
    version: int
    """Schema version, the payload's ``v``."""
    description: str
    """What the message is, for the docs."""
    fields: tuple[Field, ...]
    """The fields, in wire order."""

    @property
    def schema(self) -> str:
        """Value of the payload's ``schema`` field."""
        return SCHEMA_PREFIX + self.kind


def _f(name: str, unit: str, description: str, **kw: Any) -> Field:
    return Field(name, "float", unit, description, **kw)


def _arr(name: str, unit: str, description: str, length: int, **kw: Any) -> Field:
    return Field(name, "float[]", unit, description, length=length, **kw)


_T_S = _f("t_s", "s", "time of the data on the sender's clock (simulated time in simulation)")
_TICK = Field("tick", "int", "-", "lockstep tick number, counted from 0 by the plant node", minimum=0)

MESSAGES: dict[str, MessageSpec] = {
    spec.kind: spec
    for spec in (
        MessageSpec("body_state", 1, "Pose and twist of the robot body in the world frame.", (
            _T_S,
            _arr("pose", _POSE_UNITS, "body pose [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad]", POSE_SIZE),
            _arr("twist", _TWIST_UNITS, "body twist [vx, vy, vz, wx, wy, wz] in the world frame", POSE_SIZE),
            Field("mode", "str", "-", "robot mode (e.g. idle, stand, walk, drive, stop)", min_length=1,
                  max_length=64),
        )),
        MessageSpec("gait_phase", 1, "Where the gait scheduler is in its cycle.", (
            _T_S,
            Field("gait", "str", "-", "gait name (e.g. tripod, wave)", min_length=1, max_length=64),
            _f("phase", "-", "phase of the gait cycle, 0 at its start, 1 at its end", minimum=0.0, maximum=1.0),
            Field("in_swing", "bool[]", "-", "per leg: true while the leg swings, index = leg index",
                  min_length=1, max_length=MAX_LEGS),
        )),
        MessageSpec("leg_status", 1, "State and health of one leg's controller.", (
            _T_S,
            Field("leg", "int", "-", "leg index", minimum=0, maximum=MAX_LEGS - 1),
            _arr("lengths_m", "m", "measured actuator lengths, actuator i at index i", N_ACTUATORS),
            _arr("rates_mps", "m/s", "measured actuator velocities", N_ACTUATORS),
            _arr("thrust_n", "N", "commanded actuator thrusts (positive extends)", N_ACTUATORS),
            _f("tracking_error_m", "m", "distance between the desired and the estimated foot position "
               "(null: unknown, e.g. when forward kinematics failed)", minimum=0.0, nullable=True),
            _f("solve_us", "us", "wall time of the last control step", minimum=0.0),
            Field("mpc_status", "str", "-", "velocity-loop status of the last step (solved, fallback:..., pi, "
                  "fk:...)", max_length=128),
            Field("deadline_misses", "int", "-", "deadline misses: leg control steps whose wall time (solve_us) "
                  "exceeded the control period (0.5 ms), counted since the controller started", minimum=0),
            Field("qp_failures", "int", "-", "control steps that needed a fallback (QP rejected or FK failed)",
                  minimum=0),
        )),
        MessageSpec("leg_cmd", 2, "Actuator thrusts a leg node computed for one lockstep tick.", (
            _f("t_s", "s", "plant time of the sensors the command answers"),
            _TICK,
            _arr("thrust_n", "N", "actuator thrusts, actuator i at index i (positive extends)", N_ACTUATORS),
            _f("solve_us", "us", "wall time of the control step that computed it", minimum=0.0),
            Field("ok", "bool", "-", "the step needed no fallback (QP solved, FK converged)"),
            Field("status", "str", "-", "velocity-loop status of the step (solved, fallback:..., pi, fk:...)",
                  max_length=128),
        )),
        MessageSpec("leg_sensors", 2, "Encoder reading of one leg that the plant sends every tick.", (
            _f("t_s", "s", "plant time of the reading"),
            _TICK,
            _arr("lengths_m", "m", "actuator lengths, actuator i at index i", N_ACTUATORS),
            _arr("rates_mps", "m/s", "actuator velocities", N_ACTUATORS),
            _arr("hold_thrust_n", "N", "thrust the plant holds on this leg when its command misses the "
                 "deadline (the last one applied); a leg node (re)starting its controller seeds it with this",
                 N_ACTUATORS),
        )),
        MessageSpec("leg_target", 1, "The host's reference of one leg for one lockstep tick (robot runs).", (
            _f("t_s", "s", "plant time of the tick the reference is for"),
            _TICK,
            _arr("pose", _POSE_UNITS, "desired platform pose [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad] "
                 "in the leg base frame N", POSE_SIZE),
            _arr("pose_rate", "m/s, m/s, m/s, rad/s, rad/s, rad/s", "time derivative of the pose "
                 "(Euler-angle rates)", POSE_SIZE),
            _arr("leg_velocity_mps", "m/s", "when given, drive the velocity loop directly with these actuator "
                 "velocities and skip the position loop", N_ACTUATORS, nullable=True),
            _arr("external_wrench_n", "N, N, N, N m, N m, N m", "measured wrench on the foot from outside the "
                 "leg (stance: the static ground reaction), [force; torque about the centroid] in the leg "
                 "frame (null: none)", POSE_SIZE, nullable=True),
        )),
        MessageSpec("plant_state", 2, "What the plant measures of the whole robot at one lockstep tick "
                    "(robot runs; plant -> host).", (
            _f("t_s", "s", "plant time of the tick"),
            _TICK,
            Field("contacts", "bool[]", "-", "per leg: the wheel touches the ground", min_length=1,
                  max_length=MAX_LEGS),
            _arr("body_pose", _POSE_UNITS, "body pose [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad] (world; "
                 "stands for the IMU attitude and odometry)", POSE_SIZE),
            _arr("body_twist", _TWIST_UNITS, "body twist [vx, vy, vz, wx, wy, wz] (world)", POSE_SIZE),
            Field("wheel_loads_n", "float[]", "N", "per leg: the wheel's ground normal force (its load cell)",
                  min_length=1, max_length=MAX_LEGS),
            Field("legs_answering", "bool[]", "-", "per leg: its command for the previous tick came in time "
                  "(all true at tick 0)", min_length=1, max_length=MAX_LEGS),
            Field("fault", "str", "-", "the plant's own safe-stop reason (repeated misses); empty when none",
                  max_length=1024),
        )),
        MessageSpec("host_cmd", 2, "The host's decisions for one lockstep tick (robot runs; host -> plant): the "
                    "wheel commands, and the references it sent the legs, for the plant's trace.", (
            _f("t_s", "s", "plant time of the tick the commands are for"),
            _TICK,
            Field("wheel_modes", "str[]", "-", "per wheel: locked or velocity", min_length=1, max_length=MAX_LEGS,
                  choices=("locked", "velocity")),
            Field("wheel_speeds_radps", "float[]", "rad/s", "per wheel: speed relative to its platform "
                  "(0 when locked)", min_length=1, max_length=MAX_LEGS),
            Field("mode", "str", "-", "robot mode (standing, walking, wheel, safe_stop)", min_length=1,
                  max_length=64),
            _arr("body_ref", _POSE_UNITS, "body pose reference of the tick (world)", POSE_SIZE),
            Field("foot_ref", "float[]", _POSE_UNITS, "every leg's platform pose reference (leg frame), leg after "
                  "leg: 6 numbers per leg", min_length=POSE_SIZE, max_length=POSE_SIZE * MAX_LEGS),
            Field("stance_w", "float[]", "-", "per leg: stance weight (1 carrying, 0 swinging)", min_length=1,
                  max_length=MAX_LEGS, minimum=0.0, maximum=1.0),
        )),
        MessageSpec("group_sensors", 1, "Encoder readings of a group of legs (the legs one leg process serves) that "
                    "the plant sends every tick in one message.", (
            _f("t_s", "s", "plant time of the readings"),
            _TICK,
            Field("legs", "int[]", "-", "the group's leg indices, ascending; the arrays below hold one leg after "
                  "the other in this order", min_length=1, max_length=MAX_LEGS, minimum=0, maximum=MAX_LEGS - 1),
            Field("lengths_m", "float[]", "m", "actuator lengths, 6 per leg", min_length=N_ACTUATORS,
                  max_length=N_ACTUATORS * MAX_LEGS),
            Field("rates_mps", "float[]", "m/s", "actuator velocities, 6 per leg", min_length=N_ACTUATORS,
                  max_length=N_ACTUATORS * MAX_LEGS),
            Field("hold_thrust_n", "float[]", "N", "per leg the thrust the plant holds when its command misses "
                  "(as in leg_sensors), 6 per leg", min_length=N_ACTUATORS, max_length=N_ACTUATORS * MAX_LEGS),
        )),
        MessageSpec("group_cmd", 1, "Actuator thrusts a leg process computed for its legs for one lockstep tick, "
                    "in one message.", (
            _f("t_s", "s", "plant time of the readings the commands answer"),
            _TICK,
            Field("legs", "int[]", "-", "the legs answered (of the group, ascending; a leg whose controller "
                  "raised is left out and the plant holds it)", min_length=0, max_length=MAX_LEGS, minimum=0,
                  maximum=MAX_LEGS - 1),
            Field("thrust_n", "float[]", "N", "actuator thrusts, 6 per leg answered (positive extends)",
                  min_length=0, max_length=N_ACTUATORS * MAX_LEGS),
            Field("solve_us", "float[]", "us", "per leg answered: wall time of its control step", min_length=0,
                  max_length=MAX_LEGS, minimum=0.0),
            Field("ok", "bool[]", "-", "per leg answered: the step needed no fallback", min_length=0,
                  max_length=MAX_LEGS),
            Field("status", "str[]", "-", "per leg answered: velocity-loop status of the step", min_length=0,
                  max_length=MAX_LEGS),
        )),
        MessageSpec("legs_target", 1, "The host's references of every leg for one lockstep tick, in one message "
                    "(robot runs whose plant groups the legs).", (
            _f("t_s", "s", "plant time of the tick the references are for"),
            _TICK,
            Field("pose", "float[]", _POSE_UNITS, "every leg's desired platform pose (leg base frame N), 6 per "
                  "leg, leg after leg", min_length=POSE_SIZE, max_length=POSE_SIZE * MAX_LEGS),
            Field("pose_rate", "float[]", "m/s, m/s, m/s, rad/s, rad/s, rad/s", "time derivative of every pose "
                  "(Euler-angle rates), 6 per leg", min_length=POSE_SIZE, max_length=POSE_SIZE * MAX_LEGS),
            Field("velocity_given", "bool[]", "-", "per leg: leg_velocity_mps holds its actuator velocities "
                  "(false: none, as a null leg_velocity_mps of leg_target)", min_length=1, max_length=MAX_LEGS),
            Field("leg_velocity_mps", "float[]", "m/s", "per leg 6 actuator velocities driving the velocity loop "
                  "directly (zeros where not given)", min_length=N_ACTUATORS, max_length=N_ACTUATORS * MAX_LEGS),
            Field("wrench_given", "bool[]", "-", "per leg: external_wrench_n holds its wrench (false: none)",
                  min_length=1, max_length=MAX_LEGS),
            Field("external_wrench_n", "float[]", "N, N, N, N m, N m, N m", "per leg the measured wrench on the "
                  "foot from outside the leg (as in leg_target; zeros where not given), 6 per leg",
                  min_length=POSE_SIZE, max_length=POSE_SIZE * MAX_LEGS),
        )),
        MessageSpec("leg_ref", 1, "Desired foot motion of one leg in its base frame N (held until the next).", (
            _f("t_s", "s", "time from which the reference applies"),
            _arr("pose", _POSE_UNITS, "desired platform pose [x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad]",
                 POSE_SIZE),
            _arr("pose_rate", "m/s, m/s, m/s, rad/s, rad/s, rad/s", "time derivative of the pose "
                 "(Euler-angle rates)", POSE_SIZE),
            _arr("leg_velocity_mps", "m/s", "when given, drive the velocity loop directly with these actuator "
                 "velocities and skip the position loop", N_ACTUATORS, nullable=True),
        )),
        MessageSpec("node_health", 1, "Health of one node, sent when it changes.", (
            _T_S,
            Field("node", "str", "-", "node name", min_length=1, max_length=64),
            Field("state", "str", "-", "node state", choices=HEALTH_STATES),
            Field("detail", "str", "-", "human-readable detail (empty when none)", max_length=1024),
        )),
        MessageSpec("node_info", 1, "Reply of a node's info queryable.", (
            Field("node", "str", "-", "node name", min_length=1, max_length=64),
            Field("version", "str", "-", "bit-naza package version", min_length=1, max_length=64),
            Field("parameters", "object", "-", "the node's parameters (JSON object, SI units in the names)"),
        )),
        MessageSpec("udp_envelope", 2, "One UDP monitor datagram wrapping one of the messages above; PlotJuggler's "
                    "UDP server (JSON) reads it as it is: `timestamp` on its time axis, the `plot` fields as series.", (
            Field("seq", "int", "-", "datagram sequence number, +1 per datagram of this sender", minimum=0),
            _f("timestamp", "s", "time of the wrapped message (its t_s: simulated time in simulation), for "
               "PlotJuggler's \"use field [timestamp]\""),
            _f("wall_time_s", "s", "sender's wall clock (Unix time) when sent"),
            Field("kind", "str", "-", "message kind of msg", choices=("body_state", "gait_phase", "leg_status",
                                                                          "node_health")),
            Field("msg", "object", "-", "the wrapped message, validated against its own schema"),
            Field("plot", "object", "-", "the wrapped message's numbers as flat fields named <source>/<field> "
                  "(body/x_m, gait/phase, leg2/thrust_0_n: comms.udp.plot_fields), booleans as 0 or 1"),
        )),
    )
}
"""Every message kind, by kind name."""


# ------------------------------------------------------------------------------------
# validation
def _spec(kind: str) -> MessageSpec:
    try:
        return MESSAGES[kind]
    except KeyError:
        raise MessageError(kind, "", "kind", f"unknown message kind {kind!r}; known: {sorted(MESSAGES)}") from None


def _number(kind: str, name: str, f: Field, value: Any, integer: bool) -> float | int:
    if integer:
        if type(value) is not int:
            raise MessageError(kind, name, "type", f"expected an integer, got {_show(value)}")
        out: float | int = value
    else:
        if type(value) is int:
            value = float(value)
        if type(value) is not float:
            raise MessageError(kind, name, "type", f"expected a number, got {_show(value)}")
        if not math.isfinite(value):
            raise MessageError(kind, name, "nonfinite", f"expected a finite number, got {value!r}")
        out = value
    if f.minimum is not None and out < f.minimum:
        raise MessageError(kind, name, "range", f"{out!r} is below the minimum {f.minimum:g}")
    if f.maximum is not None and out > f.maximum:
        raise MessageError(kind, name, "range", f"{out!r} is above the maximum {f.maximum:g}")
    return out


def _show(value: Any) -> str:
    text = repr(value)
    text = text if len(text) <= 60 else text[:57] + "..."
    return f"{type(value).__name__} {text}"


def _check_object(kind: str, name: str, value: Any, depth: int = 0) -> Any:
    if depth > 16:
        raise MessageError(kind, name, "type", "object nested deeper than 16 levels")
    if isinstance(value, float):
        if not math.isfinite(value):
            raise MessageError(kind, name, "nonfinite", f"holds a non-finite number {value!r}")
        return value
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, list):
        return [_check_object(kind, f"{name}[{k}]", v, depth + 1) for k, v in enumerate(value)]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise MessageError(kind, name, "type", f"object keys must be strings, got {_show(k)}")
            out[k] = _check_object(kind, f"{name}.{k}", v, depth + 1)
        return out
    raise MessageError(kind, name, "type", f"not a JSON value: {_show(value)}")


def _check_field(kind: str, f: Field, value: Any) -> Any:
    name = f.name
    if value is None:
        if f.nullable:
            return None
        raise MessageError(kind, name, "type", "must not be null")
    t = f.type
    if t == "float" or t == "int":
        return _number(kind, name, f, value, t == "int")
    if t == "str":
        if type(value) is not str:
            raise MessageError(kind, name, "type", f"expected a string, got {_show(value)}")
        if not f.min_length <= len(value) <= f.max_length:
            raise MessageError(kind, name, "length",
                               f"string length {len(value)} outside {f.min_length}..{f.max_length}")
        if f.choices is not None and value not in f.choices:
            raise MessageError(kind, name, "choice", f"{value!r} is not one of {list(f.choices)}")
        return value
    if t == "bool":
        if type(value) is not bool:
            raise MessageError(kind, name, "type", f"expected true or false, got {_show(value)}")
        return value
    if t == "object":
        if type(value) is not dict:
            raise MessageError(kind, name, "type", f"expected a JSON object, got {_show(value)}")
        return _check_object(kind, name, value)
    # arrays
    if type(value) is not list:
        raise MessageError(kind, name, "type", f"expected an array, got {_show(value)}")
    n = len(value)
    if f.length is not None and n != f.length:
        raise MessageError(kind, name, "length", f"expected {f.length} elements, got {n}")
    if not f.min_length <= n <= f.max_length:
        raise MessageError(kind, name, "length", f"expected {f.min_length}..{f.max_length} elements, got {n}")
    elem = t[:-2]
    if elem == "str":
        for k, v in enumerate(value):
            if type(v) is not str:
                raise MessageError(kind, f"{name}[{k}]", "type", f"expected a string, got {_show(v)}")
            if f.choices is not None and v not in f.choices:
                raise MessageError(kind, f"{name}[{k}]", "choice", f"{v!r} is not one of {list(f.choices)}")
        return value
    if elem == "bool":
        for k, v in enumerate(value):
            if type(v) is not bool:
                raise MessageError(kind, f"{name}[{k}]", "type", f"expected true or false, got {_show(v)}")
        return value
    integer = elem == "int"
    return [_number(kind, f"{name}[{k}]", f, v, integer) for k, v in enumerate(value)]


def _to_plain(value: Any) -> Any:
    """Convert numpy arrays and scalars (also nested) to Python lists and scalars."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return [_to_plain(v) for v in value]
    if isinstance(value, list):
        return [_to_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _to_plain(v) for k, v in value.items()}
    return value


def validate(kind: str, message: Mapping[str, Any]) -> dict[str, Any]:
    """Check a message's fields against its schema; return them normalised.

    Args:
        kind: message kind (a key of :data:`MESSAGES`).
        message: the fields; may hold numpy arrays and scalars, and may hold ``schema`` and
            ``v`` (then they must match).

    Returns:
        A new dict with the fields in wire order, arrays as lists, integers in float fields
        as floats (no ``schema``/``v``).

    Raises:
        MessageError: the first problem found.
    """
    spec = _spec(kind)
    if not isinstance(message, Mapping):
        raise MessageError(kind, "", "json", f"expected a JSON object, got {_show(message)}")
    if "schema" in message and message["schema"] != spec.schema:
        raise MessageError(kind, "schema", "schema", f"expected {spec.schema!r}, got {message['schema']!r}")
    if "v" in message and not (type(message["v"]) is int and message["v"] == spec.version):
        raise MessageError(kind, "v", "version", f"expected version {spec.version}, got {message['v']!r}")
    out: dict[str, Any] = {}
    for f in spec.fields:
        if f.name not in message:
            raise MessageError(kind, f.name, "missing", "missing")
        out[f.name] = _check_field(kind, f, _to_plain(message[f.name]))
    if len(message) > len(out) + ("schema" in message) + ("v" in message):
        known = {f.name for f in spec.fields} | {"schema", "v"}
        extra = sorted(str(k) for k in message if k not in known)
        raise MessageError(kind, extra[0], "extra", f"unexpected field(s) {extra}")
    if kind == "udp_envelope":
        out["msg"] = _validate_inner(out["kind"], out["msg"])
    return out


def _validate_inner(kind: str, msg: dict[str, Any]) -> dict[str, Any]:
    try:
        return validate(kind, msg)
    except MessageError as exc:
        raise MessageError("udp_envelope", f"msg.{exc.field}" if exc.field else "msg", exc.problem,
                           f"{exc.detail} (wrapped {kind})") from None


def encode(kind: str, message: Mapping[str, Any]) -> bytes:
    """Validate and serialise a message.

    Args:
        kind: message kind.
        message: the fields (numpy arrays accepted), see :func:`validate`.

    Returns:
        Compact UTF-8 JSON: ``{"schema": "naza.<kind>", "v": ..., <fields>}``.

    Raises:
        MessageError: the message does not match its schema.
    """
    spec = _spec(kind)
    body = validate(kind, message)
    wire = {"schema": spec.schema, "v": spec.version, **body}
    return json.dumps(wire, allow_nan=False, separators=(",", ":")).encode()


def _no_constants(name: str) -> Any:
    raise ValueError(f"non-standard JSON constant {name}")


def decode(kind: str, payload: bytes | bytearray | memoryview, max_bytes: int = MAX_PAYLOAD_BYTES) -> dict[str, Any]:
    """Parse and validate a payload.

    Args:
        kind: the message kind expected on this key.
        payload: received bytes.
        max_bytes: largest accepted payload (bytes).

    Returns:
        The fields (no ``schema``/``v``), arrays as lists of Python numbers.

    Raises:
        MessageError: oversized, not UTF-8 JSON, not an object, wrong schema or version, or a
            field that does not match (see :func:`validate`).
    """
    spec = _spec(kind)
    size = len(payload)
    if size > max_bytes:
        raise MessageError(kind, "", "size", f"{size} bytes exceed the limit of {max_bytes} bytes")
    try:
        obj = json.loads(bytes(payload).decode("utf-8"), parse_constant=_no_constants)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        text = str(exc)
        problem = "nonfinite" if "constant" in text else "json"
        raise MessageError(kind, "", problem, f"malformed JSON: {text[:120]}") from None
    if type(obj) is not dict:
        raise MessageError(kind, "", "json", f"expected a JSON object, got {type(obj).__name__}")
    if "schema" not in obj:
        raise MessageError(kind, "schema", "schema", f"missing (expected {spec.schema!r})")
    if "v" not in obj:
        raise MessageError(kind, "v", "version", f"missing (expected {spec.version})")
    return validate(kind, obj)


# ------------------------------------------------------------------------------------
class RejectCounter:
    """Counts rejected payloads per (key, problem) and logs the first of each pair.

    Thread-safe: Zenoh callbacks run on their own threads. Waiters can block until a count is
    reached (tests wait on events, not on sleeps).

    Args:
        logger: where to log (default: this module's logger).
    """

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self._log = logger or log
        self._counts: dict[tuple[str, str], int] = {}
        self._cond = threading.Condition()
        self._total = 0

    def record(self, key: str, problem: str, detail: str) -> None:
        """Count one rejection; log it at WARNING when it is the first of its (key, problem)."""
        with self._cond:
            n = self._counts.get((key, problem), 0) + 1
            self._counts[(key, problem)] = n
            self._total += 1
            self._cond.notify_all()
        if n == 1:
            self._log.warning("rejected a payload on %s (%s): %s; further ones are counted, not logged",
                              key, problem, detail)

    def reject(self, key: str, error: MessageError) -> None:
        """Count a :class:`MessageError` raised by :func:`decode` on ``key``."""
        self.record(key, error.problem, str(error))

    @property
    def total(self) -> int:
        """All rejections so far."""
        with self._cond:
            return self._total

    def counts(self) -> dict[tuple[str, str], int]:
        """A copy of the counts, by (key, problem)."""
        with self._cond:
            return dict(self._counts)

    def by_problem(self) -> dict[str, int]:
        """Counts summed over keys, by problem."""
        out: dict[str, int] = {}
        for (_, problem), n in self.counts().items():
            out[problem] = out.get(problem, 0) + n
        return out

    def wait_for_total(self, total: int, timeout_s: float) -> bool:
        """Block until at least ``total`` rejections were counted; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: self._total >= total, timeout_s)
