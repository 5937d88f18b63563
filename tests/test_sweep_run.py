"""Sweeps that run: a 2 x 2 grid of short walks on the local pool and on Ray (same table), a failing
case recorded while the others finish, ``--resume``, and Ray's absence said plainly.

Each case is a real ``naza walk`` process of 0.3 simulated seconds (the walk starts at 0.1 s);
most of a case's wall time is the process starting (imports, the leg kernels, the world).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from naza.sweep.driver import case_dir_name, run_sweep
from naza.sweep.results import TIMING_COLUMNS, robot_columns
from naza.sweep.run import RAY_MISSING, LocalPool, finished_record, read_summary
from naza.sweep.spec import SweepError, load_sweep
from sim.scenario import scenario_path

ROOT = Path(__file__).resolve().parents[1]

GRID = """
name = "grid2x2"
scenario = "tripod"
duration_s = 0.3
[set]
"timeline.0.t_s" = 0.1
[grid]
"robot.payload_kg" = [0.0, 200.0]
scenario = ["tripod", "ripple"]
[plot]
metrics = ["force_max_n", "roll_max_deg"]
"""


@pytest.fixture(scope="module")
def env() -> Iterator[None]:
    """The cases' ``naza walk`` processes import this checkout."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PYTHONPATH", str(ROOT))
        yield


@pytest.fixture(scope="module")
def grid_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "grid.toml"
    path.write_text(GRID)
    return path


