"""The 3D view without a browser: frames against the kinematics, the run directory, the server's refusals."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import urllib.request

import numpy as np
import pytest

from legs.errors import ConfigError
from legs.rotation import rpy_to_matrix
from naza.cli import main
from naza.view.runs import RunDirError, load_run
from naza.view.scene import Framer, SceneSpec, scene_json
from naza.view.server import LiveSource, ReplaySource, ViewError, ViewServer, check_host
from robot.frames import foot_world_from_leg
from sim.scenario import load_scenario
from tests.view_rigs import write_run_dir

ROBOT = load_scenario("tripod").robot


def _get(url: str) -> tuple[int, str, bytes]:
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.status, r.headers.get("Content-Type", ""), r.read()


def test_frame_joints_match_the_leg_geometry_and_the_actuator_lengths():
    rng = np.random.default_rng(3)
    framer = Framer(ROBOT)
    for _ in range(5):
        body = np.concatenate([rng.uniform(-1, 1, 3) + [0, 0, 1.4], rng.uniform(-0.1, 0.1, 3)])
        feet = np.tile(ROBOT.leg.neutral_pose(), (ROBOT.n_legs, 1)) + np.concatenate(
            [rng.uniform(-0.08, 0.08, (ROBOT.n_legs, 3)), rng.uniform(-0.05, 0.05, (ROBOT.n_legs, 3))], axis=1)
        f = framer.frame(1.0, body, body, feet, feet, np.zeros((ROBOT.n_legs, 6)), np.ones(ROBOT.n_legs), "walking")
        for i, leg in enumerate(f["legs"]):
            base, plat = np.array(leg["base"]), np.array(leg["plat"])
            # the drawn actuator spans exactly its length (the IK's, from legs.kinematics)
            np.testing.assert_allclose(np.linalg.norm(plat - base, axis=1), leg["len"], atol=1e-8)
            # platform joints from the robot's frames: p_foot + R_foot b_j (rounded to 1e-9 m in the frame)
            fw = foot_world_from_leg(ROBOT, i, body, feet[i])
            want = fw[:3] + ROBOT.leg.platform_joints_m() @ rpy_to_matrix(*fw[3:]).T
            np.testing.assert_allclose(plat, want, atol=1e-8)
            np.testing.assert_allclose(leg["foot"], fw[:3], atol=1e-8)
            r_b = rpy_to_matrix(*body[3:])
            want_base = body[:3] + (ROBOT.hips_m()[i] + ROBOT.leg.base_joints_m() @ ROBOT.hip_rotation(i).T) @ r_b.T
            np.testing.assert_allclose(base, want_base, atol=1e-8)
        np.testing.assert_allclose(np.array(f["body_rot"]).reshape(3, 3), rpy_to_matrix(*body[3:]), atol=1e-9)


def test_scene_json_is_strict_json():
    s = scene_json(SceneSpec(ROBOT, "tripod"), "live")
    text = json.dumps(s, allow_nan=False)
    assert json.loads(text)["thrust_limit_n"] == ROBOT.leg.thrust_limit_n
    assert len(s["hips_m"]) == ROBOT.n_legs


def test_load_run_reads_what_the_trace_writer_wrote(tmp_path):
    a = write_run_dir(str(tmp_path / "run"), ROBOT, duration_s=1.0)
    r = load_run(str(tmp_path / "run"))
    assert len(r) == len(a["t_s"])
    # the CSV keeps 6 significant digits: relative 5e-6 at most
    np.testing.assert_allclose(r.body_pose, a["body_pose"], rtol=5e-6, atol=1e-9)
    np.testing.assert_allclose(r.foot_act, a["foot_act"], rtol=5e-6, atol=1e-9)
    np.testing.assert_allclose(r.thrust_n, a["thrust_n"], rtol=5e-5)
    np.testing.assert_array_equal(r.stance, a["contact"].astype(float))
    assert r.stance_source == "contact" and r.mode == ("",) * len(r)
    # the recorder's reader read it: the replay's arrays are the run's trace
    assert r.body_pose is r.run.trace["body_pose"] and r.summary["scenario"] == "tripod"
    assert r.index_at(0.5025) == 100 and r.index_at(-1.0) == 0 and r.index_at(99.0) == len(r) - 1


@pytest.mark.parametrize("missing", ["walk.csv", "summary.json"])
def test_run_dir_without_a_file_is_refused_naming_it(tmp_path, missing, capsys):
    run = tmp_path / "run"
    write_run_dir(str(run), ROBOT, duration_s=0.1)
    os.remove(run / missing)
    with pytest.raises(RunDirError, match=f"missing {missing}"):
        load_run(str(run))
    assert main(["view", str(run)]) == 2
    err = capsys.readouterr().err
    assert f"missing {missing}" in err and "Traceback" not in err


def test_run_dir_that_does_not_exist_and_a_csv_without_a_column(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nowhere")]) == 2
    assert "no such run directory" in capsys.readouterr().err
    run = tmp_path / "run"
    write_run_dir(str(run), ROBOT, duration_s=0.1)
    lines = (run / "walk.csv").read_text().splitlines()
    head = lines[0].split(",")
    for column, message in (("body_z_m", "walk.csv: not a trace CSV"),
                            ("leg2_act_z_m", "walk.csv: missing column leg2_act_z_m")):
        k = head.index(column)
        (run / "walk.csv").write_text("\n".join(",".join(c for j, c in enumerate(r.split(",")) if j != k)
                                                for r in lines) + "\n")
        with pytest.raises(RunDirError, match=message):
            load_run(str(run))
        assert main(["view", str(run)]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err


def test_empty_trace_and_times_that_do_not_increase_are_refused(tmp_path):
    run = tmp_path / "run"
    write_run_dir(str(run), ROBOT, duration_s=0.1)
    lines = (run / "walk.csv").read_text().splitlines()
    (run / "walk.csv").write_text(lines[0] + "\n")
    with pytest.raises(RunDirError, match="walk.csv: no samples"):
        load_run(str(run))
    (run / "walk.csv").write_text("\n".join([lines[0], lines[2], lines[1], *lines[3:]]) + "\n")
    with pytest.raises(RunDirError, match="walk.csv: t_s does not increase"):
        load_run(str(run))


def test_the_view_imports_no_sim_nor_comms_until_a_run_is_loaded():
    code = ("import sys, naza.view.cli, naza.view.live, naza.view.runs, naza.view.scene, naza.view.server; "
            "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in ('sim', 'comms', 'zenoh', "
            "'pybullet'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == ""


def test_non_loopback_address_refused_unless_named_with_view_host(capsys):
    check_host("127.0.0.1", False)
    check_host("127.0.0.5", False)
    check_host("::1", False)
    check_host("localhost", False)
    with pytest.raises(ViewError, match="0.0.0.0 is not a loopback address.*--view-host 0.0.0.0"):
        check_host("0.0.0.0", False)
    with pytest.raises(ViewError, match="not a loopback"):
        ViewServer(LiveSource(SceneSpec(ROBOT)), "0.0.0.0", 0)
    # through the command line: refused before anything runs, no traceback
    assert main(["walk", "tripod", "--duration", "0.01", "--view", "0.0.0.0:0", "--no-zenoh", "--udp", "off"]) == 2
    err = capsys.readouterr().err
    assert "0.0.0.0 is not a loopback address" in err and "--view-host" in err and "Traceback" not in err


def test_port_in_use_is_an_error_naming_it(tmp_path, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ViewError, match=f"port {port} on 127.0.0.1 is in use"):
            ViewServer(LiveSource(SceneSpec(ROBOT)), "127.0.0.1", port)
        run = tmp_path / "run"
        write_run_dir(str(run), ROBOT, duration_s=0.1)
        assert main(["view", str(run), "--view-port", str(port)]) == 2
        err = capsys.readouterr().err
        assert f"port {port} on 127.0.0.1 is in use" in err and "--view-port" in err and "Traceback" not in err
        assert main(["walk", "tripod", "--duration", "0.01", "--view", "--view-port", str(port), "--no-zenoh",
                     "--udp", "off"]) == 2
        assert f"port {port} on 127.0.0.1 is in use" in capsys.readouterr().err


def test_replay_server_serves_the_page_its_files_and_frames(tmp_path):
    a = write_run_dir(str(tmp_path / "run"), ROBOT, duration_s=0.5)
    src = ReplaySource(SceneSpec(ROBOT, "tripod"), load_run(str(tmp_path / "run")))
    with ViewServer(src, "127.0.0.1", 0) as server:
        status, ctype, body = _get(server.url)
        assert status == 200 and ctype.startswith("text/html") and b"/static/app.js" in body
        # everything the page loads is served from here: no address outside this server in the page
        for name in ("app.js", "plots.js", "view.css", "three.module.js", "three.core.js", "OrbitControls.js"):
            status, _, js = _get(server.url + "static/" + name)
            assert status == 200 and len(js) > 100
            assert b"https://cdn" not in js and b"unpkg.com" not in js and b"jsdelivr" not in js
        scene = json.loads(_get(server.url + "api/scene")[2])
        assert scene["mode"] == "replay" and scene["samples"] == len(a["t_s"])
        f = json.loads(_get(server.url + "api/frame?i=40")[2])
        assert f["i"] == 40 and f["t"] == pytest.approx(a["t_s"][40], abs=1e-4)
        np.testing.assert_allclose(f["body"], a["body_pose"][40], rtol=5e-6, atol=1e-9)
        with pytest.raises(urllib.error.HTTPError, match="404"):
            _get(server.url + "static/../server.py")
        with pytest.raises(urllib.error.HTTPError, match="400"):
            _get(server.url + "api/frame?i=x")


@pytest.mark.parametrize(("argv", "want"), [
    ([], None),
    (["--view"], ("127.0.0.1", 8765, False)),
    (["--view", "9000"], ("127.0.0.1", 9000, False)),
    (["--view", "127.0.0.2:9001"], ("127.0.0.2", 9001, False)),
    (["--view-port", "0"], ("127.0.0.1", 0, False)),
    (["--view", "--view-host", "0.0.0.0"], ("0.0.0.0", 8765, True)),
    (["--view", "0.0.0.0:9002", "--view-host", "0.0.0.0"], ("0.0.0.0", 9002, True)),
])
def test_view_flags(argv, want):
    import argparse

    from naza.view.cli import add_view_args, view_address

    p = argparse.ArgumentParser()
    add_view_args(p, walk=True)
    assert view_address(p.parse_args(argv)) == want


@pytest.mark.parametrize(("argv", "match"), [
    (["--view", "0.0.0.0:9000"], "0.0.0.0 is not a loopback address"),
    (["--view", "10.1.2.3:80"], "10.1.2.3 is not a loopback address"),
    (["--view", "127.0.0.1:9000", "--view-host", "0.0.0.0"], "name different hosts"),
    (["--view", "x"], "numeric port"),
    (["--view-port", "70000"], "0..65535, got 70000"),
])
def test_view_flags_refused(argv, match):
    import argparse

    from naza.view.cli import add_view_args, view_address

    p = argparse.ArgumentParser()
    add_view_args(p, walk=True)
    with pytest.raises(ViewError, match=match):
        view_address(p.parse_args(argv))


def test_live_stream_sends_the_rows_a_late_page_missed_and_ends(tmp_path):
    src = LiveSource(SceneSpec(ROBOT, "tripod"), history_rows=50)
    framer = src.framer
    feet = np.tile(ROBOT.leg.neutral_pose(), (ROBOT.n_legs, 1))
    zeros = np.zeros((ROBOT.n_legs, ROBOT.leg.n_actuators))

    def publish(t: float) -> None:
        body = np.array([0.1 * t, 0, 1.4, 0, 0, 0])
        src.publish(framer.frame(t, body, body, feet, feet, zeros, np.ones(ROBOT.n_legs)),
                    framer.series_row(t, body, body, zeros, np.ones(ROBOT.n_legs)))

    with ViewServer(src, "127.0.0.1", 0) as server:
        for k in range(60):                 # more than the history keeps: memory stays bounded
            publish(0.01 * k)
        series = json.loads(_get(server.url + "api/series")[2])
        assert len(series["rows"]) == 50 and series["seq"] == 60
        assert series["rows"][-1][0] == pytest.approx(0.59)
        for k in range(60, 63):             # published while the page builds its scene
            publish(0.01 * k)
        with urllib.request.urlopen(server.url + f"api/stream?after={series['seq']}", timeout=10) as r:
            event = []
            for raw in r:
                line = raw.decode().rstrip("\n")
                if line == "" and event:
                    break
                event.append(line)
            assert event[0] == "event: frame"
            msg = json.loads(event[1][len("data: "):])
            assert msg["frame"]["seq"] == 63 and [row[0] for row in msg["rows"]] == pytest.approx([0.60, 0.61, 0.62])
            src.end("finished")
            rest = r.read().decode()
        assert "event: end" in rest and '"finished"' in rest


def test_replay_scene_from_the_summary_scenario_or_the_default_robot(tmp_path):
    from naza.view.cli import replay_scene

    run = tmp_path / "run"
    write_run_dir(str(run), ROBOT, duration_s=0.1)
    spec, note = replay_scene(load_run(str(run)), load_scenario, None)
    assert note == "" and spec.name == "tripod" and spec.robot.leg.thrust_limit_n == ROBOT.leg.thrust_limit_n
    uneven, _ = replay_scene(load_run(str(run)), load_scenario, "uneven")
    assert uneven.terrain["kind"] == "heightfield" and len(uneven.terrain["heights_m"]) > 2
    summary = json.loads((run / "summary.json").read_text())
    summary.update(scenario="not-a-scenario", payload_kg=123.0, force_limit_n=999.0)
    (run / "summary.json").write_text(json.dumps(summary))
    spec, note = replay_scene(load_run(str(run)), load_scenario, None)
    assert "'not-a-scenario' of summary.json not found" in note and "default robot" in note
    assert spec.robot.payload_kg == 123.0 and spec.robot.leg.thrust_limit_n == 999.0
    with pytest.raises(ConfigError, match="no scenario .not-a-scenario-either."):
        replay_scene(load_run(str(run)), load_scenario, "not-a-scenario-either")
