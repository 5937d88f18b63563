"""The run directory of `naza walk`: the CSV streamed chunk by chunk, the MCAP log, the summary, load_run.

One short walk (0.6 s, walking from t = 0) is run once as the command runs it and read back: the
MCAP's channels, counts, schemas and values against the CSV's; the figures and the CSV written
chunk by chunk against a one-pass computation over the whole trace (the run keeps it for that).
The command itself, interrupted and failing, is tested in test_interrupt.py.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

SHORT = ('name = "short"\ndescription = "a short walk"\nduration_s = 0.6\n[robot]\npayload_kg = 100.0\n'
         '[[timeline]]\nt_s = 0.0\naction = "walk"\nvx_mps = 0.05\n')
DURATION_S = 0.6
DT_S = 0.0005
EVERY = 10                      # record.csv_every's default
ROWS = math.ceil(round(DURATION_S / DT_S) / EVERY)
N_LEGS = 6

# the CSV prints 6 significant digits (.6g) for poses and 5 for thrusts (.5g), 4 for stance weights:
# a value read back is within half a unit of its last digit, 5e-6 / 5e-5 / 5e-4 of itself
POSE_RTOL, THRUST_RTOL, WEIGHT_RTOL = 5e-6, 5e-5, 5e-4
TINY = 1e-12                    # absolute floor for values printed as 0 or near it


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    """The short walk run once as ``naza walk`` runs it (the MCAP log as a tick sink), its trace kept."""
    from naza.record import WALK_MCAP, WalkMcap
    from sim.scenario import load_scenario
    from sim.walk import run_walk

    d = tmp_path_factory.mktemp("rec")
    (d / "short.toml").write_text(SHORT)
    out = d / "out"
    out.mkdir()
    sc = load_scenario(str(d / "short.toml"))
    mcap = WalkMcap(str(out / WALK_MCAP), sc.robot, sc.record.csv_every)
    metrics, walk = run_walk(sc, out_dir=str(out), sinks=[mcap], keep_trace=True)
    return out, sc, metrics, walk


@pytest.fixture(scope="module")
def walk_dir(recorded: tuple) -> Path:
    return recorded[0]


@pytest.fixture(scope="module")
def mcap_messages(walk_dir: Path) -> dict:
    from naza.record import read_mcap

    return read_mcap(str(walk_dir / "walk.mcap"))


def test_run_directory_holds_every_file_and_a_complete_summary(walk_dir: Path) -> None:
    names = {p.name for p in walk_dir.iterdir()}
    assert {"walk.csv", "walk.mcap", "summary.json", "per_leg.csv", "scenario.toml", "path.png", "attitude.png",
            "forces.png", "foot_leg0.png"} <= names
    s = json.loads((walk_dir / "summary.json").read_text())
    assert s["complete"] is True and s["reason"] == "finished"
    assert s["t_reached_s"] == pytest.approx(DURATION_S, abs=DT_S / 2)
    assert s["duration_planned_s"] == DURATION_S and s["duration_s"] == pytest.approx(DURATION_S)


def test_load_run_reads_the_rows_and_the_scenario(walk_dir: Path) -> None:
    from naza.record import load_run

    run = load_run(str(walk_dir))
    assert run.complete and run.mcap_path is not None and run.scenario_path is not None
    assert run.t_s.shape == (ROWS,)
    np.testing.assert_allclose(np.diff(run.t_s), EVERY * DT_S, atol=1e-4)   # t_s printed to 0.1 ms
    a = run.trace
    assert a["body_pose"].shape == (ROWS, 6) and a["foot_act"].shape == (ROWS, N_LEGS, 6)
    assert a["thrust_n"].shape == (ROWS, N_LEGS, 6) and a["stance_w"].shape == (ROWS, N_LEGS)
    assert set(a["mode"]) <= {"standing", "walking"} and "walking" in set(a["mode"])
    sc = run.scenario()
    assert sc.name == "short" and sc.robot.payload_kg == 100.0 and sc.duration_s == DURATION_S


def _kinds() -> dict[str, str]:
    k = {"naza/naza/body/state": "body_state", "naza/naza/gait/phase": "gait_phase",
         "naza/naza/host/cmd": "host_cmd"}
    for i in range(N_LEGS):
        k[f"naza/naza/leg/{i}/status"] = "leg_status"
        k[f"naza/naza/leg/{i}/cmd"] = "leg_cmd"
    return k


def test_mcap_channels_schemas_and_counts(walk_dir: Path) -> None:
    from mcap.reader import make_reader

    from comms.schema import MESSAGES
    from naza.record import TF_SCHEMA, json_schema

    kinds = _kinds()
    with open(walk_dir / "walk.mcap", "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(kinds) | {"naza/naza/tf"}
        counts = summary.statistics.channel_message_counts
        for topic, ch in channels.items():
            assert counts[ch.id] == ROWS, topic
            assert ch.message_encoding == "json"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema"
            if topic == "naza/naza/tf":
                assert schema.name == TF_SCHEMA
            else:
                assert schema.name == MESSAGES[kinds[topic]].schema
                assert json.loads(schema.data) == json_schema(MESSAGES[kinds[topic]])
        # simulated time: the first message at t = 0, the last at the last recorded tick
        assert summary.statistics.message_start_time == 0
        assert summary.statistics.message_end_time == round((ROWS - 1) * EVERY * DT_S * 1e9)


def test_mcap_messages_are_the_zenoh_payloads_and_equal_the_csv(walk_dir: Path, mcap_messages: dict) -> None:
    from comms.schema import decode
    from naza.record import load_run

    run = load_run(str(walk_dir))
    a = run.trace
    kinds = _kinds()
    for topic, kind in kinds.items():
        msgs = mcap_messages[topic]
        t_log = np.array([ns for ns, _ in msgs]) * 1e-9
        np.testing.assert_allclose(t_log, run.t_s, atol=5e-5)    # CSV t_s has 4 decimals
        for ns, m in msgs:
            fields = decode(kind, json.dumps(m).encode())        # the strict Zenoh decoder accepts each
            assert round(fields["t_s"] * 1e9) == ns
    body = np.array([m["pose"] for _, m in mcap_messages["naza/naza/body/state"]])
    np.testing.assert_allclose(body, a["body_pose"], rtol=POSE_RTOL, atol=TINY)
    twist = np.array([m["twist"] for _, m in mcap_messages["naza/naza/body/state"]])
    np.testing.assert_allclose(twist, a["body_twist"], rtol=POSE_RTOL, atol=TINY)
    host = [m for _, m in mcap_messages["naza/naza/host/cmd"]]
    np.testing.assert_allclose([m["body_ref"] for m in host], a["body_ref"], rtol=POSE_RTOL, atol=TINY)
    np.testing.assert_allclose(np.array([m["foot_ref"] for m in host]).reshape(ROWS, N_LEGS, 6), a["foot_ref"],
                               rtol=POSE_RTOL, atol=TINY)
    np.testing.assert_allclose([m["stance_w"] for m in host], a["stance_w"], rtol=WEIGHT_RTOL, atol=TINY)
    assert [m["mode"] for m in host] == list(a["mode"])
    for i in range(N_LEGS):
        cmd = [m for _, m in mcap_messages[f"naza/naza/leg/{i}/cmd"]]
        np.testing.assert_allclose([m["thrust_n"] for m in cmd], a["thrust_n"][:, i], rtol=THRUST_RTOL, atol=TINY)
        assert [m["status"] for m in cmd] == list(a["status"][:, i])
        status = [m for _, m in mcap_messages[f"naza/naza/leg/{i}/status"]]
        np.testing.assert_allclose([m["thrust_n"] for m in status], a["thrust_n"][:, i], rtol=THRUST_RTOL,
                                   atol=TINY)
    gait = [m for _, m in mcap_messages["naza/naza/gait/phase"]]
    assert {m["gait"] for m in gait} == {"tripod"}
    swing = np.array([m["in_swing"] for m in gait])
    assert swing.any()                       # a tripod walk swings legs within 0.6 s
    assert (a["stance_w"] <= 0.0).any() and swing[a["stance_w"] <= 0.0].all()   # a leg off the ground swings
    tripods = {(True, False) * 3, (False, True) * 3, (False,) * 6}
    assert {tuple(r) for r in swing} <= tripods           # legs 0, 2, 4 or 1, 3, 5 together
    tf = [m["transforms"] for _, m in mcap_messages["naza/naza/tf"]]
    assert [t["child_frame_id"] for t in tf[0]][:4] == ["body", "leg0", "foot0", "foot0_ref"]
    xyz = np.array([[t[0]["translation"][k] for k in "xyz"] for t in tf])
    np.testing.assert_allclose(xyz, a["body_pose"][:, :3], rtol=POSE_RTOL, atol=TINY)
    foot = np.array([[t[2]["translation"][k] for k in "xyz"] for t in tf])
    np.testing.assert_allclose(foot, a["foot_act"][:, 0, :3], rtol=POSE_RTOL, atol=TINY)


def test_streamed_figures_and_csv_equal_a_one_pass_over_the_whole_trace(recorded: tuple, tmp_path: Path) -> None:
    """The run kept its trace: figures fed chunk by chunk (and in odd chunks) = one pass; the CSV too."""
    from robot.trace import write_trace_csv
    from sim.walk_metrics import WalkMetrics, trace_metrics

    out, sc, metrics, walk = recorded
    a = walk.run.trace.arrays()
    whole = trace_metrics(sc, a, walk.fell_at_s, walk.run.wall_s, DT_S)
    odd = WalkMetrics(sc, DT_S)
    n = len(a["t_s"])
    for s in range(0, n, 137):
        odd.add({k: (v[s:s + 137] if k != "closure_m" else (v if s == 0 else v[:0])) for k, v in a.items()})
    for other in (odd.result(walk.fell_at_s, walk.run.wall_s), metrics):
        for k, v in whole.items():
            if k == "rtf":
                continue                    # the streamed run's own wall time
            # sums add the ticks one after the other: the same bits however the trace is chunked
            assert other[k] == v or (isinstance(v, float) and math.isnan(v) and math.isnan(other[k])), k
    assert whole["swing_rms_mm"] > 0 and whole["stance_periods"] > 0
    write_trace_csv(a, str(tmp_path / "whole.csv"), EVERY, walk.run.trace.status)
    assert (tmp_path / "whole.csv").read_bytes() == (out / "walk.csv").read_bytes()


def test_load_run_names_the_missing_file(tmp_path: Path, walk_dir: Path) -> None:
    import shutil

    from naza.record import RunDirError, load_run

    with pytest.raises(RunDirError, match="no such run directory"):
        load_run(str(tmp_path / "nowhere"))
    d = tmp_path / "partial"
    d.mkdir()
    with pytest.raises(RunDirError, match=r"missing walk\.csv and summary\.json"):
        load_run(str(d))
    shutil.copy(walk_dir / "walk.csv", d / "walk.csv")
    with pytest.raises(RunDirError, match=r"partial: missing summary\.json"):
        load_run(str(d))
    (d / "summary.json").write_text("{not json")
    with pytest.raises(RunDirError, match=r"summary\.json: not readable as JSON"):
        load_run(str(d))
    (d / "summary.json").write_text("{}")
    (d / "walk.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(RunDirError, match=r"walk\.csv: not a trace CSV"):
        load_run(str(d))


def test_a_row_cut_short_is_dropped(tmp_path: Path, walk_dir: Path) -> None:
    """What a killed run may leave: a last row cut mid-write."""
    from robot.trace import read_trace_csv

    text = (walk_dir / "walk.csv").read_text()
    (tmp_path / "cut.csv").write_text(text[: len(text) - 40])
    a = read_trace_csv(str(tmp_path / "cut.csv"))
    assert a["t_s"].shape == (ROWS - 1,)


def test_plot_copy_stays_bounded() -> None:
    from sim.walk import PlotSeries

    ps = PlotSeries(every=10, max_rows=100)
    n_legs = 2
    for c in range(40):          # 40 chunks of 500 ticks: 2000 rows at every 10th tick
        t = (np.arange(500) + 500 * c) * DT_S
        ps.add({"t_s": t, "body_pose": np.zeros((500, 6)), "body_ref": np.zeros((500, 6)),
                "foot_ref": np.zeros((500, n_legs, 6)), "foot_act": np.zeros((500, n_legs, 6)),
                "thrust_n": np.zeros((500, n_legs, 6))})
        assert ps.arrays()["t_s"].size <= 100
    a = ps.arrays()
    assert ps.every == 320 and np.all(a["tick"] % ps.every == 0)   # 10 doubled five times: 2000 rows -> 63
    assert a["tick"][0] == 0 and a["tick"][-1] == 19_840             # the whole run, evenly


def test_leg_track_writes_an_mcap_per_case_equal_to_its_csv(tmp_path: Path) -> None:
    import csv

    from comms.schema import decode
    from naza.cli import main
    from naza.record import read_mcap

    assert main(["leg-track", "--controller", "mpc", "--signal", "sine", "--axis", "roll", "--amp", "0.05",
                 "--freq", "4", "--duration", "0.5", "--no-progress", "--out", str(tmp_path)]) == 0
    (mcap,) = tmp_path.glob("*.mcap")
    with open(mcap.with_suffix(".csv")) as fh:
        rows = list(csv.DictReader(fh))
    log = read_mcap(str(mcap))
    assert set(log) == {"naza/naza/leg/0/status", "naza/naza/leg/0/ref", "naza/naza/leg/0/cmd", "naza/naza/tf"}
    assert {len(v) for v in log.values()} == {len(rows)} and len(rows) == 1000
    t = np.array([float(r["t_s"]) for r in rows])
    for topic, kind in (("naza/naza/leg/0/status", "leg_status"), ("naza/naza/leg/0/ref", "leg_ref"),
                        ("naza/naza/leg/0/cmd", "leg_cmd")):
        np.testing.assert_allclose([ns * 1e-9 for ns, _ in log[topic]], t, atol=5e-7)   # CSV t_s: 6 decimals
        for _, m in log[topic][::97]:
            decode(kind, json.dumps(m).encode())
    # the CSV prints 9 significant digits
    thrust = np.array([[float(r[f"thrust_{j}_n"]) for j in range(6)] for r in rows])
    np.testing.assert_allclose([m["thrust_n"] for _, m in log["naza/naza/leg/0/cmd"]], thrust, rtol=5e-9, atol=1e-9)
    lengths = np.array([[float(r[f"length_{j}_m"]) for j in range(6)] for r in rows])
    np.testing.assert_allclose([m["lengths_m"] for _, m in log["naza/naza/leg/0/status"]], lengths, rtol=5e-9)
    ref = np.array([[float(r[f"ref_{c}"]) for c in ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")]
                    for r in rows])
    np.testing.assert_allclose([m["pose"] for _, m in log["naza/naza/leg/0/ref"]], ref, rtol=5e-9, atol=1e-12)
    act_x = np.array([float(r["act_x_m"]) for r in rows])
    np.testing.assert_allclose([m["transforms"][0]["translation"]["x"] for _, m in log["naza/naza/tf"]], act_x,
                               rtol=5e-9)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary[0]["complete"] is True and summary[0]["t_reached_s"] == pytest.approx(0.5)


def test_a_whole_trace_gives_the_same_body_and_commands_as_the_live_log(recorded: tuple, mcap_messages: dict,
                                                                        tmp_path: Path) -> None:
    """``naza walk --distributed`` logs its plant's trace at the end: the same messages where the trace has them."""
    from naza.record import read_mcap, write_trace_mcap

    _, sc, _, walk = recorded
    a = walk.run.trace.arrays()
    a["status"] = np.asarray(walk.run.trace.status, dtype=str)
    log = read_mcap(write_trace_mcap(a, str(tmp_path / "trace.mcap"), sc.robot, EVERY))
    assert set(log) == {"naza/naza/body/state", "naza/naza/tf"} | {f"naza/naza/leg/{i}/cmd" for i in range(N_LEGS)}
    for topic in log:
        assert log[topic] == mcap_messages[topic], topic        # same ticks, same payloads, same stamps


def test_progress_shows_simulated_time_rtf_and_time_left() -> None:
    import time

    from sim.run_control import SimProgress, format_wall

    bar = SimProgress(10.0, "tripod", every_s=0.05)
    try:
        time.sleep(0.05)
        bar.update(1.0)
        time.sleep(0.05)
        bar.update(2.0)
        text = bar._bar.desc
    finally:
        bar.close()
    assert text.startswith("tripod 2.00/10.00 s simulated, RTF ") and text.endswith(" left")
    rtf = float(text.split("RTF ")[1].split(",")[0])
    assert 1.0 < rtf < 1000.0                  # 1 s simulated per ~0.05 s of wall time here: far above 1
    assert format_wall(3725.0) == "1:02:05" and format_wall(65.0) == "1:05" and format_wall(math.nan) == "?"
