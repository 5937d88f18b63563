"""The naza command: its contract (flags, JSON keys, CSV columns) and its errors."""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from naza.cli import main

JSON_KEYS = {"delay_s", "amplitude_error", "rms_error", "max_abs_error", "force_min_n", "force_max_n",
             "rise_time_s", "overshoot_pct", "steady_state_error_pct", "mpc_solve_us_median",
             "mpc_solve_us_p99", "qp_failures"}


def test_leg_track_json_and_outputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["leg-track", "--controller", "mpc", "--signal", "sine", "--axis", "roll", "--amp", "0.05",
               "--freq", "4", "--duration", "0.5", "--json", "--out", str(tmp_path)])
    assert rc == 0
    row = json.loads(capsys.readouterr().out)
    assert JSON_KEYS <= set(row)
    assert abs(row["amplitude_error"]) < 1e-3 and row["qp_failures"] >= 0
    csvs = list(tmp_path.glob("*.csv"))
    assert len(csvs) == 1 and list(tmp_path.glob("*.png"))
    with open(csvs[0]) as fh:
        header = next(csv.reader(fh))
    for axis in ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad"):
        assert f"ref_{axis}" in header and f"act_{axis}" in header
    assert header[0] == "t_s" and "thrust_5_n" in header and "length_0_m" in header and "rate_3_mps" in header
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary[0]["case"] == row["case"]


def test_preset_rows_carry_the_papers_values(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["leg-track", "--preset", "table2", "--duration", "0.05", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 6
    m2 = next(r for r in rows if r["case"] == "table2 m=2 paper-mpc")
    assert m2["paper"]["steady_state_error_pct"] == -1.7
    assert all(JSON_KEYS <= set(r) for r in rows)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["leg-track", "--signal", "sine", "--freq", "-1"], "freq_hz must be a finite number > 0, got -1.0"),
        (["leg-track", "--signal", "sine", "--freq", "1", "--duration", "0.5"], "too short for a sine fit"),
        (["leg-track", "--signal", "sine", "--amp", "0.9", "--duration", "2"], "outside|exceeds|below|above"),
        (["leg-track", "--signal", "step", "--horizon", "2", "--control-horizon", "3"],
         r"control_horizon \(3\) must be <= prediction_horizon \(2\)"),
        (["leg-track", "--signal", "sine", "--payload-kg", "-5"], "payload_kg must be >= 0"),
    ],
)
def test_bad_input_is_a_clear_error(argv: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    import re

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("naza leg-track: error:") and re.search(match, err), err


def test_unknown_choice_is_refused() -> None:
    with pytest.raises(SystemExit) as exc:
        main(["leg-track", "--controller", "lqr"])
    assert exc.value.code == 2


def test_console_script_help() -> None:
    out = subprocess.run([sys.executable, "-m", "naza.cli", "leg-track", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "--step-velocity" in out and "(m/s)" in out


ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("argv", [["walk", "--list"], ["stand", "--help"], ["leg-track", "--help"],
                                  ["status", "--help"]])
def test_no_pybullet_banner_in_the_terminal(argv: list[str]) -> None:
    """Every command imports PyBullet (the parser knows its plants); its C build banner is filtered out."""
    import os

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "naza.cli", *argv], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip()
    assert "pybullet build time" not in proc.stdout and "pybullet build time" not in proc.stderr


def test_the_banner_filter_keeps_everything_else(capfd: pytest.CaptureFixture[str]) -> None:
    """What else is written to descriptors 1 and 2 during the quiet import reaches them, in order."""
    import os

    from sim._quiet import _without_banner

    with _without_banner():
        os.write(1, b"out line\npybullet build time: Jan  1 2025\n")
        os.write(2, b"pybullet build time: Jan  1 2025\nerr line\n")
    out, err = capfd.readouterr()
    assert out == "out line\n" and err == "err line\n"


def _every_parser(parser: argparse.ArgumentParser, path: str = "naza") -> list[tuple[str, argparse.ArgumentParser]]:
    """The parser and, recursively, every sub-command's parser, with the command line that reaches it."""
    found = [(path, parser)]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found += _every_parser(sub, f"{path} {name}")
    return found


def test_every_help_shows_each_default_once() -> None:
    """No "(default: None)", and no option whose help names its default twice, on any sub-command."""
    from naza.cli import build_parser

    parsers = _every_parser(build_parser())
    assert {"naza walk", "naza stand", "naza leg-track", "naza status", "naza monitor", "naza node plant",
            "naza node host", "naza node leg"} <= {path for path, _ in parsers}
    for path, p in parsers:
        text = " ".join(p.format_help().split())          # line wrapping undone
        assert "(default: None)" not in text and "(default: False)" not in text, path
        formatter = p._get_formatter()
        for action in p._actions:
            if action.help in (None, argparse.SUPPRESS):
                continue
            shown = formatter._expand_help(action)
            assert shown.count("default") <= 1, f"{path} {action.option_strings}: {shown!r}"
            assert "(default: None)" not in shown, f"{path} {action.option_strings}: {shown!r}"
