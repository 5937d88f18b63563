"""The comms sub-commands register on any argparse parser, explain their units, and fail cleanly."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from comms.cli import add_monitor_parser, add_node_parser, add_status_parser, session_config_from_args
from naza.node import main as node_main
from naza.wiring import node_wiring


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="naza")
    sub = p.add_subparsers(dest="command", required=True)
    add_status_parser(sub)
    add_monitor_parser(sub)
    add_node_parser(sub, node_wiring())
    return p


@pytest.mark.parametrize("argv", [["status"], ["monitor"], ["node", "leg", "0"], ["node", "list"],
                                  ["node", "info", "plant"], ["node", "plant"], ["node", "host"],
                                  ["node", "leg", "0", "1", "--reference", "target"]])
def test_registration_sets_func(argv: list[str]) -> None:
    args = parser().parse_args(argv)
    assert callable(args.func) and args.func.__name__.startswith("main_")


def test_help_explains_units(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["status", "--help"], ["node", "leg", "--help"], ["monitor", "--help"]):
        with pytest.raises(SystemExit) as info:
            parser().parse_args(argv)
        assert info.value.code == 0
    out = capsys.readouterr().out
    assert "Units: SI" in out and "(m for x/y/z, rad for angles)" in out and "47447" in out


def test_session_arguments() -> None:
    args = parser().parse_args(["status", "--robot", "r2", "--connect", "tcp/10.0.0.2:7447",
                                "--connect", "tcp/10.0.0.3:7447"])
    conf = session_config_from_args(args)
    assert conf.connect == ("tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447") and conf.robot == "r2"
    assert conf.listen_endpoints == ("tcp/127.0.0.1:0",)
    default = session_config_from_args(parser().parse_args(["node", "list"]))
    assert default.connect == ("tcp/127.0.0.1:7447",)


def test_node_module_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert node_main(["list", "--connect", "http/127.0.0.1:1"]) == 2
    assert "connect endpoint 'http/127.0.0.1:1' must start with one of tcp/" in capsys.readouterr().err
    assert node_main(["leg", "0", "--robot", "a/b"]) == 2
    assert "robot name 'a/b' contains '/'" in capsys.readouterr().err
    assert node_main(["list", "--mode", "client", "--connect", "tcp/127.0.0.1:9", "--timeout", "0.1"]) == 2
    assert "cannot open a zenoh client session" in capsys.readouterr().err


def test_python_dash_m_comms_node_help() -> None:
    proc = subprocess.run([sys.executable, "-m", "naza.node", "leg", "--help"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and "--reference {target,sine,topic}" in proc.stdout


def test_robot_node_argument_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert node_main(["leg", "0", "1", "--reference", "sine"]) == 2
    assert "--reference sine runs one leg node; got indices [0, 1]" in capsys.readouterr().err
    assert node_main(["leg", "0", "--reference", "target", "--name", "x"]) == 2
    assert "--name is for --reference sine/topic" in capsys.readouterr().err
    assert node_main(["host", "--udp", "nowhere"]) == 2
    assert "--udp must be HOST:PORT with a port in 1..65535, or 'off', got 'nowhere'" in capsys.readouterr().err


def test_plant_timing_flags(capsys: pytest.CaptureFixture[str]) -> None:
    from comms.cli import timing_config

    det = timing_config("deterministic", None, 5.0)
    assert det.timing == "deterministic" and det.watchdog_s == 5.0 and det.tick_wait_s == 5.0
    rt = timing_config("realtime", 0.2, None, leg_loss="hold")
    assert rt.realtime and rt.deadline_s == 0.2 and rt.leg_loss == "hold"
    assert timing_config("realtime", None, None).deadline_s == 0.5
    args = parser().parse_args(["node", "plant"])
    assert args.timing == "deterministic" and args.deadline is None and args.watchdog is None
    assert node_main(["plant", "--deadline", "0.5"]) == 2
    assert "--deadline 0.5 applies to --timing realtime" in capsys.readouterr().err
    assert node_main(["plant", "--timing", "realtime", "--watchdog", "3"]) == 2
    assert "--watchdog 3 applies to --timing deterministic" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parser().parse_args(["node", "plant", "--timing", "fast"])
