"""The distributed robot behind its sensors (``realistic`` profile) walks the in-process trajectory.

The plant node wraps its PyBullet plant in :class:`robot.sensing.SensingPlant` as ``naza walk``
does in process (encoders, load cells, IMU, latencies, cylinder lag; the host on the estimate,
the gait adapting to the ground), with the same seed; the leg controllers reset on the start's
reading and predict over the thrust delay as in process. JSON round-trips floats exactly and every
node runs the in-process arithmetic on the same numbers, so the tolerance is 0.0, as for the
ideal profile (tests/test_comms_robot_lockstep.py): any difference is a bug.

Processes: a free loopback port, scouting off; ``run_distributed`` stops every process it
started by its own handle, also on failure.
"""

from __future__ import annotations

import os

import numpy as np

from comms.distributed import default_spec, run_distributed
from naza.wiring import run_reference, spec_from_scenario, with_sensors
from robot.sensors import SensorConfig
from robot.trace import trace_difference


def test_the_in_process_reference_is_naza_walks_run_behind_the_sensors() -> None:
    """``run_reference`` of a realistic scenario's spec is the trace ``naza walk`` (``WalkRun``) steps."""
    from sim.scenario import load_scenario
    from sim.walk import WalkRun

    sc = load_scenario("tripod").with_overrides(duration_s=0.03, sensors="realistic")
    ref, _ = run_reference(spec_from_scenario(sc))
    walk = WalkRun(sc)
    try:
        walk.run.run(sc.duration_s)
        arrays = walk.run.trace.arrays()
    finally:
        walk.close()
    diff = trace_difference(ref, arrays)
    assert len(ref["t_s"]) == len(arrays["t_s"]) == 60
    assert diff == dict.fromkeys(diff, 0.0)


def test_distributed_processes_walk_the_in_process_trajectory_behind_the_realistic_sensors() -> None:
    # 0.1 s standing, then the first 0.1 s of a tripod walk (the gait's adaptation runs while walking)
    ideal = default_spec(duration_s=0.2, walk_at_s=0.1)
    spec = with_sensors(ideal, SensorConfig.preset("realistic", seed=3))
    ref, _ = run_reference(spec)
    res = run_distributed(spec, legs_per_process=3, robot=f"sens{os.getpid()}")
    diff = trace_difference(ref, res.trace)
    st = res.stats
    print(f"\n{len(ref['t_s'])} ticks behind the realistic sensors: RTF {st['rtf']:.3f}, barrier median "
          f"{st['barrier_median_us']:.0f} us, estimation {st['estimation']}, max difference {max(diff.values())}")
    assert len(res.trace["t_s"]) == len(ref["t_s"]) == 400
    assert diff == dict.fromkeys(diff, 0.0)
    assert st["misses"] == [0] * 6 and st["safe_stop"] is None
    # the sensors were in the loop: the plant reports its estimator's errors, and the thrusts are not the
    # ideal run's (the cylinders' lag and the encoders' resolution alone move them by newtons)
    assert st["sensors"] == "realistic" and st["estimation"]["height_mm_max"] > 0.0
    ideal_ref, _ = run_reference(ideal)
    assert float(np.max(np.abs(ideal_ref["thrust_n"] - ref["thrust_n"]))) > 1.0
