"""Every `naza ...` example of the README runs and succeeds (output paths go to a tmp dir).

A `naza walk` example runs its scenario cut to 1 s of simulated time (the full scenarios take
minutes at the robot's real-time factor; the README's results quote them), with its embedded
Zenoh peer on a free loopback port instead of the default 7447 another run may hold.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_commands() -> list[str]:
    """Lines of the README's sh blocks that call naza (comments dropped, `pip ... &&` prefix dropped)."""
    text = README.read_text()
    cmds = []
    for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            line = line.split("#", 1)[0].strip()
            if "&&" in line:
                line = line.split("&&", 1)[1].strip()
            if line.startswith("naza "):
                cmds.append(line)
    return cmds


def test_readme_has_examples() -> None:
    cmds = readme_commands()
    assert cmds[0] == "naza walk"  # the quick start's main job
    assert len(cmds) >= 5


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(set(readme_commands())))
def test_readme_command_runs(command: str, tmp_path: Path) -> None:
    argv = shlex.split(command)[1:]
    argv = [str(tmp_path / "out") if a.startswith("runs/") else a for a in argv]
    if argv[0] == "walk" and "--list" not in argv:
        from comms.session import free_tcp_endpoint

        argv = [a for a in argv]
        if "--duration" in argv:
            k = argv.index("--duration")
            del argv[k:k + 2]
        argv += ["--duration", "1", "--listen", free_tcp_endpoint()]
    proc = subprocess.run([sys.executable, "-m", "naza.cli", *argv, "--no-progress"], capture_output=True,
                          text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip()


def test_bench_runs_briefly() -> None:
    pytest.importorskip("cvxpy")
    bench = Path(__file__).resolve().parents[1] / "bench" / "leg_mpc.py"
    proc = subprocess.run([sys.executable, str(bench), "--cycles", "200", "--cvxpy-cycles", "40", "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json

    out = json.loads(proc.stdout)
    assert {"median_us", "p99_us", "cvxpy_median_us", "ratio"} <= set(out) and out["ratio"] > 0
