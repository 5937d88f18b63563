"""Nothing lost: `naza walk` stopped by SIGINT or SIGTERM mid-run, or failing inside the simulation, leaves
a readable run directory (CSV, MCAP, plots, summary.json with complete false, the time reached, the reason).

The signals go to real `naza walk` processes started here. A background process of a
non-interactive shell starts with SIGINT ignored, and Python installs no KeyboardInterrupt handler
then; the child here restores the default disposition before Python starts (``preexec_fn``), as
an interactive terminal would.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

LONG = ('name = "long"\ndescription = "a walk stopped early"\nduration_s = 30.0\n[robot]\npayload_kg = 100.0\n'
        '[[timeline]]\nt_s = 0.0\naction = "walk"\nvx_mps = 0.05\n')
START_TIMEOUT_S = 240.0   # wall time for start-up and the first chunk (0.25 s simulated) on a loaded 2-core machine
END_TIMEOUT_S = 120.0     # wall time to finish the tick, write the plots and close the files
DT_S = 0.0005


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(scenario: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "naza.cli", "walk", str(scenario), "--no-zenoh", "--udp", "off", "--no-progress",
         "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)


def _rows(csv_path: Path) -> int:
    try:
        return max(0, csv_path.read_text().count("\n") - 1)
    except OSError:
        return 0


def _check_partial(out: Path, reason: str) -> None:
    from naza.record import load_run, read_mcap

    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["reason"] == reason
    t = summary["t_reached_s"]
    assert 0.25 <= t < 30.0 and summary["duration_planned_s"] == 30.0
    assert summary["duration_s"] == pytest.approx(t, abs=DT_S)     # the figures cover what was run
    run = load_run(str(out))
    rows = run.t_s.size
    assert rows == int(round(t / DT_S)) // 10 + (int(round(t / DT_S)) % 10 > 0)   # every 10th tick, up to t
    assert run.t_s[-1] <= t and np.all(np.isfinite(run.trace["body_pose"]))
    log = read_mcap(str(out / "walk.mcap"))                         # closed properly: its index reads
    assert {len(v) for v in log.values()} == {rows}
    body = np.array([m["pose"] for _, m in log["naza/naza/body/state"]])
    np.testing.assert_allclose(body, run.trace["body_pose"], rtol=5e-6, atol=1e-12)   # CSV: 6 digits
    for png in ("path.png", "attitude.png", "forces.png", "foot_leg0.png"):
        assert (out / png).stat().st_size > 0
    assert (out / "per_leg.csv").is_file()


@pytest.mark.slow
def test_sigint_and_sigterm_mid_run_leave_the_run_directory(tmp_path: Path) -> None:
    scenario = tmp_path / "long.toml"
    scenario.write_text(LONG)
    outs = {"SIGINT": tmp_path / "int", "SIGTERM": tmp_path / "term"}
    procs = {name: _start(scenario, out) for name, out in outs.items()}
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        pending = dict(procs)
        while pending and time.monotonic() < deadline:
            for name, p in list(pending.items()):
                assert p.poll() is None, f"{name} child ended early: {p.communicate()[1][-2000:]}"
                if _rows(outs[name] / "walk.csv") > 0:            # the first chunk is on disk: mid-run
                    p.send_signal(getattr(signal, name))
                    del pending[name]
            time.sleep(0.2)
        assert not pending, f"no CSV row within {START_TIMEOUT_S} s"
        results = {name: p.communicate(timeout=END_TIMEOUT_S) for name, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    assert procs["SIGINT"].returncode == 130, results["SIGINT"][1][-2000:]
    assert procs["SIGTERM"].returncode == 143, results["SIGTERM"][1][-2000:]
    for name, out in outs.items():
        assert f"interrupted ({name}) at t = " in results[name][1]
        assert "Traceback" not in results[name][1]
        _check_partial(out, name)


def test_a_failure_inside_the_simulation_leaves_the_run_directory_and_exits_1(tmp_path: Path,
                                                                              capsys: pytest.CaptureFixture[str],
                                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """A fault injected into the real plant at t = 0.3 s (its closure sample raises): exit 1, files written."""
    from naza.cli import main
    from sim.bullet_plant import BulletPlant

    real = BulletPlant.closure_error_m

    def failing(self: BulletPlant) -> float:
        if self.t_s >= 0.3:
            raise FloatingPointError("closure solve diverged (injected)")
        return real(self)

    monkeypatch.setattr(BulletPlant, "closure_error_m", failing)
    scenario = tmp_path / "long.toml"
    scenario.write_text(LONG)
    out = tmp_path / "out"
    assert main(["walk", str(scenario), "--no-zenoh", "--udp", "off", "--no-progress", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "FloatingPointError: closure solve diverged (injected)" in err and "Traceback" in err
    assert "the run failed at t = 0.30" in err
    _check_partial(out, "error: FloatingPointError: closure solve diverged (injected)")


def test_signals_are_requests_honoured_at_a_tick_boundary() -> None:
    """The first signal is a request (checked between ticks), the second interrupts at once."""
    import os
    import threading

    from sim.run_control import StopRequested, StopSignals

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers can only be set in the main thread")
    with StopSignals() as stop:
        stop.check()                                  # nothing requested: no-op
        os.kill(os.getpid(), signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        while stop.requested is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert stop.requested == "SIGTERM"
        with pytest.raises(StopRequested, match="SIGTERM"):
            stop.check()
        with pytest.raises(KeyboardInterrupt, match="second signal"):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
    assert signal.getsignal(signal.SIGTERM) is not stop._handle     # handlers restored


@pytest.mark.slow
def test_sigint_during_leg_track_keeps_the_cases_run(tmp_path: Path) -> None:
    """`naza leg-track --preset table3` stopped after its first case: the cases run are written whole.

    The case under way is written up to the signal, the rest are listed as not run.
    """
    import csv

    from naza.record import read_mcap

    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "naza.cli", "leg-track", "--preset", "table3", "--no-progress",
                          "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_default_sigint)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not list(out.glob("*.mcap")) and time.monotonic() < deadline:     # the first case is written
            assert p.poll() is None, p.communicate()[1][-2000:]
            time.sleep(0.1)
        assert list(out.glob("*.mcap")), f"no case written within {START_TIMEOUT_S} s"
        time.sleep(1.0)                                     # into the next case (2 s simulated, ~1 s wall quiet)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=END_TIMEOUT_S)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err[-2000:]
    rows = json.loads((out / "summary.json").read_text())
    assert len(rows) == 9                                   # the preset's nine cases, run or not
    done = [r for r in rows if r["complete"]]
    stopped = [r for r in rows if r["reason"] == "SIGINT"]
    assert len(done) >= 1 and len(stopped) == 1 and rows.index(stopped[0]) == len(done)
    assert all(r["reason"] == "not run" for r in rows[len(done) + 1:])
    cut = stopped[0]
    assert 0.0 <= cut["t_reached_s"] < cut["duration_planned_s"]    # 0: stopped before its first tick
    stem = cut["case"].replace(" ", "_").replace("=", "")
    with open(out / f"{stem}.csv") as fh:
        n = sum(1 for _ in csv.DictReader(fh))
    assert n == round(cut["t_reached_s"] / DT_S)
    assert {len(v) for v in read_mcap(str(out / f"{stem}.mcap")).values()} == ({n} if n else set())