@pytest.fixture(scope="module")
def local_run(env: None, grid_file: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The 2 x 2 sweep on the local pool, 2 workers."""
    out = tmp_path_factory.mktemp("local") / "sweep"
    records, doc = run_sweep(load_sweep(grid_file), out, LocalPool(2), progress=False)
    assert [r.status for r in records] == ["ok"] * 4, [r.reason for r in records]
    return out, doc


@pytest.mark.slow
def test_local_pool_writes_every_case_and_one_table(local_run: tuple[Path, dict]) -> None:
    out, doc = local_run
    rows = doc["cases"]
    assert [(r["robot.payload_kg"], r["scenario"]) for r in rows] == [
        (0.0, "tripod"), (0.0, "ripple"), (200.0, "tripod"), (200.0, "ripple")]
    for r in rows:
        case_dir = out / "cases" / next(p.name for p in (out / "cases").iterdir() if p.name.startswith(r["case"]))
        summary = read_summary(case_dir)
        assert summary is not None and summary["payload_kg"] == r["robot.payload_kg"]
        assert r["force_max_n"] == summary["force_max_n"] and r["scenario_name"] == r["scenario"]
        assert r["leg5_force_max_n"] == summary["per_leg"][5]["force_max_n"]
        for name in ("walk.csv", "per_leg.csv", "forces.png", "scenario.toml", "case.json"):
            assert (case_dir / name).is_file(), name
    # more payload, more thrust, on each gait (the weight is 8214 N at 400 kg; 0.3 s is still standing up)
    by = {(r["scenario"], r["robot.payload_kg"]): r["force_max_n"] for r in rows}
    assert by[("tripod", 200.0)] > by[("tripod", 0.0)] and by[("ripple", 200.0)] > by[("ripple", 0.0)]
    # the CSV is the JSON table
    with open(out / "results.csv") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert [float(r["force_max_n"]) for r in csv_rows] == [r["force_max_n"] for r in rows]
    assert list(csv_rows[0])[:5] == ["case", "status", "reason", "robot.payload_kg", "scenario"]
    assert json.loads((out / "results.json").read_text())["cases"] == rows
    # plots of each chosen figure against each parameter, limits per gait against payload
    assert sorted(p.name for p in (out / "plots").iterdir()) == [
        "force_max_n_vs_robot_payload_kg.png", "force_max_n_vs_scenario.png",
        "roll_max_deg_vs_robot_payload_kg.png", "roll_max_deg_vs_scenario.png"]
    limits = {(r["scenario"], r["parameter"]): r for r in doc["limits"]}
    tri = limits[("tripod", "robot.payload_kg")]
    assert tri["largest_under_limit"] == 200.0 and tri["limit"] == 1500.0
    assert tri["margin"] == pytest.approx(1500.0 - by[("tripod", 200.0)])


@pytest.mark.slow
def test_ray_runs_the_same_table(local_run: tuple[Path, dict], grid_file: Path, tmp_path: Path) -> None:
    """``naza sweep --ray local``: a Ray runtime of 2 CPUs started by the command, loopback only."""
    pytest.importorskip("ray", reason="the [cluster] extra (Ray) is not installed")
    out = tmp_path / "ray"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_USAGE_STATS_ENABLED": "0"}
    proc = subprocess.run([sys.executable, "-m", "naza.cli", "sweep", str(grid_file), "--ray", "local",
                           "--workers", "2", "--out", str(out), "--json"],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads(proc.stdout)
    assert doc["executor"].startswith("Ray, 1 node(s), 2 CPU(s)")
    # every column that describes the robot is identical, bit for bit (wall-time columns are not)
    assert robot_columns(doc["cases"]) == robot_columns(local_run[1]["cases"])
    assert set(doc["cases"][0]) - set(robot_columns(doc["cases"])[0]) <= set(TIMING_COLUMNS)
    assert doc["limits"] == local_run[1]["limits"]
    # the case files came back from the Ray workers into the sweep's directory
    for case in load_sweep(grid_file).cases:
        assert read_summary(out / "cases" / case_dir_name(case)) is not None


@pytest.mark.slow
def test_resume_runs_only_the_unfinished_cases(local_run: tuple[Path, dict], grid_file: Path,
                                               tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sweep"
    shutil.copytree(local_run[0], out)
    spec = load_sweep(grid_file)
    dirs = [out / "cases" / case_dir_name(c) for c in spec.cases]
    # what is not finished: a summary cut short, a summary of another scenario text, no summary
    assert finished_record(spec.cases[1], dirs[1]) is not None
    text = (dirs[1] / "summary.json").read_text()
    (dirs[1] / "summary.json").write_text(text[: len(text) // 2])
    assert finished_record(spec.cases[1], dirs[1]) is None
    (dirs[1] / "summary.json").write_text(text)
    assert finished_record(spec.cases[2], dirs[1]) is None
    # case 003 never started
    shutil.rmtree(dirs[3])
    kept = {d: (d / "summary.json").stat().st_mtime_ns for d in dirs[:3]}
    # without --resume the directory is refused
    with pytest.raises(SweepError, match=r"already holds a sweep \(3 of 4 cases finished\): --resume"):
        run_sweep(spec, out, LocalPool(2), progress=False)
    records, doc = run_sweep(spec, out, LocalPool(2), resume=True, progress=True)
    err = capsys.readouterr().err
    assert "3 finished before (kept), 1 to run" in err
    assert f"case 000 {spec.cases[0].label}:" not in err and f"case 003 {spec.cases[3].label}: ok" in err
    assert {d: (d / "summary.json").stat().st_mtime_ns for d in dirs[:3]} == kept
    # the re-run cases give the figures of the first run: each case is deterministic
    assert robot_columns(doc["cases"]) == robot_columns(local_run[1]["cases"])
    # a resume with nothing left runs nothing
    records, _ = run_sweep(spec, out, LocalPool(2), resume=True, progress=True)
    assert "4 finished before (kept), 0 to run" in capsys.readouterr().err


@pytest.mark.slow
def test_a_failing_case_is_recorded_and_the_others_finish(env: None, tmp_path: Path) -> None:
    """A posture command while walking is refused by the robot mid-run (exit 2): that case fails."""
    (tmp_path / "base.toml").write_text(scenario_path("tripod").read_text().replace("t_s = 0.5", "t_s = 0.1")
                                        + '\n[[timeline]]\nt_s = 0.15\naction = "twist"\n')
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('name = "fails"\nscenario = "base.toml"\nduration_s = 0.3\n'
                         '[grid]\n"timeline.1.action" = ["twist", "posture"]\n')
    out = tmp_path / "out"
    records, doc = run_sweep(load_sweep(spec_file), out, LocalPool(2), progress=False)
    assert [r.status for r in records] == ["ok", "failed"]
    assert records[1].returncode == 2
    assert "posture at t = 0.1500 s: the robot is walking" in records[1].reason
    row = doc["cases"][1]
    assert row["status"] == "failed" and row["reason"] == records[1].reason and row.get("force_max_n") is None
    assert doc["cases"][0]["status"] == "ok" and doc["cases"][0]["force_max_n"] > 0
    assert doc["counts"] == {"ok": 1, "fell": 0, "failed": 1}
    with open(out / "results.csv") as fh:
        assert [r["status"] for r in csv.DictReader(fh)] == ["ok", "failed"]


def test_a_case_over_its_wall_time_is_stopped_and_recorded(env: None, grid_file: Path, tmp_path: Path) -> None:
    """--timeout 2: no case starts its walk in 2 s of wall time here (imports and kernels take longer)."""
    spec = load_sweep(grid_file)
    pool = LocalPool(2, timeout_s=2.0)
    records, doc = run_sweep(spec, tmp_path / "out", pool, progress=False, plots=False)
    assert {r.status for r in records} == {"failed"}
    assert all(r.reason == "timed out after 2 s of wall time (killed)" for r in records)
    assert all(r.returncode == -9 for r in records)
    assert doc["counts"]["failed"] == 4


def test_without_ray_the_command_says_how_to_install_it(grid_file: Path, tmp_path: Path) -> None:
    """Ray blocked from importing (as without the [cluster] extra): a message, exit 2, no traceback."""
    code = ("import sys; sys.modules['ray'] = None\n"
            "from naza.cli import main\n"
            f"sys.exit(main(['sweep', {str(grid_file)!r}, '--ray', 'auto', '--out', {str(tmp_path / 'o')!r}]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert RAY_MISSING in proc.stderr and 'pip install -e ".[cluster]"' in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()
