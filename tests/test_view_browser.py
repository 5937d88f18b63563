"""The 3D view in a real browser: headless Chromium (Debian's ``chromium``) over the DevTools protocol.

The page opens, draws the robot (hidden and shown differ where it stands), moves (two screenshots
some hundred milliseconds apart differ where the legs are), loads nothing from elsewhere and
logs no error; the replay scrubs to a time and shows the recorded pose. Without Chromium these
tests skip, naming it (.ci/run installs it).
"""

from __future__ import annotations

import csv
import io
import os
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from legs.rotation import rpy_to_matrix
from naza.view.browser import Browser, find_chromium
from naza.view.live import LiveView
from naza.view.runs import load_run
from naza.view.scene import SceneSpec
from naza.view.server import ReplaySource, ViewServer
from robot.frames import foot_world_from_leg
from sim.scenario import load_scenario
from tests.view_rigs import motion, write_run_dir

SCENARIO = load_scenario("tripod")
ROBOT = SCENARIO.robot
WIDTH, HEIGHT = 1100, 700

pytestmark = pytest.mark.skipif(
    find_chromium() is None,
    reason="headless Chromium not found: apt-get install chromium (or set NAZA_CHROMIUM to a Chrome/Chromium "
    "executable); .ci/run installs it")


@pytest.fixture(scope="module")
def browser():
    with Browser() as b:
        yield b


def _image(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)


