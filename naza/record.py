"""Run logs: the MCAP log of ``naza walk`` and ``naza leg-track``, and :func:`load_run`, the reader of a run directory.

Reading a run (what ``naza view`` replays)::

    from naza.record import load_run
    run = load_run("runs/tripod")        # RunDirError (a FileNotFoundError) names a missing file
    run.summary["complete"], run.summary["t_reached_s"], run.summary["reason"]
    run.t_s                              # (rows,) s, every record.csv_every-th tick
    run.trace["body_pose"]               # (rows, 6) world [x, y, z, roll, pitch, yaw] (m, rad)
    run.trace["body_ref"]                # (rows, 6) its reference
    run.trace["foot_act"], ["foot_ref"]  # (rows, n_legs, 6) platform poses in each leg's base frame
    run.trace["thrust_n"]                # (rows, n_legs, n_actuators) N
    run.trace["contact"]                 # (rows, n_legs) bool; "stance_w" (rows, n_legs), "mode" (rows,)
    run.scenario()                       # the sim.scenario.Scenario run (robot, terrain), overrides applied
    run.mcap_path                        # the MCAP log, or None when the run has none

The keys of ``run.trace`` are those of :func:`robot.trace.read_trace_csv`; a run directory needs
``walk.csv`` and ``summary.json``, and reads ``scenario.toml`` when it is there (else the shipped
scenario named in the summary).

The MCAP log (``walk.mcap``; one ``<case>.mcap`` per ``naza leg-track`` case) has one channel per
Zenoh key of ``docs/comms.md``, its messages exactly the payloads a Zenoh subscriber receives
(:func:`comms.schema.encode`, ``schema`` and ``v`` included), each channel's schema the JSON Schema
of its message (:func:`json_schema`, from :data:`comms.schema.MESSAGES`), timestamps in simulated
time (``log_time`` = ``publish_time`` = the message's ``t_s`` in ns). Walk channels, at every
``record.csv_every``-th tick (the rows of ``walk.csv``):

==============================  ====================  =============================================
topic                           schema                what
==============================  ====================  =============================================
``naza/body/state``             ``naza.body_state``   body pose, twist, mode
``naza/gait/phase``             ``naza.gait_phase``   gait, phase, swing legs
``naza/leg/<i>/status``         ``naza.leg_status``   lengths, rates, thrusts, tracking error, solver
``naza/host/cmd``               ``naza.host_cmd``     references: body, every foot, stance weights,
                                                      wheel commands, mode
``naza/leg/<i>/cmd``            ``naza.leg_cmd``      thrusts, solve time, status
``naza/tf``                     ``foxglove.FrameTransforms``  world -> body -> leg<i> -> foot<i> (and
                                                      foot<i>_ref), for 3D views
==============================  ====================  =============================================

Leg-track channels: ``naza/leg/0/status``, ``naza/leg/0/ref`` (``naza.leg_ref``: the reference),
``naza/leg/0/cmd`` and ``naza/tf`` (leg0 -> foot0, foot0_ref), every tick.

Dependencies: this module is wiring (``naza``): it reads the schemas of ``comms`` (no Zenoh
session) and the records of ``sim`` and ``robot``, so that ``sim`` needs nothing of ``comms``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from comms.keys import Keys
from comms.messages import host_cmd_message, leg_cmd_message, reference_message
from comms.schema import MESSAGES, MessageSpec, encode
from robot.trace import TraceFileError, read_trace_csv

WALK_MCAP = "walk.mcap"
"""File name of a walk's MCAP log in its run directory."""
RUN_FILES = ("walk.csv", "summary.json")
"""The files :func:`load_run` needs in a run directory."""
TF_SCHEMA = "foxglove.FrameTransforms"
"""Schema name of the transforms channel (Foxglove's well-known schema, read by its 3D panel)."""

VALIDATE_EVERY = 100
"""A channel's messages validated against their schema: the first and every this many after it."""

_JSON_TYPES = {"float": "number", "int": "integer", "str": "string", "bool": "boolean", "object": "object"}


class RunDirError(FileNotFoundError):
    """A run directory is missing, or misses a file :func:`load_run` needs (the message names it)."""


