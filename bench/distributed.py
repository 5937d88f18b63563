"""Benchmark: the distributed robot runtime on this machine (loopback, scouting off).

One command, one table:

* the default scenario (no payload, stand 0.2 s, tripod walk) in process (``RobotRun.step``) and
  distributed (a plant, a host and leg processes, ``comms.distributed.run_distributed``), for each
  leg grouping of ``--legs-per-process`` (6: the six legs in one process; 3: two processes):
  real-time factor of each and their ratio, the barrier latency per tick (from the plant's first
  message of the tick to having every command: median, p99), the whole tick, lockstep misses,
  the maximum difference between the two trajectories (body pose and twist, feet, thrusts,
  contacts: 0.0 is bit for bit);
* ``--baseline DIR``: the same runs of the code in ``DIR`` (a ``git worktree`` of the commit
  before a change, running its own ``bench/distributed.py --json``), alternated with this code's
  runs and printed side by side;
* ``--messages group,leg``: this code once with one readings, targets and commands message per
  leg process and tick (``group``, what ``naza walk --distributed`` runs) and once with one per
  leg (``leg``, row ``this/leg``), alternated in the same sitting;
* ``--hog N``: every run again with N busy processes (``while True: pass``) competing for the
  cores: the deterministic lockstep must still give the in-process trajectory (difference 0.0);
* the stage table (from a run of this code of its own, row ``+stages``, since the marks cost a
  few us each; ``--no-stages`` skips it): where a tick's time goes, from the per-tick marks every
  node keeps (:mod:`comms.stage_log`): plant state out, transit to the host, the host's decode /
  step / encode / puts, transit to the legs, each leg's wait, control step, encode and put,
  transit back, the plant's decode and wake-up, and the plant's tick outside the barrier (read,
  checks, apply and advance, traces); wall clock, and where one thread ran the stage its CPU
  clock too;
* the ticks whose readings were resent (slower than ``LockstepConfig.resend_s``) and when;
* ``--round-trip N``: N bare loopback round trips between this process and an echo process
  (lockstep publishers, direct callbacks): the floor of the barrier's three hand-overs;
* ``--codec-work``: the CPU time of each node's message work in one grouped tick (build, encode,
  decode, unpack; hot loop, no network), this code's and ``--baseline``'s;
* ``--kill-drill N``: N times, two stand-alone leg node processes (``naza node leg I --reference
  sine``) in lockstep with a plant node of numpy leg plants; one is killed (SIGKILL) and the time
  until the plant's safe stop through liveliness is measured (median, max; target < 100 ms);
* with ``--soak-s S``: the status topics (body state, gait phase, six leg status) published at
  ``--rate`` Hz of wall time for S seconds by one session and received by another: delivered
  rate per topic against the configured rate, and messages lost (gaps in the sequence that
  each message's ``t_s`` carries). ``--soak-s 300`` is the 5-minute soak.

    python bench/distributed.py [--seconds 0.5] [--legs-per-process 6,3] [--baseline DIR] [--hog 2]
                                [--messages group,leg] [--timing deterministic|realtime] [--deadline 0.5]
                                [--no-stages] [--codec-work] [--round-trip 2000] [--kill-drill 3]
                                [--soak-s 10] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

try:
    from bench import stage_timing as st
    from bench import zenoh_round_trip
except ImportError:  # run as a script without the project root on the path
    import stage_timing as st  # type: ignore[no-redef]
    import zenoh_round_trip  # type: ignore[no-redef]


def bench_run(seconds: float, legs_per_process: int, progress: bool, timing: str = "deterministic",
              deadline_s: float = 0.5, stage_dir: str | None = None, group_messages: bool = True) -> dict[str, Any]:
    """In-process and distributed runs of the default scenario; their figures (``timing``: the plant's barrier)."""
    from comms.distributed import default_spec, run_distributed
    from naza.wiring import run_reference
    from robot.trace import trace_difference

    spec = default_spec(duration_s=seconds)
    ref, ref_wall = run_reference(spec, progress=progress)
    res = run_distributed(spec, legs_per_process=legs_per_process, timing=timing, deadline_s=deadline_s,
                          progress=progress, stage_log_dir=stage_dir, group_messages=group_messages)
    diff = trace_difference(ref, res.trace)
    st_ = res.stats
    misses = int(sum(st_["misses"])) + int(st_["host_misses"])
    out = {
        "sim_s": st_["sim_s"], "ticks": st_["ticks"], "legs_per_process": legs_per_process, "timing": timing,
        "tick_wait_s": st_["tick_wait_s"],
        "processes": 2 + math.ceil(spec.robot.n_legs / legs_per_process),
        "rtf_in_process": st_["sim_s"] / ref_wall, "rtf_distributed": st_["rtf"],
        "barrier_median_us": st_["barrier_median_us"], "barrier_p99_us": st_["barrier_p99_us"],
        "tick_median_us": st_["tick_median_us"], "tick_p99_us": st_["tick_p99_us"],
        "lockstep_misses": misses, "misses_per_min": misses / (st_["wall_s"] / 60.0),
        "resends": int(sum(st_["resends"])) + int(st_["host_resends"]),
        "resend_events": st_.get("resend_events", []),
        "startup_s": res.wall_s - st_["wall_s"], "max_difference": max(diff.values()), "difference": diff,
    }
    if stage_dir is not None:
        out["stages"] = stage_summary(stage_dir, spec.robot.n_legs, legs_per_process)
    return out


# ------------------------------------------------------------------------------------
# where the barrier's time goes
WARMUP_TICKS = 50
"""Ticks left out of the stage figures (first links, first solver calls)."""


def _next(values: np.ndarray, ticks: np.ndarray) -> np.ndarray:
    """``values`` of the tick after each of ``ticks`` (NaN for the last, or where ticks are not consecutive)."""
    out = np.full(values.shape, np.nan)
    follows = np.diff(ticks) == 1
    out[:-1][follows] = values[1:][follows]
    return out


def stage_summary(stage_dir: str | Path, n_legs: int, legs_per_process: int) -> dict[str, Any]:
    """Median and p90 (us) of every stage of a tick, from the marks of every node of a run."""
    from comms.processes import leg_groups
    from comms.stage_log import CPU_SUFFIX, load_stage_logs, mark_array

    marks = load_stage_logs(stage_dir)
    ticks = np.array(sorted(marks.get("plant.begin", {})))[WARMUP_TICKS:]
    if ticks.size == 0:
        return {}

    def m(name: str) -> np.ndarray:
        return mark_array(marks, name, ticks)

    legs = range(n_legs)
    per_leg = {name: np.array([m(f"leg{i}.{name}") for i in legs])
               for name in ("sensors_rx", "target_rx", "start", "stepped", "encoded", "sent")}
    p_rx = np.array([m(f"plant.leg{i}_rx") for i in legs])
    p_in = np.array([m(f"plant.leg{i}_in") for i in legs])
    begin, encoded, state_sent = m("plant.begin"), m("plant.encoded"), m("plant.state_sent")
    sent, wake = m("plant.sent"), m("plant.wake")
    h = {name: m(f"host.{name}") for name in ("rx", "in", "stepped", "first_sent", "sent")}
    host_in_plant = m("plant.host_in")
    last_in = np.fmax(np.nanmax(p_in, axis=0), host_in_plant)
    ready = np.fmax(per_leg["target_rx"], per_leg["sensors_rx"])
    groups = leg_groups(n_legs, legs_per_process)
    group_span = np.array([np.nanmax(per_leg["sent"][g], axis=0) - np.nanmin(per_leg["start"][g], axis=0)
                           for g in groups])
    stages: list[tuple[str, np.ndarray]] = [
        ("plant: encode the plant state and the readings", encoded - begin),
        ("plant: put the plant state", state_sent - encoded),
        ("transit plant -> host (from the start of the put)", h["rx"] - encoded),
        ("host: decode the plant state", h["in"] - h["rx"]),
        ("host: step (supervisor, host, gait)", h["stepped"] - h["in"]),
        ("host: encode and put leg 0's target", h["first_sent"] - h["stepped"]),
        ("host: encode and put every target and host_cmd", h["sent"] - h["stepped"]),
        ("plant: put the readings", sent - state_sent),
        ("transit host -> leg 0's target", per_leg["target_rx"][0] - h["first_sent"]),
        ("leg: wait (decode, legs before it)", (per_leg["start"] - ready).ravel()),
        ("leg: control step (one leg)", (per_leg["stepped"] - per_leg["start"]).ravel()),
        ("leg: encode the command", (per_leg["encoded"] - per_leg["stepped"]).ravel()),
        ("leg: put the command", (per_leg["sent"] - per_leg["encoded"]).ravel()),
        ("leg process: first start to last put", group_span.ravel()),
        ("transit leg -> plant", (p_rx - per_leg["sent"]).ravel()),
        ("plant: decode a command", (p_in - p_rx).ravel()),
        ("plant: wake-up after the last answer", wake - last_in),
        ("plant tick: read the plant (before the exchange)", begin - m("plant.tick")),
        ("plant tick: check and count the answers", m("plant.out") - wake),
        ("plant tick: apply, advance (physics), record", m("plant.advanced") - m("plant.out")),
        ("plant tick: into the traces", m("plant.recorded") - m("plant.advanced")),
        ("plant tick: between ticks (the runner's loop)", _next(m("plant.tick"), ticks) - m("plant.recorded")),
        ("plant tick: whole (start to start of the next)", _next(m("plant.tick"), ticks) - m("plant.tick")),
    ]
    timeline: list[tuple[str, np.ndarray]] = [
        ("host has the plant state", h["rx"] - encoded),
        ("host has sent every target", h["sent"] - encoded),
        ("last leg command put", np.nanmax(per_leg["sent"], axis=0) - encoded),
        ("plant has every answer decoded", last_in - encoded),
        ("plant awake: barrier over", wake - encoded),
    ]

    # the same stages on the CPU clock of the thread that ran them (only those within one thread:
    # a callback's decode, step, encode and put; the plant's stepping thread), load-independent
    def c(name: str) -> np.ndarray:
        return mark_array(marks, name + CPU_SUFFIX, ticks)

    def cl(name: str) -> np.ndarray:
        return np.array([c(f"leg{i}.{name}") for i in legs])

    p_rx_c = np.array([c(f"plant.leg{i}_rx") for i in legs])
    p_in_c = np.array([c(f"plant.leg{i}_in") for i in legs])
    cpu: dict[str, np.ndarray] = {
        "plant: encode the plant state and the readings": c("plant.encoded") - c("plant.begin"),
        "plant: put the plant state": c("plant.state_sent") - c("plant.encoded"),
        "host: decode the plant state": c("host.in") - c("host.rx"),
        "host: step (supervisor, host, gait)": c("host.stepped") - c("host.in"),
        "host: encode and put leg 0's target": c("host.first_sent") - c("host.stepped"),
        "host: encode and put every target and host_cmd": c("host.sent") - c("host.stepped"),
        "plant: put the readings": c("plant.sent") - c("plant.state_sent"),
        "leg: control step (one leg)": (cl("stepped") - cl("start")).ravel(),
        "leg: encode the command": (cl("encoded") - cl("stepped")).ravel(),
        "leg: put the command": (cl("sent") - cl("encoded")).ravel(),
        "plant: decode a command": (p_in_c - p_rx_c).ravel(),
        "plant tick: read the plant (before the exchange)": c("plant.begin") - c("plant.tick"),
        "plant tick: check and count the answers": c("plant.out") - c("plant.wake"),
        "plant tick: apply, advance (physics), record": c("plant.advanced") - c("plant.out"),
        "plant tick: into the traces": c("plant.recorded") - c("plant.advanced"),
        "plant tick: between ticks (the runner's loop)": _next(c("plant.tick"), ticks) - c("plant.recorded"),
        "plant tick: whole (start to start of the next)": _next(c("plant.tick"), ticks) - c("plant.tick"),
    }

    def fig(v: np.ndarray, name: str = "") -> dict[str, float]:
        v = v[np.isfinite(v)] * 1e6
        if v.size == 0:
            return {"median_us": math.nan, "p90_us": math.nan, "cpu_median_us": math.nan}
        out = {"median_us": float(np.median(v)), "p90_us": float(np.percentile(v, 90))}
        w = cpu.get(name)
        w = w[np.isfinite(w)] * 1e6 if w is not None else np.zeros(0)
        out["cpu_median_us"] = float(np.median(w)) if w.size else math.nan
        return out

    return {"ticks": int(ticks.size), "stages": {k: fig(v, k) for k, v in stages},
            "timeline": {k: fig(v) for k, v in timeline}}


# ------------------------------------------------------------------------------------
# the messaging work of one grouped tick, node by node (CPU clock, no network)
def codec_work(repeats: int = 2000, legs_per_process: int = 6) -> dict[str, Any]:
    """CPU time (median us) of each node's message work in one grouped tick: build, encode, decode, unpack.

    Only the ``comms`` functions every commit of the grouped lockstep has (``comms.wire.codec`` and
    :mod:`comms.messages`), so the same function measures a baseline's tree (``PYTHONPATH``) too. A
    hot loop: on a loaded machine each of these costs more (cold caches), in the same proportion.
    """
    from comms.messages import (
        group_cmd_message,
        group_sensors_message,
        host_cmd_message,
        host_step_from_message,
        leg_cmd_message,
        leg_sensors_of_group,
        legs_target_message,
        sensors_from_message,
        targets_from_legs_message,
    )
    from comms.wire import codec
    from legs.interfaces import LegReference, LegSensors
    from robot.tick import HostStep, WheelCommand

    rng = np.random.default_rng(0)
    n = 6
    group = list(range(legs_per_process))
    sensors = [LegSensors(0.1235, 0.8 + 0.1 * rng.random(6), rng.normal(size=6) * 0.01) for _ in range(n)]
    hold = [rng.normal(size=6) * 1000.0 for _ in range(n)]
    refs = tuple(LegReference(rng.normal(size=6) * 0.1, rng.normal(size=6) * 0.01, None, rng.normal(size=6) * 100.0)
                 for _ in range(n))
    step = HostStep(refs, WheelCommand(("locked",) * n, (0.0,) * n), "walking", rng.normal(size=6) * 0.1,
                    rng.random(n))

    class Cmd:
        def __init__(self) -> None:
            self.thrust_n, self.solve_time_us, self.ok, self.status = rng.normal(size=6) * 1000.0, 41.5, True, "solved"

    cmds = [Cmd() for _ in group]
    state_fields = {"t_s": 0.1235, "tick": 247, "contacts": [True] * n, "body_pose": rng.normal(size=6),
                    "body_twist": rng.normal(size=6), "wheel_loads_n": [float(v) for v in 1300.0 + rng.random(n)],
                    "legs_answering": [True] * n, "fault": ""}
    ps, gs, lt, hc, gc = (codec(k) for k in ("plant_state", "group_sensors", "legs_target", "host_cmd", "group_cmd"))
    state_p = ps.encode(state_fields)
    sens_p = gs.encode(group_sensors_message(247, group, sensors, hold))
    tgt_p = lt.encode(legs_target_message(247, 0.1235, refs))
    hc_p = hc.encode(host_cmd_message(247, 0.1235, step))
    answers = [(i, leg_cmd_message(247, 0.1235, c)) for i, c in zip(group, cmds, strict=True)]
    gc_p = gc.encode(group_cmd_message(247, 0.1235, answers))

    def plant_send() -> None:
        ps.encode(state_fields)
        gs.encode(group_sensors_message(247, group, sensors, hold))

    def host() -> None:
        ps.decode(state_p)
        lt.encode(legs_target_message(247, 0.1235, refs))
        hc.encode(host_cmd_message(247, 0.1235, step))

    def legs() -> None:
        msg = gs.decode(sens_p)
        targets_from_legs_message(lt.decode(tgt_p), group)
        for j in range(len(group)):
            sensors_from_message(leg_sensors_of_group(msg, j, 6))
        commands = [(i, leg_cmd_message(247, 0.1235, c)) for i, c in zip(group, cmds, strict=True)]
        gc.encode(group_cmd_message(247, 0.1235, commands))

    def plant_receive() -> None:
        m = gc.decode(gc_p)
        np.array(m["thrust_n"], dtype=float).reshape(len(group), 6)
        host_step_from_message(hc.decode(hc_p), n)

    out: dict[str, Any] = {"bytes": {"plant_state": len(state_p), "group_sensors": len(sens_p),
                                     "legs_target": len(tgt_p), "host_cmd": len(hc_p), "group_cmd": len(gc_p)}}
    for name, fn in (("plant: encode the state and the readings", plant_send),
                     ("host: decode the state, build and encode the targets and host_cmd", host),
                     (f"leg process ({len(group)} legs): decode both, unpack, build and encode the commands", legs),
                     ("plant: decode the commands and host_cmd, unpack", plant_receive)):
        times = []
        for _ in range(repeats):
            t0 = time.thread_time()
            fn()
            times.append(time.thread_time() - t0)
        out[name] = float(np.median(times[repeats // 10:])) * 1e6
    out["sum"] = sum(v for k, v in out.items() if k != "bytes")
    return out


def baseline_codec_work(root: Path, legs_per_process: int) -> dict[str, Any]:
    """:func:`codec_work` on the ``comms`` of the tree at ``root`` (this function, that tree's imports)."""
    argv = [sys.executable, str(Path(__file__).resolve()), "--codec-work", "--no-run", "--json",
            "--legs-per-process", str(legs_per_process)]
    return _json_of(argv, root, "the codec work")["codec_work"]


def _json_of(argv: list[str], root: Path, what: str) -> dict[str, Any]:
    """The JSON that ``argv`` prints, run in and on the tree at ``root`` (``PYTHONPATH``)."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run(argv, cwd=root, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{what} in {root} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return json.loads(out.stdout)


# ------------------------------------------------------------------------------------
# load, baseline
@contextmanager
def cpu_hogs(n: int) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``n`` busy processes for the duration of the block, each stopped by its own handle."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def baseline_run(root: Path, seconds: float, legs_per_process: int, timing: str, deadline_s: float) -> dict[str, Any]:
    """The same runs by the code in ``root`` (its own ``bench/distributed.py --json``)."""
    argv = [sys.executable, str(root / "bench" / "distributed.py"), "--json", "--seconds", repr(seconds),
            "--legs-per-process", str(legs_per_process), "--soak-s", "0", "--timing", timing,
            "--deadline", repr(deadline_s)]
    return _json_of(argv, root, "the baseline bench")["run"]


# ------------------------------------------------------------------------------------
# a killed leg process, noticed through liveliness
def kill_drill(repeats: int, n_ticks: int = 200) -> dict[str, Any]:
    """Kill one of two stand-alone leg node processes, ``repeats`` times: time to the plant's safe stop (ms)."""
    latencies = [_kill_once(f"drill{r}", n_ticks) for r in range(repeats)]
    return {"repeats": repeats, "latency_ms": latencies, "median_ms": float(np.median(latencies)),
            "max_ms": float(np.max(latencies))}


def _kill_once(robot: str, n_ticks: int) -> float:
    from comms.keys import Keys
    from comms.lockstep import LegPlantsRobot, LockstepConfig, SafeStop
    from comms.plant_node import PlantNode
    from comms.session import SessionConfig, free_tcp_endpoint, open_session
    from legs.config import LegConfig
    from sim.leg_plant import NumpyLegPlant

    cfg = LegConfig()
    ep = free_tcp_endpoint()
    stops: list[SafeStop] = []
    killed: list[float] = []
    with tempfile.TemporaryDirectory(prefix="naza-drill-") as tmp, \
            open_session(SessionConfig.listening_on(ep, robot=robot)) as session:
        plant = PlantNode(session, LegPlantsRobot([NumpyLegPlant(cfg) for _ in range(2)], [cfg.neutral_pose()] * 2),
                          Keys(robot), LockstepConfig(), on_safe_stop=stops.append)
        logs = [open(Path(tmp) / f"leg{i}.log", "wb") for i in range(2)]  # noqa: SIM115 - closed below
        procs = [subprocess.Popen([sys.executable, "-m", "naza.node", "leg", str(i), "--connect", ep, "--robot",
                                   robot, "--reference", "sine", "--amp", "0.01"], stdout=subprocess.DEVNULL,
                                  stderr=logs[i]) for i in range(2)]

        def on_tick(tick: int) -> None:
            if tick == n_ticks + 10:
                killed.append(time.perf_counter())
                procs[1].kill()  # SIGKILL: no goodbye

        try:
            plant.wait_for_legs(60.0)
            plant.run(n_ticks)
            plant.run(n_ticks, on_tick)  # the tick after the kill waits until liveliness stops the plant
        finally:
            plant.close()
            for p in procs:
                if p.poll() is None:
                    p.terminate()
            for p in procs:
                try:
                    p.wait(10.0)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            for fh in logs:
                fh.close()
    if not stops or not killed or "liveliness" not in stops[0].reason:
        raise RuntimeError(f"kill drill {robot}: no liveliness stop ({[s.reason for s in stops]})")
    return (stops[0].detected_s - killed[0]) * 1e3


def bench_soak(soak_s: float, rate_hz: float, progress: bool) -> dict[str, Any]:
    """Status topics at ``rate_hz`` (wall clock) for ``soak_s`` seconds between two sessions."""
    from comms.keys import Keys
    from comms.schema import decode
    from comms.session import SessionConfig, free_tcp_endpoint, open_session
    from comms.status import StatusPublisher

    keys = Keys("soak")
    n_legs = 6
    ep = free_tcp_endpoint()
    received: dict[str, list[int]] = {}
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:
        key = str(sample.key_expr)
        kind = keys.parse(key).kind  # type: ignore[union-attr]
        msg = decode(kind, sample.payload.to_bytes())
        with lock:
            received.setdefault(key, []).append(round(msg["t_s"] * rate_hz))

    with open_session(SessionConfig.listening_on(ep, robot=keys.robot)) as sub_s, \
            open_session(SessionConfig.connecting_to(ep, robot=keys.robot)) as pub_s:
        sub = sub_s.declare_subscriber(keys.everything, on_sample)
        pub = StatusPublisher(pub_s, keys, n_legs, rate_hz)
        while not pub._body.matching_status.matching:  # noqa: SLF001 - wait for the route before counting
            time.sleep(0.01)
        n = int(round(soak_s * rate_hz))
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, unit="msg", desc="soak", mininterval=0.5, file=sys.stderr)
        t0 = time.perf_counter()
        zeros = [0.0] * 6
        for k in range(n):
            target = t0 + k / rate_hz
            now = time.perf_counter()
            if target > now:
                time.sleep(target - now)
            t_s = k / rate_hz
            legs = [{"t_s": t_s, "leg": i, "lengths_m": [1.0] * 6, "rates_mps": zeros, "thrust_n": zeros,
                     "tracking_error_m": 0.0, "solve_us": 0.0, "mpc_status": "solved", "deadline_misses": 0,
                     "qp_failures": 0} for i in range(n_legs)]
            pub.publish(t_s, body={"t_s": t_s, "pose": zeros, "twist": zeros, "mode": "walking"},
                        gait={"t_s": t_s, "gait": "tripod", "phase": 0.5, "in_swing": [False] * n_legs},
                        legs=legs, force=True)
            if bar is not None and k % 100 == 99:
                bar.update(100)
        wall = time.perf_counter() - t0
        time.sleep(0.5)  # the last messages in flight
        if bar is not None:
            bar.close()
        pub.close()
        sub.undeclare()
    topics = {}
    for key, seqs in sorted(received.items()):
        got = set(seqs)
        topics[key] = {"received": len(seqs), "lost": n - len(got & set(range(n))),
                       "duplicates": len(seqs) - len(got), "rate_hz": len(seqs) / wall}
    missing = [k for k in [keys.body_state, keys.gait_phase, *[keys.leg_status(i) for i in range(n_legs)]]
               if k not in topics]
    for key in missing:
        topics[key] = {"received": 0, "lost": n, "duplicates": 0, "rate_hz": 0.0}
    return {"soak_s": wall, "configured_hz": rate_hz, "sent_per_topic": n, "topics": topics,
            "lost_total": sum(t["lost"] for t in topics.values())}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the tables (or JSON)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=0.5, help="simulated time of the scenario (s)")
    p.add_argument("--legs-per-process", default="6,3",
                   help="legs per leg process, one grouping or a comma list (6: one leg process, 3: two, 1: six)")
    p.add_argument("--baseline", type=Path, default=None,
                   help="a worktree of the commit before the change: its runs side by side with this code's")
    p.add_argument("--hog", type=int, default=0, help="also run every case with this many busy processes")
    p.add_argument("--timing", choices=("deterministic", "realtime"), default="deterministic",
                   help="the plant's barrier: wait for every command, or a wall-clock deadline per tick")
    p.add_argument("--deadline", type=float, default=0.5, help="--timing realtime: the deadline (s of wall time)")
    p.add_argument("--kill-drill", type=int, default=0, help="repetitions of the killed-leg drill (0: skip)")
    p.add_argument("--soak-s", type=float, default=0.0, help="status soak duration (s of wall time; 0: skip)")
    p.add_argument("--rate", type=float, default=100.0, help="status rate of the soak (Hz)")
    p.add_argument("--messages", type=_message_modes, default=["group"], metavar="group,leg",
                   help="this code's message layout, one or both: group (one readings, targets and commands message "
                   "per leg process, as naza walk --distributed runs) and leg (one of each per leg)")
    p.add_argument("--no-stages", dest="stages", action="store_false",
                   help="skip the stage-logged run of this code that gives the stage table")
    p.add_argument("--round-trip", type=int, default=0,
                   help="bare loopback round trips to an echo process, the barrier's floor per hop pair (0: skip)")
    p.add_argument("--codec-work", action="store_true",
                   help="the CPU time of each node's message work in one grouped tick (and the baseline's)")
    p.add_argument("--no-run", action="store_true", help="skip the robot runs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    groupings = _groupings(args.legs_per_process)
    if args.hog < 0:
        p.error(f"--hog must be >= 0, got {args.hog}")
    if args.baseline is not None and not (args.baseline / "bench" / "distributed.py").is_file():
        p.error(f"--baseline {args.baseline}: no bench/distributed.py there")
    out: dict[str, Any] = {"machine": st.machine()}
    progress = not args.json
    if not args.no_run:
        if args.json and args.baseline is None and args.hog == 0 and len(groupings) == 1:
            out["run"] = bench_run(args.seconds, groupings[0], False, args.timing, args.deadline)  # the baseline's form
        else:
            out["runs"] = _runs(args, groupings, progress)
    if args.round_trip > 0:
        out["round_trip"] = zenoh_round_trip.round_trip(args.round_trip)
    if args.codec_work:
        out["codec_work"] = codec_work(legs_per_process=groupings[0])
        if args.baseline is not None:
            out["codec_work_baseline"] = baseline_codec_work(args.baseline, groupings[0])
    if args.kill_drill > 0:
        out["kill_drill"] = kill_drill(args.kill_drill)
    if args.soak_s > 0:
        out["soak"] = bench_soak(args.soak_s, args.rate, progress)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(st.machine_line(out["machine"]))
    if "runs" in out:
        _print_runs(out["runs"], args)
    if "round_trip" in out:
        r = out["round_trip"]
        print(f"\nbare loopback round trip between two Python processes ({r['n']} x {r['size_bytes']} B, express, "
              f"direct callbacks): median {r['median_us']:.0f} us, p90 {r['p90_us']:.0f} us, p99 {r['p99_us']:.0f} us")
    if "codec_work" in out:
        mine, base = out["codec_work"], out.get("codec_work_baseline")
        print(f"\nmessage work of one grouped tick ({groupings[0]} legs per process; CPU clock, median us"
              + (", baseline / this)" if base else ")"))
        _table([(k, (f"{base[k]:8.1f} / " if base else "") + f"{mine[k]:8.1f}") for k in mine if k != "bytes"]
               + [(f"bytes: {k}", (f"{base['bytes'][k]} / " if base else "") + str(v))
                  for k, v in mine["bytes"].items()])
    if "kill_drill" in out:
        k = out["kill_drill"]
        print(f"\nkilled leg process -> plant safe stop through liveliness: median {k['median_ms']:.1f} ms, "
              f"max {k['max_ms']:.1f} ms over {k['repeats']} kills (target < 100 ms)")
    if "soak" in out:
        s = out["soak"]
        print(f"\nstatus soak: {s['soak_s']:.1f} s at {s['configured_hz']:g} Hz per topic, "
              f"{s['sent_per_topic']} sent per topic, lost in total: {s['lost_total']}")
        _table([(k, f"{t['rate_hz']:.2f} Hz, received {t['received']}, lost {t['lost']}, dup {t['duplicates']}")
                for k, t in s["topics"].items()])
    return 0


def _message_modes(text: str) -> list[str]:
    modes = [v.strip() for v in str(text).split(",") if v.strip()]
    if not modes or any(m not in ("group", "leg") for m in modes):
        raise argparse.ArgumentTypeError(f"--messages takes group, leg or both (comma list), got {text!r}")
    return modes


def _groupings(text: str) -> list[int]:
    try:
        out = [int(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"--legs-per-process must be integers separated by commas, got {text!r}") from None
    if not out or any(not 1 <= v <= 6 for v in out):
        raise SystemExit(f"--legs-per-process values must be in 1..6 (the robot's legs), got {text!r}")
    return out


def _runs(args: argparse.Namespace, groupings: Sequence[int], progress: bool) -> list[dict[str, Any]]:
    """Every (load, grouping) case: the baseline's run then this code's, alternated."""
    runs: list[dict[str, Any]] = []
    loads = [0, args.hog] if args.hog > 0 else [0]
    for hogs in loads:
        for lpp in groupings:
            with cpu_hogs(hogs):
                if args.baseline is not None:
                    if progress:
                        print(f"baseline ({args.baseline}): {lpp} leg(s) per process, {hogs} hog(s)", file=sys.stderr)
                    b = baseline_run(args.baseline, args.seconds, lpp, args.timing, args.deadline)
                    runs.append({"code": "baseline", "hogs": hogs, "load_1min": os.getloadavg()[0], **b})
                if progress:
                    print(f"this code: {lpp} leg(s) per process, {hogs} hog(s)", file=sys.stderr)
                for mode in args.messages:
                    # the figures without the stage log (as the baseline's: marks cost a few us each),
                    # then a run with it for the stage table (its own row, "+stages")
                    r = bench_run(args.seconds, lpp, progress, args.timing, args.deadline,
                                  group_messages=mode == "group")
                    code = "this" if mode == "group" else "this/leg"
                    runs.append({"code": code, "hogs": hogs, "load_1min": os.getloadavg()[0], **r})
                    if args.stages:
                        with tempfile.TemporaryDirectory(prefix="naza-stages-") as tmp:
                            r = bench_run(args.seconds, lpp, progress, args.timing, args.deadline, stage_dir=tmp,
                                          group_messages=mode == "group")
                        runs.append({"code": code + "+stages", "hogs": hogs, "load_1min": os.getloadavg()[0], **r})
    return runs


def _print_runs(runs: list[dict[str, Any]], args: argparse.Namespace) -> None:
    r0 = runs[0]
    print(f"scenario: default (stand 0.2 s, tripod walk), {r0['sim_s']:.2f} s = {r0['ticks']} ticks; barrier "
          f"{args.timing} (a tick waits at most {r0['tick_wait_s']:g} s)")
    print("barrier: wall time from the plant's first message of a tick to having every answer (host and legs); "
          "ratio: RTF distributed / in process (the in-process run uses one core, the processes share both)")
    head = ("code", "load", "hogs", "legs/proc", "procs", "barrier med", "barrier p99", "tick med", "RTF in-proc",
            "RTF distrib", "ratio", "misses", "resends", "max |diff|")
    rows = [head]
    for r in runs:
        rows.append((r["code"], f"{r['load_1min']:.1f}", str(r["hogs"]), str(r["legs_per_process"]),
                     str(r["processes"]),
                     f"{r['barrier_median_us'] / 1e3:.2f} ms", f"{r['barrier_p99_us'] / 1e3:.2f} ms",
                     f"{r['tick_median_us'] / 1e3:.2f} ms", f"{r['rtf_in_process']:.3f}", f"{r['rtf_distributed']:.3f}",
                     f"{r['rtf_distributed'] / r['rtf_in_process']:.2f}x", str(r["lockstep_misses"]),
                     str(r["resends"]), f"{r['max_difference']:.3g}"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    for k, row in enumerate(rows):
        print("  ".join(c.rjust(w) if i > 0 else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True))))
        if k == 0:
            print("  ".join("-" * w for w in widths))
    for r in runs:
        if r.get("resend_events"):
            ev = r["resend_events"]
            shown = ", ".join(f"tick {t} after {a * 1e3:.0f} ms" for t, a in ev[:12])
            print(f"{r['code']}, {r['legs_per_process']} leg(s) per process, {r['hogs']} hog(s): resent on "
                  f"{len({t for t, _ in ev})} tick(s) (of the first {len(ev)} resends): {shown}"
                  + (" ..." if len(ev) > 12 else ""))
    for r in runs:
        if not r["code"].startswith("this") or not r.get("stages"):
            continue
        s = r["stages"]
        print(f"\nwhere the tick goes ({r['code']}, {r['legs_per_process']} leg(s) per process, {r['hogs']} hog(s), "
              f"{s['ticks']} ticks; wall-clock median and p90, and the median on the CPU clock of the thread "
              "that ran the stage (where one thread ran it), in us)")
        _table([(k, f"{v['median_us']:8.0f}  {v['p90_us']:8.0f}  {_cpu_text(v)}") for k, v in s["stages"].items()]
               + [("-- timeline from the start of the plant state's put --", "")]
               + [(k, f"{v['median_us']:8.0f}  {v['p90_us']:8.0f}") for k, v in s["timeline"].items()])


def _cpu_text(v: dict[str, float]) -> str:
    cpu = v.get("cpu_median_us", math.nan)
    return f"cpu {cpu:6.0f}" if math.isfinite(cpu) else ""


def _table(rows: list[tuple[str, str]]) -> None:
    w = max(len(a) for a, _ in rows)
    print(f"{'figure':<{w}}  value")
    print(f"{'-' * w}  {'-' * 40}")
    for a, b in rows:
        print(f"{a:<{w}}  {b}")


if __name__ == "__main__":
    raise SystemExit(main())