def _bbox(page, points, margin_px: int = 6) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1) around world points as the page projects them."""
    xy = np.array(page.evaluate(f"window.nazaView.project({[list(map(float, p)) for p in points]})"))
    x0, y0 = np.floor(xy.min(axis=0)).astype(int) - margin_px
    x1, y1 = np.ceil(xy.max(axis=0)).astype(int) + margin_px
    return max(x0, 0), max(y0, 0), min(x1, WIDTH), min(y1, HEIGHT)


def _changed(a: np.ndarray, b: np.ndarray, box: tuple[int, int, int, int]) -> float:
    """Share of the box's pixels whose colour changed by more than 24 of 255 in a channel.

    24 is above SwiftShader's antialiasing jitter between two renders of the same scene (a few
    levels) and far below the contrast of a leg against the ground (~100).
    """
    x0, y0, x1, y1 = box
    d = np.abs(a[y0:y1, x0:x1] - b[y0:y1, x0:x1]).max(axis=2)
    return float(np.mean(d > 24))


def _leg_points(page) -> list[list[float]]:
    drawn = page.evaluate("window.nazaView.drawn()")
    return [p for leg in drawn["legs"] for p in (*leg["base"], *leg["plat"], leg["wheel"])]


def _open(browser, url: str):
    page = browser.new_page(WIDTH, HEIGHT)
    page.goto(url)
    page.wait_for("window.nazaView && window.nazaView.ready && window.nazaView.shown", 30.0)
    return page


def _only_local(page, url: str) -> None:
    outside = [u for u in page.requested() if not (u.startswith(url) or u.startswith("data:")
                                                   or u == "about:blank")]
    assert outside == [], f"the page loaded from elsewhere: {outside}"


# ------------------------------------------------------------------------------------
def test_live_page_draws_the_robot_and_moves(browser):
    """A live view fed with frames of a walking motion at 25 Hz of wall time (as ``naza walk --view``)."""
    view = LiveView(SceneSpec(ROBOT, "tripod"), "127.0.0.1", 0)
    stop = threading.Event()

    def feed() -> None:                  # the frames a run would publish, simulated time = wall time
        t0 = time.monotonic()
        while not stop.is_set():
            t = np.array([time.monotonic() - t0])
            a = motion(ROBOT, t)
            f = view.source.framer
            view.source.publish(
                f.frame(t[0], a["body_pose"][0], a["body_ref"][0], a["foot_act"][0], a["foot_ref"][0],
                        a["thrust_n"][0], a["stance_w"][0], "walking"),
                f.series_row(t[0], a["body_pose"][0], a["body_ref"][0], a["thrust_n"][0], a["stance_w"][0]))
            time.sleep(0.04)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    page = None
    try:
        page = _open(browser, view.url)
        assert page.evaluate("window.nazaView.mode") == "live"
        seq0 = page.evaluate("window.nazaView.shown.seq")
        first = _image(page.screenshot())
        time.sleep(0.4)
        second = _image(page.screenshot())
        assert page.evaluate("window.nazaView.shown.seq") > seq0, "no new frame reached the page"
        box = _bbox(page, _leg_points(page))
        moved = _changed(first, second, box)
        assert moved > 0.02, f"the legs' region changed in {moved:.1%} of its pixels in 0.4 s"
        stop.set()
        feeder.join()
        time.sleep(0.3)
        shown = _image(page.screenshot())
        page.evaluate("window.nazaView.setRobotVisible(false)")
        time.sleep(0.2)
        hidden = _image(page.screenshot())
        page.evaluate("window.nazaView.setRobotVisible(true)")
        body = page.evaluate("window.nazaView.drawn()")["body"]
        robot_box = _bbox(page, [*_leg_points(page), [body[0], body[1], body[2] + 0.3]])
        drawn = _changed(shown, hidden, robot_box)
        assert drawn > 0.25, f"hiding the robot changed only {drawn:.1%} of its box"
        view.end("finished")
        page.wait_for("window.nazaView.ended === 'finished'", 10.0)
        _only_local(page, view.url)
        assert page.console_errors() == []
    finally:
        stop.set()
        view.close()
        if page is not None:
            page.call("Page.close")


def _csv_row(path: str, k: int) -> dict[str, float]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {key: float(v) for key, v in rows[k].items() if re.fullmatch(r"[-+0-9.eE]+", v or "")}


def _expected_pose(row: dict[str, float]) -> dict[str, np.ndarray]:
    """The pose a record row should show, from the robot's frames (independent of the view's code)."""
    axes = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
    body = np.array([row[f"body_{c}"] for c in axes])
    plat, base, wheel = [], [], []
    r_b = rpy_to_matrix(*body[3:])
    for i in range(ROBOT.n_legs):
        foot = np.array([row[f"leg{i}_act_{c}"] for c in axes])
        fw = foot_world_from_leg(ROBOT, i, body, foot)
        r_f = rpy_to_matrix(*fw[3:])
        plat.append(fw[:3] + ROBOT.leg.platform_joints_m() @ r_f.T)
        base.append(body[:3] + (ROBOT.hips_m()[i] + ROBOT.leg.base_joints_m() @ ROBOT.hip_rotation(i).T) @ r_b.T)
        wheel.append(fw[:3] + r_f @ [0.0, 0.0, -(ROBOT.wheel_offset_m + ROBOT.wheel_radius_m)])
    return {"body": body[:3], "body_rot": r_b, "plat": np.array(plat), "base": np.array(base),
            "wheel": np.array(wheel)}


def _check_drawn(drawn: dict, want: dict[str, np.ndarray]) -> None:
    # 1e-6 m: the frames carry the record's numbers rounded to 1e-9 m; three.js computes in doubles
    np.testing.assert_allclose(drawn["body"], want["body"], atol=1e-6)
    np.testing.assert_allclose(np.reshape(drawn["body_rot"], (3, 3)), want["body_rot"], atol=1e-6)
    np.testing.assert_allclose([leg["plat"] for leg in drawn["legs"]], want["plat"], atol=1e-6)
    np.testing.assert_allclose([leg["base"] for leg in drawn["legs"]], want["base"], atol=1e-6)
    np.testing.assert_allclose([leg["wheel"] for leg in drawn["legs"]], want["wheel"], atol=1e-6)


def _scrub(page, k: int) -> None:
    page.evaluate(f"(() => {{ const s = document.getElementById('scrub'); s.value = '{k}'; "
                  "s.dispatchEvent(new Event('input')); })()")
    page.wait_for(f"window.nazaView.shown.i === {k}", 10.0)


def test_replay_scrubs_to_a_time_and_shows_the_recorded_pose(browser, tmp_path):
    run = str(tmp_path / "run")
    write_run_dir(run, ROBOT, duration_s=3.0)
    src = ReplaySource(SceneSpec(ROBOT, "tripod"), load_run(run))
    with ViewServer(src, "127.0.0.1", 0) as server:
        page = _open(browser, server.url)
        try:
            assert page.evaluate("window.nazaView.mode") == "replay"
            for k in (137, 431, 0):
                _scrub(page, k)
                row = _csv_row(os.path.join(run, "walk.csv"), k)
                assert page.evaluate("document.getElementById('tlabel').textContent") == f"{row['t_s']:.3f} s"
                _check_drawn(page.evaluate("window.nazaView.drawn()"), _expected_pose(row))
            # the arrow keys step one sample
            page.call("Input.dispatchKeyEvent", {"type": "keyDown", "key": "ArrowRight", "code": "ArrowRight",
                                                 "windowsVirtualKeyCode": 39})
            page.call("Input.dispatchKeyEvent", {"type": "keyUp", "key": "ArrowRight", "code": "ArrowRight",
                                                 "windowsVirtualKeyCode": 39})
            page.wait_for("window.nazaView.shown.i === 1", 10.0)
            # play moves on, pause holds
            page.evaluate("document.getElementById('play').click()")
            page.wait_for("window.nazaView.shown.i > 20", 10.0)
            page.evaluate("document.getElementById('play').click()")
            page.wait_for("window.nazaView.shown.i === Number(document.getElementById('scrub').value)", 10.0)
            held = page.evaluate("window.nazaView.shown.i")
            time.sleep(0.3)
            assert page.evaluate("window.nazaView.shown.i") == held
            _only_local(page, server.url)
            assert page.console_errors() == []
        finally:
            page.call("Page.close")


@pytest.mark.slow
def test_naza_walk_view_end_to_end(browser, tmp_path):
    """A real ``naza walk --view``: the page follows the simulation; its run directory replays."""
    out = str(tmp_path / "walk")
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    proc = subprocess.Popen([sys.executable, "-m", "naza.cli", "walk", "tripod", "--duration", "3.0", "--view",
                             "--view-port", "0", "--no-zenoh", "--udp", "off", "--no-progress", "--out", out],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    page = None
    try:
        url = None
        deadline = time.monotonic() + 300
        while url is None and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            m = re.search(r"live view on (http://127\.0\.0\.1:\d+/)", line)
            url = m.group(1) if m else None
        assert url, "naza walk --view printed no address"
        page = _open(browser, url)
        t_first = page.evaluate("window.nazaView.shown.t")
        page.wait_for(f"window.nazaView.shown.t > {t_first} + 0.05", 240.0)   # the simulation goes on
        page.wait_for("window.nazaView.shown.t > 1.3", 300.0)                  # legs 0, 2, 4 mid-swing
        first = _image(page.screenshot())
        t_a = page.evaluate("window.nazaView.shown.t")
        # the walk lasts 3.0 s: a fast machine may be well past 1.3 s by now, still 0.4 s short of the end
        assert t_a + 0.4 < 3.0, f"the page showed t = {t_a} s, too near the end of the 3.0 s walk"
        # the page draws what the simulation reached: wait for 0.4 s of it, however slowly the machine runs
        # it (the swing feet, a quarter into their 3 s arch, move ~7 cm forward and ~2 cm up)
        page.wait_for(f"window.nazaView.shown.t > {t_a} + 0.4", 300.0)
        time.sleep(0.1)
        second = _image(page.screenshot())
        box = _bbox(page, _leg_points(page))
        moved = _changed(first, second, box)
        assert moved > 0.01, f"the legs' region changed in {moved:.1%} of its pixels over 0.4 s of simulated time"
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
        page.wait_for("window.nazaView.ended !== null", 10.0)
        _only_local(page, url)
        assert page.console_errors() == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if page is not None:
            page.call("Page.close")
    # the run it wrote replays: scrub to a sample and compare with its CSV
    src = ReplaySource(SceneSpec(ROBOT, "tripod"), load_run(out))
    with ViewServer(src, "127.0.0.1", 0) as server:
        page = _open(browser, server.url)
        try:
            k = len(src.record) // 2
            _scrub(page, k)
            _check_drawn(page.evaluate("window.nazaView.drawn()"), _expected_pose(_csv_row(f"{out}/walk.csv", k)))
            assert page.console_errors() == []
        finally:
            page.call("Page.close")


def test_naza_view_screenshot_writes_the_page_at_a_time(tmp_path, capsys):
    """``naza view RUN_DIR --at S --screenshot PNG`` (the README's and docs/view.md's command)."""
    from naza.cli import main

    run = str(tmp_path / "run")
    write_run_dir(run, ROBOT, duration_s=2.0)
    png = str(tmp_path / "view.png")
    assert main(["view", run, "--at", "1.5", "--screenshot", png, "--size", "900x600"]) == 0
    assert "t = 1.500 s" in capsys.readouterr().err
    img = _image(open(png, "rb").read())
    assert img.shape == (600, 900, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200        # a drawn scene, not a blank page
