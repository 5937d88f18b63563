"""A sweep's results: one table of every case (CSV and JSON), the limits each line reaches, the plots.

The table (``results.csv``, ``results.json``) has a row per case, in sweep order: ``case``,
``status`` (ok, fell, failed), ``reason``, the swept parameters under their keys, then every
figure of the case's ``summary.json`` (docs/walking.md; ``per_leg`` flattened to
``leg<i>_<figure>``, the scenario's own name as ``scenario_name``), then ``wall_s`` and ``host``.
:data:`TIMING_COLUMNS` are wall-time figures of the machine that ran the case; every other
column is a property of the simulated robot, the same whichever executor ran it.

Limits (``limits.csv``): for each figure that has a limit (``force_max_n`` against each case's
``force_limit_n``, and any value the sweep file's ``[limits]`` gives) and each numeric swept
parameter, per line (each value of the other parameters): the largest value whose case ran
without a fall with the figure below the limit, the margin there, the values whose cases did
not (reached the limit, fell or failed), and where a straight-line fit of the figure reaches
the limit (``beyond`` the swept range: an extrapolation). The fit runs through every case that
ran without a fall with its figure below the case's own limit: a measurement, not a saturation.

Plots (``plots/<figure>_vs_<parameter>.png``): each chosen figure against each swept parameter,
one line per value of the others, the limit drawn, falls marked with a cross.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from naza.sweep.run import CaseRecord
from naza.sweep.spec import SweepSpec

TIMING_COLUMNS = ("rtf", "deadline_misses", "step_us_median", "wall_s", "host")
"""Columns measured in wall time on the machine that ran the case (not properties of the robot)."""

METRIC_LIMITS = {"force_max_n": "force_limit_n"}
"""Figures with a limit column: the limits table and the plots' limit lines."""

_LEAD = ("case", "status", "reason")


def table_rows(spec: SweepSpec, records: Sequence[CaseRecord]) -> list[dict[str, Any]]:
    """One flat row per case: lead columns, parameters, figures, timing (see the module docstring)."""
    rows = []
    for rec in records:
        row: dict[str, Any] = {"case": rec.id, "status": rec.status, "reason": rec.reason}
        for p in spec.parameters:
            row[p] = rec.params.get(p)
        for key, value in flatten_metrics(rec.metrics).items():
            row.setdefault(key, value)
        row["wall_s"] = round(rec.wall_s, 3)
        row["host"] = rec.host
        rows.append(row)
    return rows


def flatten_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """A summary's figures as flat columns (``per_leg`` -> ``leg<i>_<figure>``, tables -> ``<key>_<sub>``)."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        name = "scenario_name" if key == "scenario" else key
        if key == "per_leg" and isinstance(value, list):
            for entry in value:
                i = entry.get("leg")
                for k, v in entry.items():
                    if k != "leg":
                        out[f"leg{i}_{k}"] = v
        elif isinstance(value, dict):
            for k, v in value.items():
                out[f"{name}_{k}"] = v if not isinstance(v, (list, dict)) else json.dumps(v)
        elif isinstance(value, list):
            out[name] = json.dumps(value)
        else:
            out[name] = value
    return out


def columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Every column in first-seen order, timing columns last."""
    cols: list[str] = []
    for row in rows:
        for k in row:
            if k not in cols and k not in TIMING_COLUMNS:
                cols.append(k)
    return cols + [c for c in TIMING_COLUMNS if any(c in r for r in rows)]


