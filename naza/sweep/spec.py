"""Sweep files: a base scenario, the parameters to vary, and every case built and validated up front.

A sweep file (TOML) names a base scenario and the scenario keys to vary::

    name = "payload-capacity"
    scenario = "tripod"            # base scenario: a shipped name or a path (relative to this file)
    duration_s = 12.0              # simulated seconds per case (default: the scenario's own)

    [set]                          # the same for every case
    "record.plots" = true

    [grid]                         # every combination of these values
    "robot.payload_kg" = [0.0, 100.0, 200.0, 300.0, 400.0]
    scenario = [{ scenario = "tripod", duration_s = 12.0 }, { scenario = "wave", duration_s = 24.0 }]

    [[case]]                       # explicit cases, after the grid's
    scenario = "ripple"
    "robot.payload_kg" = 250.0

    [plot]
    metrics = ["force_max_n"]      # plotted against every swept parameter (default: force_max_n)

    [limits]                       # more limits to hold a figure against (drawn and tabled)
    force_max_n = [700.0]          # the paper's cylinders, beside each case's own thrust_limit_n

A key is a dotted path into the scenario file: ``robot.payload_kg``, ``robot.leg.thrust_limit_n``,
``gait.arch.height_m``, ``host.<key>``, ``world.terrain.kind``, ``duration_s``; a timeline entry is
``timeline.<index>.<key>`` (``timeline.0.vx_mps``). ``scenario`` is the base scenario itself. A grid
value may be a table of keys set together (the value of the axis's own key names it in the
table): each gait with its own duration, or ``gait.gait`` with ``timeline.0.gait`` and its speed.

Every case is built as a full scenario mapping and validated by the scenario loader
(:func:`sim.scenario.parse_scenario`) before anything runs; a refusal names the sweep file, the
case, its parameters, the key and the range. Each case is written out as the complete scenario
TOML that ``naza walk`` then runs (``cases/<id>/scenario.toml``), so any case can be run again by
hand.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

from legs.errors import ConfigError
from sim.scenario import SCENARIO_DIR, shipped_or_path

SWEEP_DIR = SCENARIO_DIR.parent / "sweeps"
"""Where the shipped sweeps live (``sim/sweeps/``, beside ``sim/scenarios/``)."""

BASE_KEY = "scenario"
"""The parameter that names the base scenario."""

_TOP_KEYS = ("name", "description", "scenario", "duration_s", "set", "grid", "case", "plot", "limits")
_PLOT_KEYS = ("metrics", "x")
DEFAULT_PLOT_METRICS = ("force_max_n",)


class SweepError(ConfigError):
    """A sweep file that cannot be used (the message names the file, the case and the key)."""


@dataclass(frozen=True)
class Case:
    """One case of a sweep: its parameters and the complete scenario it runs."""

    id: str
    """Directory name under ``cases/`` (``000``, ``001``, ...), in sweep order."""
    params: dict[str, Any]
    """The swept parameters' values (the grid's keys and the case table's), by key."""
    scenario_toml: str
    """The complete scenario file ``naza walk`` runs."""
    duration_s: float
    """Simulated seconds."""

    @property
    def label(self) -> str:
        """``key=value`` pairs of the parameters."""
        return " ".join(f"{k}={_short(v)}" for k, v in self.params.items())

    @property
    def digest(self) -> str:
        """Hash of the scenario text: a finished case is kept by ``--resume`` only if it matches."""
        return scenario_digest(self.scenario_toml)


def scenario_digest(text: str) -> str:
    """A short hash of a case's scenario text (recorded with its outcome)."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep."""

    name: str
    description: str
    source: str
    parameters: tuple[str, ...]
    """Swept keys, in the order of the grid then of the cases."""
    cases: tuple[Case, ...]
    plot_metrics: tuple[str, ...]
    plot_x: tuple[str, ...]
    """Parameters the metrics are plotted against (default: every swept parameter)."""
    extra_limits: dict[str, tuple[float, ...]] = field(default_factory=dict)
    """More limits per figure (``[limits]``), besides the cases' own limit columns."""

    @property
    def total_duration_s(self) -> float:
        """Simulated seconds over every case."""
        return sum(c.duration_s for c in self.cases)


