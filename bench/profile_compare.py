"""The fidelity guard of the physics profiles: the default scenario in a candidate and the reference, side by side.

    python bench/profile_compare.py [--candidate lumped] [--duration S] [--out runs/profiles] [--jobs 1]
                                    [--reuse] [--empty-start]

Also called by ``python bench/robot_rtf.py --compare-profiles`` (candidate ``fast``). Each profile's run is a capture of
bench/walk_trace.py (``capture tripod --physics NAME``: the whole trace and the walking
metrics), run as its own process (two at once with ``--jobs 2``), or reused from an earlier run
with ``--reuse``. The comparison prints every walking metric of both with its difference and
the guard's verdict, the walking targets, the swing loop's period-2 oscillation
(:func:`sim.physics_check.swing_oscillation`), the largest foot-trajectory and body-pose
difference over the run, and walk_trace's per-field table.

``--empty-start`` adds the light-robot case the ``fast`` profile failed: the tripod with no
payload, its walk starting at 0.1 s, 0.3 s in all (the sweep tests' grid), in the candidate and
the reference in process, with the QP fallbacks and the thrust peak of each.

The guard (the candidate profile against the reference): every walking target held, no QP
fallback added, closure error <= 1 um, and every metric within 5 % of the reference, or, for
figures too small for a relative test, within an absolute floor: 0.01 mm for sub-millimetre
lengths (1e-5 m), and for angles the tilt that moves a point 1 m away by 0.01 mm
(1e-5 rad = 5.7e-4 deg; 1e-5 rad/s for rates). Counts and flags must be equal; figures of wall
time (rtf, step time, deadline misses) are shown, not judged.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

RELATIVE_TOLERANCE = 0.05
"""Largest relative difference of a metric from the reference."""
ABSOLUTE_FLOOR = {"mm": 0.01, "m": 1e-5, "deg": math.degrees(1e-5), "radps": 1e-5, "pct": None}
"""Absolute floors by unit (see the module docstring); ``pct`` figures follow their base metric."""
WALL_TIME = ("rtf", "step_us_median", "deadline_misses", "deadline_kind")
"""Metrics of wall time (shown, not judged)."""
CLOSURE_LIMIT_MM = 1e-3
"""Largest closure error of a profile (mm): 1 um."""
PROFILES = ("fast", "reference")
"""The compared profiles of ``robot_rtf.py --compare-profiles``, the candidate first."""
REFERENCE = "reference"
"""The profile every candidate is judged against."""


def walking_targets(m: dict[str, Any]) -> list[tuple[str, bool | None]]:
    """The walking targets (tests/test_walk_targets.py, the default scenario's) against metrics ``m``.

    None for a target a short run cannot measure (the mean speed needs the steady window).
    """
    speed = (None if m["mean_speed_mps"] is None
             else abs(m["mean_speed_mps"] / m["expected_speed_mps"] - 1.0) <= 0.10)
    return [
        ("did not fall", not m["fell"]),
        ("no QP fallback", m["qp_failures"] == 0),
        ("force below the limit", m["force_max_n"] < m["force_limit_n"]),
        ("mean speed within 10 % of the command", speed),
        ("lateral drift <= 2 % of distance", m["lateral_drift_m"] <= 0.02 * m["distance_m"]),
        ("roll and pitch <= 1 deg", m["roll_max_deg"] <= 1.0 and m["pitch_max_deg"] <= 1.0),
        ("swing RMS <= 1 mm", m["swing_rms_mm"] <= 1.0),
        ("stance slip <= 5 mm per step", m["stance_slip_mm_max"] <= 5.0),
        ("closure error <= 1 um", m["closure_mm_max"] <= CLOSURE_LIMIT_MM),
    ]


def _unit(key: str) -> str | None:
    for unit in ("mm", "deg", "radps", "pct"):
        if f"_{unit}" in key:
            return unit
    return "m" if key.endswith("_m") else None


def judge(key: str, fast: Any, ref: Any) -> tuple[str, bool | None]:
    """The guard's verdict on one metric: (how it was judged, passed or None when not judged)."""
    if key in WALL_TIME:
        return "wall time", None
    if isinstance(ref, bool) or isinstance(ref, str) or ref is None or isinstance(ref, int):
        if key == "qp_failures":
            return "no more than the reference", fast <= ref
        return "equal", fast == ref
    if key == "closure_mm_max":
        return f"<= {CLOSURE_LIMIT_MM} mm", fast <= CLOSURE_LIMIT_MM
    unit = _unit(key)
    if unit == "pct":
        return "follows its base metric", None
    diff = abs(fast - ref)
    floor = ABSOLUTE_FLOOR.get(unit or "")
    small = {"mm": 1.0, "m": 1e-3, "deg": 0.1, "radps": 1e-3}.get(unit or "", 0.0)
    if floor is not None and max(abs(ref), abs(fast)) < small:
        return f"abs <= {floor:.2g}", diff <= floor
    return f"rel <= {RELATIVE_TOLERANCE:.0%}", diff <= RELATIVE_TOLERANCE * abs(ref)


def capture(duration_s: float | None, out_dir: str, reuse: bool, jobs: int,
            candidate: str = "fast") -> dict[str, str]:
    """The two captures' prefixes (candidate, reference); walk_trace.py runs each missing one, ``jobs`` at once."""
    os.makedirs(out_dir, exist_ok=True)
    profiles = (candidate, REFERENCE)
    prefixes = {p: os.path.join(out_dir, p) for p in profiles}
    script = str(Path(__file__).resolve().parent / "walk_trace.py")
    todo = [p for p in profiles if not (reuse and Path(prefixes[p] + ".npz").is_file()
                                        and Path(prefixes[p] + ".json").is_file())]
    running: list[tuple[str, subprocess.Popen[bytes]]] = []
    for profile in todo:
        cmd = [sys.executable, script, "capture", "tripod", "--physics", profile, "--out", prefixes[profile]]
        if duration_s is not None:
            cmd += ["--duration", repr(duration_s)]
        print("running: " + " ".join(cmd), file=sys.stderr)
        running.append((profile, subprocess.Popen(cmd)))
        if len(running) >= jobs:
            _wait(*running.pop(0))
    for item in running:
        _wait(*item)
    return prefixes


def _wait(profile: str, proc: subprocess.Popen[bytes]) -> None:
    if proc.wait() != 0:
        raise RuntimeError(f"the {profile} capture failed (exit {proc.returncode})")


def compare(prefixes: dict[str, str]) -> dict[str, Any]:
    """Metrics, targets, oscillation and the largest trajectory differences of the two captures.

    ``prefixes`` maps the candidate's and the reference's names to their captures (:func:`capture`).
    """
    from sim.physics_check import swing_oscillation

    candidate = next(p for p in prefixes if p != REFERENCE)
    profiles = (candidate, REFERENCE)
    metrics = {p: json.loads(Path(prefixes[p] + ".json").read_text()) for p in profiles}
    arrays = {}
    for p in profiles:
        with np.load(prefixes[p] + ".npz") as f:
            arrays[p] = {k: f[k] for k in ("t_s", "body_pose", "foot_act", "thrust_n", "contact", "contact_n")}
    fast, ref = metrics[candidate], metrics[REFERENCE]
    rows = []
    for key, rv in ref.items():
        if key in ("per_leg", "physics", "substeps", "solver_iterations") or key not in fast:
            continue
        how, ok = judge(key, fast[key], rv)
        rows.append({"metric": key, "fast": fast[key], "reference": rv, "judged": how, "ok": ok})
    a, b = arrays[candidate], arrays[REFERENCE]
    n = min(len(a["t_s"]), len(b["t_s"]))
    foot = np.abs(a["foot_act"][:n] - b["foot_act"][:n])
    body = np.abs(a["body_pose"][:n] - b["body_pose"][:n])
    worst = int(np.unravel_index(np.argmax(foot[..., :3]), foot[..., :3].shape)[0])
    diff = {"foot_position_mm": float(foot[..., :3].max() * 1e3),
            "foot_angle_deg": float(np.degrees(foot[..., 3:].max())),
            "body_position_mm": float(body[:, :3].max() * 1e3),
            "body_angle_deg": float(np.degrees(body[:, 3:].max())),
            "foot_position_mm_at_s": float(a["t_s"][worst]), "ticks": n}
    # the forces: the most different actuator per tick, and the wheels' ground loads
    thrust = np.abs(a["thrust_n"][:n] - b["thrust_n"][:n]).max(axis=(1, 2))
    load = np.abs(a["contact_n"][:n] - b["contact_n"][:n]).max(axis=1)
    diff |= {"thrust_n_median": float(np.median(thrust)), "thrust_n_p99": float(np.percentile(thrust, 99)),
             "thrust_n_max": float(thrust.max()), "wheel_load_n_median": float(np.median(load)),
             "contact_flags_differing": int(np.sum((a["contact"][:n] != b["contact"][:n]).any(axis=1)))}
    osc = {p: swing_oscillation(arrays[p]) for p in profiles}
    targets = {p: walking_targets(metrics[p]) for p in profiles}
    guard = all(r["ok"] is not False for r in rows) and all(ok is not False for _, ok in targets[candidate])
    return {"candidate": candidate, "prefixes": prefixes, "rows": rows, "difference": diff, "oscillation": osc,
            "targets": targets, "guard_held": guard}


def print_comparison(fig: dict[str, Any]) -> None:
    """Print :func:`compare`'s figures."""
    def fmt(v: Any) -> str:
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    cand = fig.get("candidate", "fast")
    print(f"\nDefault scenario in both physics profiles ({cand} vs reference):")
    width = max(len(r["metric"]) for r in fig["rows"])
    print(f"{'metric':<{width}}  {cand:>14}  {'reference':>14}  {'difference':>11}  {'guard':<26} verdict")
    for r in fig["rows"]:
        f, v = r["fast"], r["reference"]
        d = f"{f - v:+.3g}" if isinstance(f, float) and isinstance(v, float) else ""
        verdict = {True: "ok", False: "OUTSIDE", None: "-"}[r["ok"]]
        print(f"{r['metric']:<{width}}  {fmt(f):>14}  {fmt(v):>14}  {d:>11}  {r['judged']:<26} {verdict}")
    print(f"\nwalking targets:              {cand:>6} reference")
    for (name, ok_f), (_, ok_r) in zip(fig["targets"][cand], fig["targets"]["reference"], strict=True):
        word = {True: "held", False: "MISSED", None: "n/a"}
        print(f"  {name:<38} {word[ok_f]:>6} {word[ok_r]:>9}")
    print("\nswing loop, period-2 amplitude over swing windows of 8 ms (sim/physics_check.py):")
    for p in (cand, REFERENCE):
        o = fig["oscillation"][p]
        if o["swing_osc_thrust_n_max"] is None:
            print(f"  {p:<9} no swing windows")
            continue
        print(f"  {p:<9} thrust max {o['swing_osc_thrust_n_max']:.3g} N (at {o['swing_osc_thrust_n_max_t_s']:.3f} s), "
              f"p99 {o['swing_osc_thrust_n_p99']:.3g} N; foot max {o['swing_osc_foot_um_max']:.3g} um, "
              f"p99 {o['swing_osc_foot_um_p99']:.3g} um ({o['swing_windows']} leg-windows)")
    d = fig["difference"]
    print(f"\nlargest difference over the run ({d['ticks']} ticks): foot pose in its leg frame, position "
          f"{d['foot_position_mm']:.4g} mm "
          f"(at {d['foot_position_mm_at_s']:.3f} s), foot angle {d['foot_angle_deg']:.3g} deg; body position "
          f"{d['body_position_mm']:.4g} mm, body angle {d['body_angle_deg']:.3g} deg")
    print(f"forces, per tick: the most different actuator's thrust median {d['thrust_n_median']:.3g} N, p99 "
          f"{d['thrust_n_p99']:.3g} N, max {d['thrust_n_max']:.3g} N; a wheel's ground load median "
          f"{d['wheel_load_n_median']:.3g} N; ticks with a contact flag differing {d['contact_flags_differing']}")
    print(f"fidelity guard: {'held' if fig['guard_held'] else 'NOT held'}")


def empty_start(profile: str, duration_s: float = 0.3, start_s: float = 0.1, **world: Any) -> dict[str, Any]:
    """The light-robot start: the tripod with no payload, its walk starting at ``start_s``, ``duration_s`` in all.

    ``world`` replaces fields of the profile's world config (``friction=False``, ``substeps=3``).
    Returns the walking metrics the guard looks at (QP fallbacks, thrust peak, fell) and the
    wall time, run in process (``sim.walk.WalkRun``, as ``naza walk``).
    """
    import dataclasses

    from sim.scenario import load_scenario
    from sim.walk import WalkRun, walk_metrics

    sc = load_scenario("tripod").with_overrides(duration_s=duration_s, payload_kg=0.0, physics=profile)
    steps = list(sc.steps)
    steps[0] = dataclasses.replace(steps[0], t_s=start_s)
    sc = dataclasses.replace(sc, steps=tuple(steps), world=dataclasses.replace(sc.world, **world))
    walk = WalkRun(sc)
    try:
        walk.execute(progress=False)
        m = walk_metrics(walk)
    finally:
        walk.close()
    return {"physics": profile, "qp_failures": m["qp_failures"], "force_max_n": m["force_max_n"], "fell": m["fell"],
            "swing_rms_mm": m["swing_rms_mm"], "rtf": m["rtf"]}


def main(argv: list[str] | None = None) -> int:
    """``python bench/profile_compare.py``: the guard of a candidate profile (default ``lumped``)."""
    import argparse

    from sim.summary import write_json
    from sim.world_config import PHYSICS_PROFILES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--candidate", default="lumped", choices=sorted(set(PHYSICS_PROFILES) - {REFERENCE}),
                    help="the profile judged against the reference (default: lumped)")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="simulated seconds of the default scenario (default: its own, 60)")
    ap.add_argument("--out", default="runs/profiles", metavar="DIR", help="where the captures go (DIR/NAME)")
    ap.add_argument("--reuse", action="store_true", help="reuse captures found in --out")
    ap.add_argument("--jobs", type=int, default=1, help="captures run at once (default 1)")
    ap.add_argument("--empty-start", action="store_true", help="also the empty robot's start (module docstring)")
    ap.add_argument("--json", metavar="PATH", default=None, help="write every figure as JSON here")
    args = ap.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        ap.error(f"--duration must be > 0 s, got {args.duration}")
    if args.jobs < 1:
        ap.error(f"--jobs must be >= 1, got {args.jobs}")
    fig = compare(capture(args.duration, args.out, args.reuse, args.jobs, args.candidate))
    print_comparison(fig)
    if args.empty_start:
        rows = [empty_start(p) for p in (args.candidate, REFERENCE)]
        fig["empty_start"] = rows
        print("\nempty robot (0 kg), tripod starting at 0.1 s, 0.3 s in all:")
        for r in rows:
            print(f"  {r['physics']:<10} QP fallbacks {r['qp_failures']:>3}  thrust peak {r['force_max_n']:7.1f} N  "
                  f"fell {r['fell']}  swing RMS {r['swing_rms_mm']:.4g} mm")
        added = rows[0]["qp_failures"] > rows[1]["qp_failures"]
        print(f"  fallbacks added: {'YES' if added else 'none'}")
        fig["guard_held"] = fig["guard_held"] and not added
    if args.json:
        write_json(fig, args.json)
    return 0 if fig["guard_held"] else 1