def robot_columns(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows without :data:`TIMING_COLUMNS`: what two executors must agree on."""
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


def limit_sources(spec: SweepSpec, metric: str) -> list[tuple[str, Any]]:
    """The limits a figure is held against: ``(name, row -> limit or None)``.

    Its limit column (:data:`METRIC_LIMITS`), and each value of the sweep file's ``[limits]``.
    """
    out: list[tuple[str, Any]] = []
    if metric in METRIC_LIMITS:
        col = METRIC_LIMITS[metric]
        out.append((col, lambda r, col=col: r.get(col) if _num(r.get(col)) else None))
    for value in spec.extra_limits.get(metric, ()):
        out.append(("sweep file", lambda r, value=value: value))
    return out


def limits_rows(spec: SweepSpec, rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per line and limit, the largest swept value under the limit, the margin and the fit's crossing."""
    out = []
    metrics = list(dict.fromkeys([*METRIC_LIMITS, *spec.extra_limits]))
    for metric in metrics:
        if not any(_num(r.get(metric)) for r in rows):
            continue
        sources = limit_sources(spec, metric)
        own = sources[0][1] if sources and sources[0][0] != "sweep file" else (lambda r: math.inf)
        for limit_name, limit_of in sources:
            for x in spec.plot_x:
                if not all(_num(r.get(x)) for r in rows):
                    continue
                others = [p for p in spec.parameters if p != x]
                for group, members in _groups(rows, others):
                    members = sorted(members, key=lambda r: r[x])
                    under = [r for r in members if _under(r, metric, limit_of)]
                    at = under[-1] if under else None
                    # the fit: every case whose figure is a measurement, not a saturation at its own limit
                    fit = _crossing([r for r in members if _under(r, metric, own)], x, metric, limit_of)
                    limits = [limit_of(r) for r in members if limit_of(r) is not None]
                    limit = limit_of(at) if at else (limits[0] if limits else None)
                    row: dict[str, Any] = dict(group)
                    row.update({"parameter": x, "figure": metric, "limit": limit, "limit_from": limit_name,
                                "largest_under_limit": at[x] if at else None,
                                "not_under_at": [r[x] for r in members if r not in under],
                                "figure_there": at[metric] if at else None,
                                "margin": (limit - at[metric]) if at else None,
                                "margin_pct": (100.0 * (limit - at[metric]) / limit) if at else None,
                                "fit_crossing": fit,
                                "fit_crossing_where": ("" if fit is None else "within" if fit <= members[-1][x]
                                                       else "beyond")})
                    out.append(row)
    return out


def _under(r: dict[str, Any], metric: str, limit_of: Any) -> bool:
    """The case ran without a fall and its figure stayed below the limit (reaching it is saturating)."""
    lim = limit_of(r)
    return r["status"] == "ok" and _num(r.get(metric)) and lim is not None and r[metric] < lim


def _crossing(cases: list[dict[str, Any]], x: str, metric: str, limit_of: Any) -> float | None:
    """Where a least-squares line of ``metric`` over ``x`` through ``cases`` reaches the limit."""
    pts = [(float(r[x]), float(r[metric]), float(limit_of(r))) for r in cases if limit_of(r) is not None]
    if len({p[0] for p in pts}) < 2 or len({p[2] for p in pts}) != 1:
        return None
    n = len(pts)
    mx = sum(p[0] for p in pts) / n
    my = sum(p[1] for p in pts) / n
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    slope = sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx
    if slope <= 0:
        return None
    return mx + (pts[0][2] - my) / slope


def _groups(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> list[tuple[dict[str, Any], list[dict]]]:
    groups: dict[str, tuple[dict[str, Any], list[dict]]] = {}
    for r in rows:
        g = {k: r.get(k) for k in keys}
        groups.setdefault(json.dumps(g, sort_keys=True, default=str), (g, []))[1].append(r)
    return list(groups.values())


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


# Writing ---------------------------------------------------------------------------
def write_table(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """``rows`` as CSV (every column; empty cell for a missing or non-finite value)."""
    cols = columns(rows)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _cell(r.get(k)) for k in cols})
    return path


def _cell(v: Any) -> Any:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return v


def write_results(spec: SweepSpec, records: Sequence[CaseRecord], out_dir: Path, executor: str,
                  plots: bool = True) -> dict[str, Any]:
    """``results.csv``, ``results.json``, ``limits.csv`` and the plots; returns the JSON document."""
    from sim.summary import write_json

    rows = table_rows(spec, records)
    limits = limits_rows(spec, rows)
    write_table(rows, out_dir / "results.csv")
    if limits:
        write_table(limits, out_dir / "limits.csv")
    paths = plot_results(spec, rows, out_dir / "plots") if plots else []
    doc = {"sweep": spec.name, "description": spec.description, "source": spec.source,
           "executor": executor, "parameters": list(spec.parameters), "columns": columns(rows),
           "timing_columns": list(TIMING_COLUMNS),
           "counts": {s: sum(r["status"] == s for r in rows) for s in ("ok", "fell", "failed")},
           "cases": rows, "limits": limits, "plots": [str(p.relative_to(out_dir)) for p in paths]}
    write_json(doc, str(out_dir / "results.json"))
    return doc


def plot_results(spec: SweepSpec, rows: Sequence[dict[str, Any]], plot_dir: Path) -> list[Path]:
    """Each chosen figure against each swept parameter, one line per value of the others."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    plot_dir.mkdir(parents=True, exist_ok=True)
    for metric in spec.plot_metrics:
        if not any(_num(r.get(metric)) for r in rows):
            continue
        for x in spec.plot_x:
            numeric = all(_num(r.get(x)) for r in rows)
            cats = [] if numeric else list(dict.fromkeys(str(r.get(x)) for r in rows))

            def pos(v: Any, numeric: bool = numeric, cats: list[str] = cats) -> float:
                return float(v) if numeric else float(cats.index(str(v)))

            fig, ax = plt.subplots(figsize=(7.5, 4.8))
            others = [p for p in spec.parameters if p != x]
            sources = limit_sources(spec, metric)
            col_limit = sources[0][1] if sources and sources[0][0] != "sweep file" else None
            limits = {col_limit(r) for r in rows if col_limit and col_limit(r) is not None}
            for group, members in _groups(rows, others):
                members = sorted((r for r in members if _num(r.get(metric))), key=lambda r: pos(r[x]))
                if not members:
                    continue
                label = ", ".join(f"{k.rsplit('.', 1)[-1]} = {_fmt(v)}" for k, v in group.items()) or metric
                xs = [pos(r[x]) for r in members]
                line, = ax.plot(xs, [r[metric] for r in members], "o-", lw=1.5, ms=5, label=label)
                fell = [r for r in members if r["status"] == "fell"]
                if fell:
                    ax.plot([pos(r[x]) for r in fell], [r[metric] for r in fell], "x", color="k", ms=9, mew=2)
                if len(limits) > 1:
                    ax.plot(xs, [col_limit(r) for r in members], "--", color=line.get_color(), lw=1)
            if len(limits) == 1:
                value = limits.pop()
                ax.axhline(value, color="r", lw=1.2, ls="--", label=f"limit {_fmt(value)} ({sources[0][0]})")
            for name, limit_of in sources:
                if name == "sweep file":
                    value = limit_of({})
                    ax.axhline(value, color="0.4", lw=1.0, ls=":", label=f"limit {_fmt(value)} (sweep file)")
            if not numeric:
                ax.set_xticks(range(len(cats)), cats)
            ax.set_xlabel(with_unit(x))
            ax.set_ylabel(with_unit(metric))
            title = f"{spec.name}: {metric} against {x}"
            if any(r["status"] == "fell" for r in rows):
                title += " (x: fell)"
            ax.set_title(title)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
            fig.tight_layout()
            path = plot_dir / f"{metric}_vs_{re.sub(r'[^A-Za-z0-9_-]+', '_', x)}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
    return paths


_UNITS = {"_kg": "kg", "_n": "N", "_mps": "m/s", "_radps": "rad/s", "_deg": "deg", "_mm": "mm", "_m": "m",
          "_s": "s", "_rad": "rad", "_pct": "%", "_us": "us"}


def with_unit(key: str) -> str:
    """``robot.payload_kg`` -> ``robot.payload_kg (kg)`` (the unit from the name's suffix)."""
    last = key.rsplit(".", 1)[-1]
    for suffix, unit in _UNITS.items():
        if last.endswith(suffix):
            return f"{key} ({unit})"
    return key


def _fmt(v: Any) -> str:
    if isinstance(v, list):
        return ", ".join(_fmt(u) for u in v) or "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def format_summary(spec: SweepSpec, doc: dict[str, Any]) -> str:
    """Text tables: each case with its status and chosen figures, then the limits."""
    rows = doc["cases"]
    figs = [m for m in spec.plot_metrics if any(_num(r.get(m)) for r in rows)]
    figs += [METRIC_LIMITS[m] for m in figs if m in METRIC_LIMITS]
    cols = ["case", *spec.parameters, "status", *figs, "wall_s"]
    lines = [_text_table(cols, [[_fmt(r.get(c)) if r.get(c) is not None else "-" for c in cols] for r in rows])]
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"case {r['case']}: {r['status']}: {r['reason']}")
    if doc["limits"]:
        lcols = [k for k in doc["limits"][0] if k not in ("fit_crossing_where",)]
        body = []
        for r in doc["limits"]:
            cells = [_fmt(r.get(c)) if r.get(c) is not None else "-" for c in lcols]
            if r.get("fit_crossing_where") == "beyond":
                cells[lcols.index("fit_crossing")] += " (beyond)"
            body.append(cells)
        lines.append("")
        lines.append(_text_table(lcols, body))
    c = doc["counts"]
    lines.append(f"{len(rows)} cases: {c['ok']} ok, {c['fell']} fell, {c['failed']} failed")
    return "\n".join(lines)


def _text_table(cols: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    widths = [max(len(c), *(len(row[i]) for row in body)) if body else len(c) for i, c in enumerate(cols)]
    out = ["  ".join(c.rjust(w) for c, w in zip(cols, widths, strict=True))]
    out.append("  ".join("-" * w for w in widths))
    out += ["  ".join(v.rjust(w) for v, w in zip(row, widths, strict=True)) for row in body]
    return "\n".join(out)