# ------------------------------------------------------------------------------------------
# schemas
def json_schema(spec: MessageSpec) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a message of :data:`comms.schema.MESSAGES`, as encoded on the wire.

    Every field (its type, length, bounds, choices, null when allowed, its unit and description),
    plus the envelope's ``schema`` (constant) and ``v`` (the version); nothing else is allowed.
    """
    props: dict[str, Any] = {
        "schema": {"const": spec.schema, "description": "message kind"},
        "v": {"const": spec.version, "description": "schema version"},
    }
    for f in spec.fields:
        if f.type.endswith("[]"):
            item: dict[str, Any] = {"type": _JSON_TYPES[f.type[:-2]]}
            prop: dict[str, Any] = {"type": "array", "items": item}
            if f.length is not None:
                prop["minItems"] = prop["maxItems"] = f.length
            else:
                prop["minItems"], prop["maxItems"] = f.min_length, f.max_length
        else:
            item = prop = {"type": _JSON_TYPES[f.type]}
            if f.type == "str":
                prop["minLength"], prop["maxLength"] = f.min_length, f.max_length
        if f.minimum is not None:
            item["minimum"] = f.minimum
        if f.maximum is not None:
            item["maximum"] = f.maximum
        if f.choices is not None:
            item["enum"] = list(f.choices)
        if f.nullable:
            prop = {"anyOf": [prop, {"type": "null"}]}
        prop["description"] = f"{f.description} ({f.unit})" if f.unit != "-" else f.description
        props[f.name] = prop
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": spec.schema,
            "description": spec.description, "type": "object", "properties": props,
            "required": list(props), "additionalProperties": False}


def _tf_schema() -> dict[str, Any]:
    vec = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
    quat = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
    stamp = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
    tf = {"type": "object", "properties": {"timestamp": stamp, "parent_frame_id": {"type": "string"},
                                           "child_frame_id": {"type": "string"}, "translation": vec,
                                           "rotation": quat}}
    return {"title": TF_SCHEMA, "description": "A list of transforms between coordinate frames (simulated time)",
            "type": "object", "properties": {"transforms": {"type": "array", "items": tf}}}


def _quaternions(rpy: np.ndarray) -> np.ndarray:
    """Quaternions ``(n, 4)`` [x, y, z, w] of ``(n, 3)`` [roll, pitch, yaw] (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", np.atleast_2d(rpy)).as_quat()


def _tf(stamp: dict[str, int], parent: str, child: str, xyz: Any, q: Any) -> dict[str, Any]:
    return {"timestamp": stamp, "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": float(xyz[0]), "y": float(xyz[1]), "z": float(xyz[2])},
            "rotation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}}


class McapLog:
    """An MCAP file of JSON channels, timestamped in simulated time; closing it writes its index.

    Args:
        path: the file (created, or truncated).
    """

    def __init__(self, path: str) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = path
        self._fh: IO[bytes] | None = open(path, "wb")
        # zstd chunks of 1 MiB (the writer holds one chunk: memory stays flat)
        self._w = Writer(self._fh, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="bit-naza naza.record")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._counts: dict[int, int] = {}
        self.messages = 0
        """Messages written."""

    def channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> int:
        """The id of ``topic``'s channel (registered, with its schema, on first use)."""
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(schema_name)
            if sid is None:
                sid = self._schemas[schema_name] = self._w.register_schema(
                    name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode())
            cid = self._channels[topic] = self._w.register_channel(topic=topic, message_encoding="json",
                                                                   schema_id=sid)
        return cid

    def message(self, topic: str, kind: str, t_s: float, fields: dict[str, Any]) -> None:
        """Write one message of :data:`comms.schema.MESSAGES` kind ``kind`` at simulated ``t_s``.

        The first message of a channel, and every :data:`VALIDATE_EVERY`-th after it, is validated
        by :func:`comms.schema.encode` (a mismatch raises :class:`comms.schema.MessageError`); the
        others, built by the same code, are serialised directly (validation is most of the cost).
        """
        spec = MESSAGES[kind]
        cid = self._channels.get(topic)
        if cid is None:
            cid = self.channel(topic, spec.schema, json_schema(spec))
        n = self._counts.get(cid, 0)
        self._counts[cid] = n + 1
        if n % VALIDATE_EVERY == 0:
            data = encode(kind, fields)
        else:
            wire = {"schema": spec.schema, "v": spec.version, **{f.name: _plain(fields[f.name]) for f in spec.fields}}
            data = json.dumps(wire, allow_nan=False, separators=(",", ":")).encode()
        self._add(cid, t_s, data)

    def transforms(self, topic: str, t_s: float, tfs: list[dict[str, Any]]) -> None:
        """Write one ``foxglove.FrameTransforms`` message at simulated ``t_s``."""
        cid = self._channels.get(topic)
        if cid is None:
            cid = self.channel(topic, TF_SCHEMA, _tf_schema())
        self._add(cid, t_s, json.dumps({"transforms": tfs}, separators=(",", ":")).encode())

    def _add(self, cid: int, t_s: float, data: bytes) -> None:
        ns = int(round(t_s * 1e9))
        self._w.add_message(channel_id=cid, log_time=ns, publish_time=ns, data=data, sequence=self.messages)
        self.messages += 1

    def close(self) -> None:
        """Write the summary and index, close the file (again: nothing)."""
        if self._fh is not None:
            self._w.finish()
            self._fh.close()
            self._fh = None


def _plain(value: Any) -> Any:
    """Numpy arrays and scalars as Python lists and numbers (JSON-ready)."""
    tolist = getattr(value, "tolist", None)
    if tolist is not None:
        return tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _stamp(t_s: float) -> dict[str, int]:
    ns = int(round(t_s * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


# ------------------------------------------------------------------------------------------
# naza walk
class WalkMcap:
    """The MCAP log of a walk, a tick sink of :func:`sim.walk.run_walk` (module docstring: the channels).

    Writes at every ``every``-th tick (the rows of ``walk.csv``) the messages the Zenoh status
    would carry, built by the same functions (:func:`naza.embedded.status_messages`,
    :func:`comms.messages.host_cmd_message`, :func:`comms.messages.leg_cmd_message`).

    Args:
        path: the MCAP file.
        robot: the robot model (legs, hips).
        every: ticks between two records.
        robot_name: the robot's name in the key space (topics).
    """

    def __init__(self, path: str, robot: Any, every: int = 10, robot_name: str = "naza") -> None:
        self.log = McapLog(path)
        self.robot = robot
        self.every = every
        self.keys = Keys(robot_name)
        n = robot.n_legs
        self._misses = np.zeros(n, dtype=int)
        self._fails = np.zeros(n, dtype=int)
        self._legs = [f"leg{i}" for i in range(n)]
        self._hip_q = np.array([_quaternion_of_matrix(robot.hip_rotation(i)) for i in range(n)])
        self._hips = robot.hips_m()
        self._topics = {"leg_status": [self.keys.leg_status(i) for i in range(n)],
                        "leg_cmd": [self.keys.leg_cmd(i) for i in range(n)]}
        self.records = 0
        """Ticks recorded."""

    def on_tick(self, run: Any) -> None:
        """Count misses and fallbacks every tick; write the messages of every ``every``-th tick."""
        from naza.embedded import status_messages

        rec = run.last
        if rec is None:
            return
        self._misses += rec.out.solve_us > run.sample_time_s * 1e6
        self._fails += ~rec.out.ok
        if rec.tick % self.every or rec.after is None or rec.out.host is None or rec.out.commands is None:
            return
        t, log, keys = rec.t_s, self.log, self.keys
        body, gait, legs = status_messages(run, self._misses, self._fails)
        log.message(keys.body_state, "body_state", t, body)
        log.message(keys.gait_phase, "gait_phase", t, gait)
        for i, msg in enumerate(legs):
            log.message(self._topics["leg_status"][i], "leg_status", t, msg)
        log.message(keys.host_cmd, "host_cmd", t, host_cmd_message(rec.tick, t, rec.out.host))
        for i, cmd in enumerate(rec.out.commands):
            log.message(self._topics["leg_cmd"][i], "leg_cmd", t, leg_cmd_message(rec.tick, t, cmd))
        log.transforms(f"{keys.root}/tf", t, self._walk_tfs(t, rec))
        self.records += 1

    def _walk_tfs(self, t_s: float, rec: Any) -> list[dict[str, Any]]:
        body = rec.after.body_pose
        act = np.array([s.true_pose for s in rec.sensors])
        ref = np.array([r.pose for r in rec.out.host.targets])
        q = _quaternions(np.vstack([body[3:6], act[:, 3:6], ref[:, 3:6]]))
        n = len(self._legs)
        st = _stamp(t_s)
        out = [_tf(st, "world", "body", body[:3], q[0])]
        for i, leg in enumerate(self._legs):
            out.append(_tf(st, "body", leg, self._hips[i], self._hip_q[i]))
            out.append(_tf(st, leg, f"foot{i}", act[i, :3], q[1 + i]))
            out.append(_tf(st, leg, f"foot{i}_ref", ref[i, :3], q[1 + n + i]))
        return out

    def close(self) -> None:
        """Finish the file."""
        self.log.close()


def _quaternion_of_matrix(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(r, dtype=float)).as_quat()


def write_trace_mcap(a: dict[str, np.ndarray], path: str, robot: Any, every: int = 10,
                     robot_name: str = "naza") -> str:
    """The MCAP log of a whole trace (``naza walk --distributed``: the plant node's record), every ``every``-th tick.

    A plant's trace holds the body, the host's references and the legs' commands but not the
    encoder readings or the gait phase, so its log has ``body/state``, ``leg/<i>/cmd`` (a command
    that never came, NaN step time, has none that tick) and ``tf`` only.
    """
    keys = Keys(robot_name)
    status = a.get("status")
    log = McapLog(path)
    n_legs = robot.n_legs
    hips, hip_q = robot.hips_m(), np.array([_quaternion_of_matrix(robot.hip_rotation(i)) for i in range(n_legs)])
    try:
        for k in range(0, len(a["t_s"]), every):
            t = float(a["t_s"][k])
            log.message(keys.body_state, "body_state", t, {"t_s": t, "pose": a["body_pose"][k],
                                                            "twist": a["body_twist"][k], "mode": str(a["mode"][k])})
            for i in range(n_legs):
                step = float(a["step_us"][k, i])
                if not math.isfinite(step):
                    continue
                log.message(keys.leg_cmd(i), "leg_cmd", t, {"t_s": t, "tick": k, "thrust_n": a["thrust_n"][k, i],
                                                             "solve_us": max(0.0, step), "ok": bool(a["ok"][k, i]),
                                                             "status": "" if status is None else
                                                             str(status[k][i])[:128]})
            q = _quaternions(np.vstack([a["body_pose"][k, 3:6], a["foot_act"][k, :, 3:6], a["foot_ref"][k, :, 3:6]]))
            st = _stamp(t)
            tfs = [_tf(st, "world", "body", a["body_pose"][k, :3], q[0])]
            for i in range(n_legs):
                tfs += [_tf(st, "body", f"leg{i}", hips[i], hip_q[i]),
                        _tf(st, f"leg{i}", f"foot{i}", a["foot_act"][k, i, :3], q[1 + i]),
                        _tf(st, f"leg{i}", f"foot{i}_ref", a["foot_ref"][k, i, :3], q[1 + n_legs + i])]
            log.transforms(f"{keys.root}/tf", t, tfs)
    finally:
        log.close()
    return path


# ------------------------------------------------------------------------------------------
# naza leg-track
def write_track_mcap(res: Any, path: str) -> str:
    """The MCAP log of one ``naza leg-track`` case (a :class:`sim.leg_track.TrackResult`), every tick.

    Channels ``naza/leg/0/status`` (measured lengths and rates, thrusts, tracking error of the
    position, solve time, status, fallbacks so far), ``naza/leg/0/ref`` (the case's reference),
    ``naza/leg/0/cmd`` (thrusts) and ``naza/tf`` (leg0 -> foot0 and foot0_ref).
    """
    from legs.config import LegConfig
    from sim.leg_track import reference_at

    keys = Keys("naza")
    neutral = LegConfig().neutral_pose()
    log = McapLog(path)
    try:
        q_act = _quaternions(res.act_pose[:, 3:6])
        q_ref = _quaternions(res.ref_pose[:, 3:6])
        dt_us = res.case.sample_time_s * 1e6
        misses = fails = 0
        for k, t in enumerate(res.t_s):
            t = float(t)
            status = str(res.status[k])[:128]
            ok = ":" not in status
            misses += int(res.step_us[k] > dt_us)
            fails += int(not ok)
            err = float(np.linalg.norm(res.act_pose[k, :3] - res.ref_pose[k, :3]))
            log.message(keys.leg_status(0), "leg_status", t, {
                "t_s": t, "leg": 0, "lengths_m": res.lengths_m[k], "rates_mps": res.rates_mps[k],
                "thrust_n": res.thrust_n[k], "tracking_error_m": err if math.isfinite(err) else None,
                "solve_us": max(0.0, float(res.step_us[k])), "mpc_status": status, "deadline_misses": misses,
                "qp_failures": fails})
            log.message(keys.leg_ref(0), "leg_ref", t, reference_message(t, reference_at(res.case, neutral, t)))
            log.message(keys.leg_cmd(0), "leg_cmd", t, {"t_s": t, "tick": k, "thrust_n": res.thrust_n[k],
                                                         "solve_us": max(0.0, float(res.step_us[k])), "ok": ok,
                                                         "status": status})
            st = _stamp(t)
            log.transforms(f"{keys.root}/tf", t, [_tf(st, "leg0", "foot0", res.act_pose[k, :3], q_act[k]),
                                                  _tf(st, "leg0", "foot0_ref", res.ref_pose[k, :3], q_ref[k])])
    finally:
        log.close()
    return path


# ------------------------------------------------------------------------------------------
# reading a run
@dataclass(frozen=True)
class RunRecord:
    """A recorded walk, as :func:`load_run` reads it (the module docstring shows its use)."""

    run_dir: str
    """The run directory."""
    summary: dict[str, Any]
    """``summary.json``: the figures, ``complete``, ``reason``, ``t_reached_s``, ``duration_planned_s``."""
    trace: dict[str, np.ndarray]
    """The rows of ``walk.csv`` (:func:`robot.trace.read_trace_csv`)."""
    scenario_path: str | None
    """``scenario.toml`` of the run directory, or None (then the shipped scenario of the summary's name)."""
    mcap_path: str | None
    """``walk.mcap``, or None."""

    @property
    def t_s(self) -> np.ndarray:
        """Times of the rows ``(rows,)`` (s)."""
        return self.trace["t_s"]

    @property
    def complete(self) -> bool:
        """The run reached its end (or stopped itself on a fall)."""
        return bool(self.summary.get("complete", True))

    def scenario(self) -> Any:
        """The :class:`sim.scenario.Scenario` run, with the run's duration and payload.

        Raises:
            sim.scenario.ScenarioError: no ``scenario.toml`` and the summary's scenario is not shipped.
        """
        from sim.scenario import load_scenario

        sc = load_scenario(self.scenario_path or str(self.summary.get("scenario", "")))
        duration = self.summary.get("duration_planned_s")
        payload = self.summary.get("payload_kg")
        return sc.with_overrides(float(duration) if duration else None,
                                 float(payload) if payload is not None else None)


def load_run(run_dir: str) -> RunRecord:
    """Read a walk's run directory (``naza walk --out DIR``): its summary, its CSV rows, where its files are.

    Raises:
        RunDirError: ``run_dir`` is not a directory, or misses ``walk.csv`` or ``summary.json``
            (the message names the file), or one of them cannot be read as what it should be (a
            column missing from ``walk.csv`` is named).
    """
    if not os.path.isdir(run_dir):
        raise RunDirError(f"{run_dir}: no such run directory")
    missing = [f for f in RUN_FILES if not os.path.isfile(os.path.join(run_dir, f))]
    if missing:
        raise RunDirError(f"{run_dir}: missing {' and '.join(missing)} (a run directory of `naza walk --out DIR` "
                          f"holds {', '.join(RUN_FILES)}, {WALK_MCAP} and the plots)")
    path = os.path.join(run_dir, "summary.json")
    try:
        with open(path) as fh:
            summary = json.load(fh)
    except (OSError, ValueError) as exc:
        raise RunDirError(f"{path}: not readable as JSON: {exc}") from None
    if not isinstance(summary, dict):
        raise RunDirError(f"{path}: expected a JSON object, got {type(summary).__name__}")
    csv_path = os.path.join(run_dir, "walk.csv")
    try:
        trace = read_trace_csv(csv_path)
    except TraceFileError as exc:
        raise RunDirError(str(exc)) from None
    except KeyError as exc:              # a column the header's others imply (leg<i>_act_z_m, ...)
        raise RunDirError(f"{csv_path}: missing column {exc.args[0]}") from None
    except ValueError as exc:            # a cell that is not a number
        raise RunDirError(f"{csv_path}: a cell that is not a number ({exc})") from None
    scenario = os.path.join(run_dir, "scenario.toml")
    mcap = os.path.join(run_dir, WALK_MCAP)
    return RunRecord(run_dir, summary, trace, scenario if os.path.isfile(scenario) else None,
                     mcap if os.path.isfile(mcap) else None)


def read_mcap(path: str) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Every message of an MCAP log by topic: ``{topic: [(log_time_ns, decoded JSON), ...]}`` (tests, tools).

    Raises:
        RunDirError: no such file.
    """
    from mcap.reader import make_reader

    if not os.path.isfile(path):
        raise RunDirError(f"{path}: no such file")
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    with open(path, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages():
            out.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    return out
