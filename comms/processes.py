"""Node processes of a local distributed run: their command lines, the legs' grouping, their handles.

:func:`comms.distributed.run_distributed` and the fault drills start the plant, host and leg nodes
as ``python -m naza.node ...`` processes (:func:`node_argv`) and stop every one by its own handle
(:class:`NodeProcesses`: SIGTERM, then SIGKILL), logs kept per node.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

NODE_MODULE = "naza.node"
"""The module whose ``python -m`` runs a node process (``naza node``: it joins the plant to its world)."""


def node_argv(role: str, endpoint: str, robot: str, spec_path: Path, extra: Sequence[str] = (),
              module: str = NODE_MODULE, secure: str | Path | None = None) -> list[str]:
    """``python -m <module> <role> ...`` for a local run (the plant listens, the others connect).

    With ``secure`` (a certificate directory, :mod:`comms.certs`) every node runs ``--secure DIR``.
    """
    link = ["--listen", endpoint] if role == "plant" else ["--connect", endpoint]
    tls = [] if secure is None else ["--secure", str(secure)]
    return [sys.executable, "-m", module, role, *extra, *link, *tls, "--robot", robot, "--spec", str(spec_path)]


def leg_groups(n_legs: int, legs_per_process: int) -> list[list[int]]:
    """Legs ``0..n_legs-1`` in consecutive groups of ``legs_per_process`` (the last may be smaller).

    Raises:
        ValueError: ``legs_per_process`` not in 1..n_legs.
    """
    if not isinstance(legs_per_process, int) or isinstance(legs_per_process, bool) or \
            not 1 <= legs_per_process <= n_legs:
        raise ValueError(f"legs_per_process must be an integer in 1..{n_legs}, got {legs_per_process!r}")
    return [list(range(s, min(s + legs_per_process, n_legs))) for s in range(0, n_legs, legs_per_process)]


@dataclass
class NodeProcess:
    """One node process and its log."""

    name: str
    """Role and legs, e.g. ``plant``, ``host``, ``legs0-1``."""
    argv: list[str]
    """Its command line."""
    proc: subprocess.Popen[bytes]
    """The handle (stopped by this handle only)."""
    log_path: Path
    """Its stderr."""
    _log: IO[bytes] = field(repr=False, default=None)  # type: ignore[assignment]

    def log_tail(self, lines: int = 15) -> str:
        """The last lines of its stderr."""
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])


class NodeProcesses:
    """Starts node processes and stops every one of them by its own handle (SIGTERM, then SIGKILL)."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = Path(log_dir)
        self.nodes: list[NodeProcess] = []

    def start(self, name: str, argv: Sequence[str], stderr_to_terminal: bool = False,
              env: Mapping[str, str] | None = None) -> NodeProcess:
        """Start one process (stderr to ``<log_dir>/<name>.log`` unless ``stderr_to_terminal``).

        ``env`` is its environment (default this process's).
        """
        path = self.log_dir / f"{name}.log"
        fh: IO[bytes] = open(path, "ab")  # noqa: SIM115 - closed in stop()
        try:
            proc = subprocess.Popen(list(argv), stdout=fh, stderr=None if stderr_to_terminal else fh,
                                    env=None if env is None else dict(env))
        except BaseException:
            fh.close()
            raise
        node = NodeProcess(name, list(argv), proc, path, fh)
        self.nodes.append(node)
        return node

    def stop(self, node: NodeProcess, timeout_s: float = 5.0) -> int | None:
        """Stop one process by its handle; return its exit code."""
        p = node.proc
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=timeout_s)
        if node._log is not None and not node._log.closed:
            node._log.close()
        return p.returncode

    def stop_all(self) -> None:
        """Stop every process started (SIGTERM to all first, then wait; SIGKILL after 5 s)."""
        for node in self.nodes:
            if node.proc.poll() is None:
                node.proc.terminate()
        for node in self.nodes:
            self.stop(node)

    def __enter__(self) -> NodeProcesses:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()