__all__ = ["PROFILES", "REFERENCE", "capture", "compare", "empty_start", "judge", "main", "print_comparison",
           "walking_targets"]


def swing_margin(profile: str, input_rate_weight: float, stand_s: float = 0.3, walk_s: float = 1.5) -> dict[str, Any]:
    """The swing loop under a leg input-rate weight R other than the robot's, in one profile.

    The robot (400 kg, 1500 N cylinders) stands ``stand_s`` and walks the tripod ``walk_s``
    (0.32 m stride) under RobotRun with every leg's R replaced; returns the swing-oscillation
    figures (:func:`sim.physics_check.swing_oscillation`), the largest thrust and the QP
    fallbacks. docs/robot.md: one 0.5 ms step oscillates at R = 1e-4, two sub-steps do not.
    """
    import dataclasses

    from gait.config import GaitConfig
    from gait.patterns import speed_for_stride
    from legs.controller import ControllerConfig
    from legs.mpc import MpcConfig
    from robot.config import RobotConfig
    from robot.controller import RobotControllerConfig
    from sim.physics_check import swing_oscillation
    from sim.pybullet_robot import PyBulletRobot
    from sim.robot_run import RobotRun
    from sim.world_config import PyBulletRobotConfig

    robot = RobotConfig(payload_kg=400.0, leg=dataclasses.replace(RobotConfig().leg, thrust_limit_n=1500.0))
    legs = RobotControllerConfig(leg=ControllerConfig(mpc=MpcConfig(disturbance_observer=False,
                                                                    input_rate_weight=input_rate_weight)))
    with PyBulletRobot(robot, PyBulletRobotConfig().with_physics(profile)) as world:
        run = RobotRun(robot, world, controller=legs)
        run.reset(world.standing_body_pose(), world.standing_foot_poses())
        run.run(stand_s)
        run.host.start_walking(run.t_s, GaitConfig(), np.array([speed_for_stride(0.32, 3.0, 0.5), 0.0, 0.0]))
        run.run(walk_s)
        a = run.trace.arrays()
    return {"physics": profile, "input_rate_weight": input_rate_weight, **swing_oscillation(a),
            "thrust_max_n": float(np.abs(a["thrust_n"]).max()), "qp_failures": int(np.sum(~a["ok"].astype(bool)))}


if __name__ == "__main__":
    raise SystemExit(main())