def list_sweeps() -> list[str]:
    """Names of the shipped sweeps."""
    return sorted(p.stem for p in SWEEP_DIR.glob("*.toml"))


def sweep_path(name_or_path: str | Path) -> Path:
    """The file of a shipped sweep name, or the given path."""
    return shipped_or_path(name_or_path, SWEEP_DIR, "sweep", SweepError)


def load_sweep(name_or_path: str | Path, duration_s: float | None = None) -> SweepSpec:
    """Read a sweep file and build and validate every case (``duration_s`` overrides every case's)."""
    path = sweep_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from None
    return parse_sweep(data, str(path), base_dir=path.parent, duration_s=duration_s)


def parse_sweep(data: Mapping[str, Any], source: str = "<sweep>", base_dir: Path | None = None,
                duration_s: float | None = None) -> SweepSpec:
    """Validate a sweep mapping and build its cases (each a full scenario, validated by the loader)."""
    from sim.scenario import ScenarioError, parse_scenario

    base_dir = base_dir or Path.cwd()
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise SweepError(f"{source}: unknown keys {unknown}; known keys: {list(_TOP_KEYS)}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise SweepError(f"{source}: name must be a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError(f"{source}: description must be a string, got {description!r}")
    base = data.get(BASE_KEY)
    if not isinstance(base, str) or not base:
        raise SweepError(f"{source}: scenario (the base scenario: a shipped name or a path) is required, got "
                         f"{base!r}")
    common: dict[str, Any] = {}
    if "duration_s" in data:
        common["duration_s"] = data["duration_s"]
    fixed = data.get("set", {})
    if not isinstance(fixed, Mapping):
        raise SweepError(f"{source}: [set] must be a table of scenario keys, got {type(fixed).__name__}")
    if BASE_KEY in fixed:
        raise SweepError(f"{source}: [set] cannot hold scenario (the base scenario is the top-level key)")
    common.update(_flatten_keys(fixed))

    grid_axes = _grid(source, data.get("grid", {}))
    explicit = data.get("case", [])
    if not isinstance(explicit, list) or not all(isinstance(c, Mapping) for c in explicit):
        raise SweepError(f"{source}: case must be an array of tables ([[case]]), got {explicit!r}")
    if not grid_axes and not explicit:
        raise SweepError(f"{source}: nothing to sweep: give a [grid] or [[case]] tables")

    parameters: list[str] = [axis for axis, _ in grid_axes]
    combos: list[tuple[dict[str, Any], dict[str, Any]]] = []      # (params, keys to set)
    for choice in product(*(values for _, values in grid_axes)):
        params, keys = {}, {}
        for (axis, _), value in zip(grid_axes, choice, strict=True):
            if isinstance(value, Mapping):
                params[axis] = value[axis]
                keys.update(value)
            else:
                params[axis] = value
                keys[axis] = value
        combos.append((params, keys))
    for k, entry in enumerate(explicit):
        if not entry:
            raise SweepError(f"{source}: [[case]] entry {k} is empty")
        keys = _flatten_keys(entry)
        for key in keys:
            if key not in parameters:
                parameters.append(key)
        combos.append((dict(keys), keys))
    if not combos:
        raise SweepError(f"{source}: the grid has no case")

    plot = data.get("plot", {})
    if not isinstance(plot, Mapping):
        raise SweepError(f"{source}: [plot] must be a table, got {type(plot).__name__}")
    bad = sorted(set(plot) - set(_PLOT_KEYS))
    if bad:
        raise SweepError(f"{source}: unknown [plot] keys {bad}; known keys: {list(_PLOT_KEYS)}")
    metrics = _str_list(source, "plot.metrics", plot.get("metrics", list(DEFAULT_PLOT_METRICS)))
    plot_x = _str_list(source, "plot.x", plot.get("x", parameters))
    for x in plot_x:
        if x not in parameters:
            raise SweepError(f"{source}: plot.x {x!r} is not a swept parameter; swept: {parameters}")

    cases = []
    seen: dict[str, str] = {}
    for k, (params, keys) in enumerate(combos):
        case_id = f"{k:03d}"
        where = f"{source}: case {case_id} ({' '.join(f'{p}={_short(v)}' for p, v in params.items())})"
        values = {**common, **keys}
        base_name = values.pop(BASE_KEY, base)
        if not isinstance(base_name, str) or not base_name:
            raise SweepError(f"{where}: scenario must be a shipped scenario name or a path, got {base_name!r}")
        if duration_s is not None:
            values["duration_s"] = duration_s
        mapping = _base_mapping(where, base_name, base_dir)
        for key, value in values.items():
            _set_key(mapping, key, value, where)
        try:
            scenario = parse_scenario(mapping, f"{where}, scenario {base_name!r}")
        except ScenarioError as exc:
            raise SweepError(str(exc)) from None
        text = dump_toml(mapping)
        if text in seen:
            raise SweepError(f"{where}: runs the same scenario as case {seen[text]}")
        seen[text] = case_id
        cases.append(Case(id=case_id, params=params, scenario_toml=text, duration_s=scenario.duration_s))
    for m in metrics:
        if not re.fullmatch(r"[A-Za-z0-9_]+", m):
            raise SweepError(f"{source}: plot.metrics {m!r} is not a metric name (letters, digits, _)")
    return SweepSpec(name=name, description=description, source=source, parameters=tuple(parameters),
                     cases=tuple(cases), plot_metrics=tuple(metrics), plot_x=tuple(plot_x),
                     extra_limits=_limits(source, data.get("limits", {})))


def _limits(source: str, table: Any) -> dict[str, tuple[float, ...]]:
    if not isinstance(table, Mapping):
        raise SweepError(f"{source}: [limits] must be a table of figure = [limits], got {type(table).__name__}")
    out = {}
    for metric, values in table.items():
        values = values if isinstance(values, list) else [values]
        if not values or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                 for v in values):
            raise SweepError(f"{source}: limits.{metric} must be a finite number or an array of them, got "
                             f"{table[metric]!r}")
        out[metric] = tuple(float(v) for v in values)
    return out


