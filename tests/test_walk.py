"""Walking in PyBullet, every leg under its own MPC: short scenarios and the `naza walk` command.

The shipped scenarios run 30-60 s of simulated time (minutes of wall time at the robot's
real-time factor of ~0.1); these tests run shortened versions and check the physics against the
issue's targets where the short run can show them.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time

import numpy as np
import pytest

from robot.mission import MissionStep
from sim.scenario import load_scenario

CONTRACT_KEYS = ("distance_m", "mean_speed_mps", "lateral_drift_m", "heading_error_deg", "roll_max_deg",
                 "pitch_max_deg", "swing_rms_mm", "stance_slip_mm_max", "force_max_n", "deadline_misses", "fell",
                 "rtf")
BODY_COLUMNS = ("t_s", "body_x_m", "body_y_m", "body_z_m", "body_roll_rad", "body_pitch_rad", "body_yaw_rad")


def test_every_shipped_scenario_builds_a_standing_robot() -> None:
    from sim.scenario import list_scenarios
    from sim.walk import WalkRun

    for name in list_scenarios():
        walk = WalkRun(load_scenario(name))
        try:
            walk.run.step()
            assert walk.run.trace.ok[-1].all(), name
        finally:
            walk.close()


def test_mission_in_the_scenario_reaches_the_host() -> None:
    sc = load_scenario("compound")
    assert [s.action for s in sc.mission().steps] == ["wheel", "stop", "walk", "stop", "wheel"]
    assert isinstance(sc.steps[0], MissionStep)


def free_endpoint() -> str:
    from comms.session import free_tcp_endpoint

    return free_tcp_endpoint()


def test_naza_walk_writes_csv_json_and_plots_and_publishes_status_on_zenoh(tmp_path) -> None:  # noqa: ANN001
    """`naza walk` in its own process; a plain Zenoh subscriber on loopback reads its status."""
    import zenoh

    from comms.schema import decode
    from comms.session import SessionConfig, open_session

    scenario = tmp_path / "short.toml"
    scenario.write_text('name = "short"\nduration_s = 1.0\n[robot]\npayload_kg = 100.0\n'
                        '[[timeline]]\nt_s = 0.2\naction = "walk"\nvx_mps = 0.05\n')
    import threading

    from comms.udp import UdpMonitor

    ep = free_endpoint()
    out = tmp_path / "out"
    monitor = UdpMonitor(port=0, host="127.0.0.1")
    port = monitor.port
    datagrams = []
    done = threading.Event()

    def listen() -> None:
        while not done.is_set():
            dg = monitor.receive(0.2)
            if dg is not None:
                datagrams.append(dg)

    listener = threading.Thread(target=listen)
    listener.start()
    cmd = [sys.executable, "-m", "naza.cli", "walk", str(scenario), "--out", str(out), "--json", "--listen", ep,
           "--robot", "testbot", "--udp", f"127.0.0.1:{port}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    got: list[dict] = []
    try:
        cfg = SessionConfig(mode="peer", connect=(ep,), listen=("tcp/127.0.0.1:0",), robot="testbot")
        deadline = time.monotonic() + 60.0
        session = None
        while session is None and time.monotonic() < deadline:      # the walk's peer may not listen yet
            try:
                session = open_session(cfg)
            except Exception:  # noqa: BLE001 - retry until the walk listens
                time.sleep(0.2)
        assert session is not None, "could not connect to the walk's Zenoh peer"
        try:
            def on_sample(sample: zenoh.Sample) -> None:
                got.append({"key": str(sample.key_expr), "enc": str(sample.encoding),
                            "msg": json.loads(sample.payload.to_bytes())})

            sub = session.declare_subscriber("naza/testbot/**", on_sample)
            stdout, stderr = proc.communicate(timeout=300)
            sub.undeclare()
        finally:
            session.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        done.set()
        listener.join()
        stats = monitor.summary()
        monitor.close()
    assert proc.returncode == 0, stderr.decode()[-2000:]
    # the UDP status stream reached the monitor: body state datagrams, in order on loopback
    assert len(datagrams) >= 10
    (sender,) = stats["senders"].values()
    assert sender["lost"] == 0 and sender["out_of_order"] == 0, sender
    summary = json.loads(stdout)
    for key in CONTRACT_KEYS:
        assert key in summary, key
    assert summary["fell"] is False
    assert summary["qp_dense_steps"] + summary["qp_osqp_steps"] == summary["control_steps"]
    assert json.loads((out / "summary.json").read_text())["distance_m"] == summary["distance_m"]
    with open(out / "walk.csv") as fh:
        header = next(csv.reader(fh))
    assert tuple(header[:7]) == BODY_COLUMNS
    assert {"leg0_ref_x_m", "leg0_act_x_m", "leg5_thrust_5_n", "leg3_step_us", "leg3_status"} <= set(header)
    for png in ("path.png", "attitude.png", "foot_leg0.png", "forces.png"):
        assert (out / png).stat().st_size > 1000, png
    # status reached a plain subscriber, JSON declared on every sample, schema-valid
    kinds = {g["key"].split("/", 2)[2] for g in got}
    assert {"body/state", "gait/phase", "leg/0/status", "leg/5/status"} <= kinds, kinds
    assert all(g["enc"].startswith("application/json") for g in got)
    body = [g["msg"] for g in got if g["key"].endswith("body/state")]
    decode("body_state", json.dumps(body[-1]).encode())
    assert body[-1]["mode"] == "walking"


def test_naza_walk_refuses_a_bad_scenario_by_key(tmp_path, capsys) -> None:  # noqa: ANN001
    from naza.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('duration_s = 2.0\n[gait]\ngait = "gallop"\n')
    assert main(["walk", str(bad), "--no-zenoh"]) == 2
    bad.write_text('duration_s = 2.0\nspeed = 3\n')
    assert main(["walk", str(bad), "--no-zenoh"]) == 2
    assert main(["walk", "tripod", "--payload-kg", "-5", "--no-zenoh"]) == 2
    assert main(["walk", "tripod", "--udp", "localhost", "--no-zenoh"]) == 2
    assert main(["walk", "tripod", "--distributed", "--legs-per-process", "0"]) == 2
    assert main(["walk", "tripod", "--distributed", "--gui"]) == 2
    err = capsys.readouterr().err
    assert "--legs-per-process must be in 1..6, got 0" in err and "--gui does not apply to --distributed" in err
    # a command the robot refuses mid-run (a posture move while walking) ends the run with status 2
    # and a message naming the time and the mode
    bad.write_text('duration_s = 1.0\n[[timeline]]\nt_s = 0.0\naction = "walk"\nvx_mps = 0.05\n'
                   '[[timeline]]\nt_s = 0.05\naction = "posture"\ndz_m = 0.01\n')
    assert main(["walk", str(bad), "--no-zenoh", "--udp", "off", "--no-progress", "--out",
                 str(tmp_path / "out")]) == 2
    assert "posture at t = 0.0500 s: the robot is walking" in capsys.readouterr().err


@pytest.mark.slow
def test_naza_walk_distributed_walks_the_in_process_trajectory(tmp_path) -> None:  # noqa: ANN001
    """Plant, host and leg processes (started and stopped by the command): the same figures exactly."""
    scenario = tmp_path / "short.toml"
    scenario.write_text('name = "short"\nduration_s = 0.4\n[robot]\npayload_kg = 400.0\n[robot.leg]\n'
                        'thrust_limit_n = 1500.0\n[[timeline]]\nt_s = 0.1\naction = "walk"\nvx_mps = 0.05\n')
    outs = {}
    for mode in ("in-process", "distributed"):
        extra = ["--distributed", "--legs-per-process", "3"] if mode == "distributed" else ["--no-zenoh"]
        proc = subprocess.run([sys.executable, "-m", "naza.cli", "walk", str(scenario), "--json", "--out",
                               str(tmp_path / mode), *extra], capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs[mode] = json.loads(proc.stdout)
    a, b = outs["in-process"], outs["distributed"]
    # the trajectory is bit-identical and the host's references reach the plant's trace in its
    # commands, so every figure computed from the trace is equal (wall-time figures aside)
    for key in ("distance_m", "lateral_drift_m", "roll_max_deg", "pitch_max_deg", "height_error_mm_max",
                "force_max_n", "stance_slip_mm_max", "swing_rms_mm", "stance_rms_mm", "qp_failures",
                "control_steps", "final_mode"):
        assert a[key] == b[key], key
    assert b["distributed"]["misses"] == [0] * 6 and b["lockstep_misses"] == 0


def test_trace_feet_in_the_world_match_the_frame_transform(rng) -> None:  # noqa: ANN001
    """The vectorised feet of sim.walk.feet_world_m against robot.frames.foot_world_from_leg."""
    from robot.config import RobotConfig
    from robot.frames import foot_world_from_leg
    from sim.walk import feet_world_m

    robot = RobotConfig()
    body = rng.uniform(-1, 1, size=(20, 6)) * [2, 2, 0.1, 0.3, 0.3, 3.0]
    feet = rng.uniform(-1, 1, size=(20, 6, 6)) * [0.1, 0.1, 0.05, 0.2, 0.2, 0.2] + robot.leg.neutral_pose()
    got = feet_world_m(robot, {"body_pose": body, "foot_act": feet})
    want = np.array([[foot_world_from_leg(robot, i, body[k], feet[k, i])[:3] for i in range(6)] for k in range(20)])
    assert np.max(np.abs(got - want)) < 1e-12           # the same arithmetic, reordered: round-off only
