"""Sweep files: cases built and validated up front, bad files refused by case and key (no simulation)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from naza.cli import main
from naza.sweep.spec import SweepError, dump_toml, list_sweeps, load_sweep, parse_sweep
from sim.scenario import list_scenarios, load_scenario, parse_scenario, scenario_path

SHORT = {"name": "t", "scenario": "tripod", "duration_s": 0.3, "set": {"timeline.0.t_s": 0.1}}


def sweep(**extra: object) -> dict:
    return {**SHORT, **extra}


def test_grid_and_cases_build_every_combination_in_order() -> None:
    spec = parse_sweep(sweep(grid={"robot.payload_kg": [0.0, 200.0], "scenario": ["tripod", "ripple"]},
                             case=[{"scenario": "wave", "robot": {"payload_kg": 50.0}}]))
    assert spec.parameters == ("robot.payload_kg", "scenario")
    assert [c.params for c in spec.cases] == [
        {"robot.payload_kg": 0.0, "scenario": "tripod"}, {"robot.payload_kg": 0.0, "scenario": "ripple"},
        {"robot.payload_kg": 200.0, "scenario": "tripod"}, {"robot.payload_kg": 200.0, "scenario": "ripple"},
        {"scenario": "wave", "robot.payload_kg": 50.0}]
    assert [c.id for c in spec.cases] == ["000", "001", "002", "003", "004"]
    # each case's text is the full scenario the loader accepts, with the swept values in it
    for case in spec.cases:
        sc = parse_scenario(tomllib.loads(case.scenario_toml))
        assert sc.robot.payload_kg == case.params["robot.payload_kg"]
        assert sc.gait.gait == case.params["scenario"]
        assert sc.duration_s == 0.3 and sc.steps[0].t_s == 0.1


def test_linked_values_set_several_keys_together() -> None:
    spec = parse_sweep(sweep(grid={"scenario": [{"scenario": "tripod", "duration_s": 0.4},
                                                {"scenario": "wave", "duration_s": 0.6}]}))
    assert [(c.params, c.duration_s) for c in spec.cases] == [({"scenario": "tripod"}, 0.4),
                                                               ({"scenario": "wave"}, 0.6)]
    # a duration given on the command line overrides every case's
    spec = parse_sweep(sweep(grid={"scenario": [{"scenario": "tripod", "duration_s": 0.4}]}), duration_s=0.2)
    assert spec.cases[0].duration_s == 0.2


def test_timeline_and_nested_keys() -> None:
    spec = parse_sweep(sweep(grid={"timeline.0.vx_mps": [0.02, 0.04], "robot.leg.thrust_limit_n": [900.0]}))
    scs = [parse_scenario(tomllib.loads(c.scenario_toml)) for c in spec.cases]
    assert [s.steps[0].number("vx_mps") for s in scs] == [0.02, 0.04]
    assert all(s.robot.leg.thrust_limit_n == 900.0 for s in scs)


@pytest.mark.parametrize("data, match", [
    (sweep(grid={"robot.payload_kg": [0.0, 500.0]}),
     r"case 001 \(robot.payload_kg=500\).*payload_kg must be in \[0, 400.0\] kg, got 500"),
    (sweep(grid={"robot.paylod_kg": [0.0]}), r"case 000 \(robot.paylod_kg=0\).*unknown.*paylod_kg"),
    (sweep(grid={"robot.leg.thrust_limit_n": [-1.0]}), r"case 000 .*thrust_limit_n.*-1"),
    (sweep(grid={"gait.gait": ["trot"]}), r"case 000 \(gait.gait=trot\).*gait.*trot"),
    (sweep(grid={"timeline.3.vx_mps": [0.1]}), r"case 000 .*'timeline.3.vx_mps'.*index 3 is out of range.*1 entries"),
    (sweep(grid={"timeline.x.vx_mps": [0.1]}), r"'timeline.x.vx_mps'.*index it by number"),
    (sweep(grid={"robot.payload_kg.x": [1.0]}), r"'robot.payload_kg.x': robot.payload_kg is the value"),
    (sweep(grid={"payload_kg": [1.0]}), r"case 000 \(payload_kg=1\).*unknown keys \['payload_kg'\]; known keys"),
    (sweep(grid={"duration_s": [0.0]}), r"case 000 \(duration_s=0\).*duration_s must be .*> 0, got 0"),
    (sweep(grid={"scenario": ["no-such"]}), r"case 000 \(scenario=no-such\).*no scenario"),
    (sweep(grid={"robot.payload_kg": 100.0}), r"grid 'robot.payload_kg' must be a non-empty array"),
    (sweep(grid={"robot.payload_kg": []}), r"grid 'robot.payload_kg' must be a non-empty array"),
    (sweep(grid={"robot.payload_kg": [1.0, 1.0]}), r"grid 'robot.payload_kg' repeats a value"),
    (sweep(grid={"scenario": [{"duration_s": 1.0}]}), r"grid 'scenario': a table value .* must set 'scenario'"),
    (sweep(grid={"robot.payload_kg": [1.0]}, plot={"x": ["gait.gait"]}), r"plot.x 'gait.gait' is not a swept"),
    (sweep(grid={"robot.payload_kg": [1.0]}, plot={"colour": 1}), r"unknown \[plot\] keys \['colour'\]"),
    (sweep(grid={"robot.payload_kg": [1.0]}, grids={}), r"unknown keys \['grids'\]"),
    (sweep(), r"nothing to sweep"),
    ({"name": "t", "grid": {"robot.payload_kg": [1.0]}}, r"scenario \(the base scenario.*\) is required"),
    (sweep(case=[{}]), r"\[\[case\]\] entry 0 is empty"),
    (sweep(grid={"robot.payload_kg": [1.0]}, case=[{"robot.payload_kg": 1.0}]),
     r"case 001 .*same scenario as case 000"),
])
def test_bad_sweeps_are_refused_naming_the_case_and_the_key(data: dict, match: str) -> None:
    with pytest.raises(SweepError, match=match):
        parse_sweep(data, "bad.toml")


def test_timeline_past_the_duration_is_refused_before_anything_runs() -> None:
    data = {"name": "t", "scenario": "tripod", "duration_s": 0.3, "grid": {"robot.payload_kg": [0.0]}}
    with pytest.raises(SweepError, match=r"case 000 .*timeline action 'walk' at t_s = 0.5 is not before the end"):
        parse_sweep(data, "bad.toml")


def test_cli_refuses_a_bad_sweep_file_without_a_traceback(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\nscenario = "tripod"\n[grid]\n"robot.payload_kg" = [0.0, 450.0]\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "case 001 (robot.payload_kg=450)" in err and "payload_kg must be in [0, 400.0] kg" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()              # nothing ran, nothing was written


def test_relative_base_scenario_is_read_beside_the_sweep_file(tmp_path: Path) -> None:
    text = scenario_path("ripple").read_text().replace('name = "ripple"', 'name = "mine"')
    (tmp_path / "mine.toml").write_text(text)
    (tmp_path / "s.toml").write_text('scenario = "mine.toml"\n[grid]\n"robot.payload_kg" = [10.0]\n')
    spec = load_sweep(tmp_path / "s.toml")
    assert parse_scenario(tomllib.loads(spec.cases[0].scenario_toml)).name == "mine"
    assert spec.name == "s"


@pytest.mark.parametrize("name", list_scenarios())
def test_every_shipped_scenario_writes_back_to_the_same_toml(name: str) -> None:
    data = tomllib.loads(scenario_path(name).read_text())
    text = dump_toml(data)
    assert tomllib.loads(text) == data
    assert parse_scenario(tomllib.loads(text)).duration_s == load_scenario(name).duration_s


def test_dump_toml_quotes_keys_and_strings() -> None:
    data = {"a b": "x \"q\" \\ é", "t": {"k.1": [1, 2.5, True], "in": [{"u": 1}]}, "arr": [{"v": 1.0}, {"v": 2.0}]}
    assert tomllib.loads(dump_toml(data)) == data


def test_the_shipped_payload_capacity_sweep() -> None:
    assert "payload-capacity" in list_sweeps()
    spec = load_sweep("payload-capacity")
    payloads = sorted({c.params["robot.payload_kg"] for c in spec.cases})
    assert len(payloads) >= 5 and payloads[0] == 0.0 and payloads[-1] == 400.0
    assert {c.params["scenario"] for c in spec.cases} == {"tripod", "ripple", "wave"}
    assert len(spec.cases) == 3 * len(payloads)
    for case in spec.cases:
        sc = parse_scenario(tomllib.loads(case.scenario_toml))
        assert sc.world.terrain.kind == "flat"
        assert sc.gait.gait == case.params["scenario"] == sc.steps[0].args["gait"]
        # the stand, the ramp to speed and one whole gait cycle after it
        cycle_s = sc.gait.arch.duration_s / (1.0 - {"tripod": 1 / 2, "ripple": 2 / 3, "wave": 5 / 6}[sc.gait.gait])
        assert sc.duration_s >= sc.steps[0].t_s + sc.gait.planner.twist_ramp_s + cycle_s


def test_dry_run_lists_the_cases(capsys: pytest.CaptureFixture) -> None:
    assert main(["sweep", "payload-capacity", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "15 cases, all valid" in out and "robot.payload_kg=400 scenario=wave  [24 s]" in out


def test_extra_limits_are_checked() -> None:
    spec = parse_sweep(sweep(grid={"robot.payload_kg": [1.0]}, limits={"force_max_n": [700.0, 1000]}))
    assert spec.extra_limits == {"force_max_n": (700.0, 1000.0)}
    with pytest.raises(SweepError, match=r"limits.force_max_n must be a finite number or an array of them, got 'x'"):
        parse_sweep(sweep(grid={"robot.payload_kg": [1.0]}, limits={"force_max_n": "x"}), "bad.toml")


def test_limits_table_finds_the_largest_value_under_each_limit() -> None:
    """Figures on a line f = 300 + 2 x (N per kg): under 1500 N up to the last case; 700 N crossed at 200 kg."""
    from naza.sweep.results import limits_rows
    from naza.sweep.run import CaseRecord

    spec = parse_sweep(sweep(grid={"robot.payload_kg": [0.0, 100.0, 300.0, 400.0]}, limits={"force_max_n": 700.0}))
    records = [CaseRecord(id=c.id, params=c.params, digest=c.digest, status="ok",
                          metrics={"force_max_n": 300.0 + 2.0 * c.params["robot.payload_kg"], "force_limit_n": 1500.0})
               for c in spec.cases]
    from naza.sweep.results import table_rows

    rows = limits_rows(spec, table_rows(spec, records))
    own, paper = rows
    assert own["limit_from"] == "force_limit_n" and own["largest_under_limit"] == 400.0
    assert own["margin"] == pytest.approx(1500.0 - 1100.0)
    assert own["fit_crossing"] == pytest.approx(600.0) and own["fit_crossing_where"] == "beyond"
    assert paper["limit"] == 700.0 and paper["largest_under_limit"] == 100.0 and paper["margin"] == pytest.approx(200.0)
    assert paper["fit_crossing"] == pytest.approx(200.0) and paper["fit_crossing_where"] == "within"
    assert own["not_under_at"] == [] and paper["not_under_at"] == [300.0, 400.0]
    # a case that fell or reached the limit (saturated) is not under it, and is left out of the fit
    records[2].status = "fell"
    records[3].metrics["force_max_n"] = 1500.0
    own = limits_rows(spec, table_rows(spec, records))[0]
    assert own["largest_under_limit"] == 100.0 and own["not_under_at"] == [300.0, 400.0]
    assert own["fit_crossing"] == pytest.approx(600.0)          # the line through the cases at 0 and 100 kg
    # a lower limit's fit runs through every unsaturated case, above that limit too
    paper = limits_rows(spec, table_rows(spec, records))[1]
    assert paper["largest_under_limit"] == 100.0 and paper["fit_crossing"] == pytest.approx(200.0)


def test_case_fraction_reads_the_walks_progress_bar(tmp_path: Path) -> None:
    from tqdm import tqdm

    from naza.sweep.run import case_fraction

    assert case_fraction(tmp_path) is None                     # no log yet
    with open(tmp_path / "walk.log", "w") as fh:
        bar = tqdm(total=4000, unit="tick", desc="robot", file=fh, mininterval=0)
        bar.update(1000)
        bar.update(500)
        bar.refresh()                                          # what its next timed display writes
        fh.flush()
        assert case_fraction(tmp_path) == pytest.approx(1500 / 4000)
        bar.close()


def test_case_fraction_reads_naza_walks_own_progress_line(tmp_path: Path) -> None:
    import contextlib
    import time

    from naza.sweep.run import case_fraction
    from sim.run_control import SimProgress

    with open(tmp_path / "walk.log", "w") as fh, contextlib.redirect_stderr(fh):
        progress = SimProgress(4.0, desc="tripod")
        time.sleep(0.6)                                        # past the bar's 0.5 s display interval
        progress.update(1.5)
        fh.flush()
        assert case_fraction(tmp_path) == pytest.approx(1.5 / 4.0)
        progress.close()