def _grid(source: str, grid: Any) -> list[tuple[str, list[Any]]]:
    if not isinstance(grid, Mapping):
        raise SweepError(f"{source}: [grid] must be a table of key = [values], got {type(grid).__name__}")
    axes = []
    for axis, values in _flatten_keys(grid).items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"{source}: grid {axis!r} must be a non-empty array of values, got {values!r}")
        norm = [_flatten_keys(v) if isinstance(v, Mapping) else v for v in values]
        for v in norm:
            if isinstance(v, Mapping) and axis not in v:
                raise SweepError(f"{source}: grid {axis!r}: a table value sets several keys together and must "
                                 f"set {axis!r} itself, got {v!r}")
        names = [json.dumps(v[axis] if isinstance(v, Mapping) else v, sort_keys=True) for v in norm]
        if len(set(names)) != len(names):
            raise SweepError(f"{source}: grid {axis!r} repeats a value: {[json.loads(n) for n in names]}")
        axes.append((axis, norm))
    return axes


def _flatten_keys(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"robot": {"payload_kg": 1}}`` and ``{"robot.payload_kg": 1}`` alike -> ``{"robot.payload_kg": 1}``.

    TOML reads a bare dotted key (``robot.payload_kg = 1``) as nested tables; a quoted one
    (``"robot.payload_kg" = 1``) as one key. Both mean the same here. Arrays are values, kept
    whole (a grid's inline tables are flattened by the grid).
    """
    out: dict[str, Any] = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten_keys(value, f"{full}."))
        else:
            out[full] = value
    return out


def _base_mapping(where: str, name_or_path: str, base_dir: Path) -> dict[str, Any]:
    from sim.scenario import SCENARIO_DIR, ScenarioError, scenario_path

    shipped = SCENARIO_DIR / f"{name_or_path}.toml"
    if "/" in name_or_path or name_or_path.endswith(".toml") or not shipped.is_file():
        candidate = Path(name_or_path)
        if not candidate.is_absolute():
            candidate = base_dir / candidate
        name_or_path = str(candidate)
    try:
        path = scenario_path(name_or_path)
        return tomllib.loads(path.read_text())
    except ScenarioError as exc:
        raise SweepError(f"{where}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{where}: scenario {name_or_path}: not valid TOML: {exc}") from None


def _set_key(mapping: dict[str, Any], key: str, value: Any, where: str) -> None:
    """Set a dotted scenario key (``robot.leg.thrust_limit_n``, ``timeline.0.vx_mps``) in place.

    A key the scenario does not know is left to the scenario loader, which refuses it by name.
    """
    parts = key.split(".")
    if isinstance(value, Mapping):
        raise SweepError(f"{where}: key {key!r} must be a single value or an array, got a table {dict(value)!r}")
    node: Any = mapping
    for depth, part in enumerate(parts[:-1]):
        here = ".".join(parts[:depth + 1])
        if isinstance(node, list):
            node = _list_item(node, part, here, key, where)
            continue
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        elif not isinstance(nxt, (Mapping, list)):
            raise SweepError(f"{where}: key {key!r}: {here} is the value {nxt!r}, not a table")
        node = nxt
    last = parts[-1]
    if isinstance(node, list):
        raise SweepError(f"{where}: key {key!r}: {'.'.join(parts[:-1])} is an array; name a key of one of its "
                         f"entries ({'.'.join(parts[:-1])}.<index>.<key>)")
    node[last] = copy.deepcopy(value)


def _list_item(items: list[Any], part: str, here: str, key: str, where: str) -> Any:
    if not part.isdigit():
        raise SweepError(f"{where}: key {key!r}: {here.rsplit('.', 1)[0]} is an array of {len(items)} entries; "
                         f"index it by number (0..{len(items) - 1}), got {part!r}")
    index = int(part)
    if index >= len(items):
        raise SweepError(f"{where}: key {key!r}: index {index} is out of range; "
                         f"{here.rsplit('.', 1)[0]} has {len(items)} entries (0..{len(items) - 1})")
    if not isinstance(items[index], dict):
        raise SweepError(f"{where}: key {key!r}: entry {here} is not a table")
    return items[index]


def _str_list(source: str, what: str, value: Any) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise SweepError(f"{source}: {what} must be an array of names, got {value!r}")
    return list(value)


def _short(value: Any) -> str:
    if isinstance(value, float) and value.is_integer():
        return f"{value:g}"
    return str(value)


# TOML out ---------------------------------------------------------------------------
_BARE = re.compile(r"[A-Za-z0-9_-]+")


def dump_toml(data: Mapping[str, Any]) -> str:
    """A scenario mapping as TOML (tables as ``[a.b]``, top-level arrays of tables as ``[[x]]``).

    Checked: the text reads back (``tomllib``) to the same mapping, or :class:`SweepError`.
    """
    lines: list[str] = []
    _emit_table(data, [], lines)
    text = "\n".join(lines).lstrip("\n") + "\n"
    if tomllib.loads(text) != _plain(data):
        raise SweepError("internal: the case's scenario does not read back from its TOML")
    return text


def _plain(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def _emit_table(table: Mapping[str, Any], path: list[str], lines: list[str]) -> None:
    subtables, arrays = [], []
    for key, value in table.items():
        if isinstance(value, Mapping):
            subtables.append((key, value))
        elif isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value) and not path:
            arrays.append((key, value))
        else:
            lines.append(f"{_key(key)} = {_value(value)}")
    for key, value in subtables:
        lines.append("")
        lines.append(f"[{'.'.join(_key(p) for p in [*path, key])}]")
        _emit_table(value, [*path, key], lines)
    for key, value in arrays:
        for entry in value:
            lines.append("")
            lines.append(f"[[{_key(key)}]]")
            for k, v in entry.items():
                lines.append(f"{_key(k)} = {_value(v)}")


def _key(key: str) -> str:
    return key if _BARE.fullmatch(key) else json.dumps(key)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    raise SweepError(f"cannot write {value!r} ({type(value).__name__}) to TOML")
