"""The view's command-line pieces: ``--view`` for ``naza walk`` and the ``naza view RUN_DIR`` command.

The scenario a run came from is read by the caller (``naza.cli`` gives a loader), so this
package stays free of ``sim``: a scenario is used through its ``name``, ``robot`` and ``world``
(``terrain`` and the actuator drawing sizes) only.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from naza.view.scene import ActuatorLook, SceneSpec, terrain_json
from naza.view.server import DEFAULT_HOST, DEFAULT_PORT, ViewError, check_host


def add_view_args(p: argparse.ArgumentParser, walk: bool) -> None:
    """``--view [[HOST:]PORT]`` (walk only), ``--view-port PORT``, ``--view-host HOST``."""
    if walk:
        p.add_argument("--view", nargs="?", const="", default=None, metavar="[HOST:]PORT",
                       help=f"serve a live 3D view of the run in the browser (default {DEFAULT_HOST}:{DEFAULT_PORT}; "
                       "loopback only unless --view-host names the address)")
    p.add_argument("--view-port", type=int, default=None, metavar="PORT",
                   help=f"TCP port of the view (default {DEFAULT_PORT}; 0: any free port, printed)")
    p.add_argument("--view-host", default=None, metavar="HOST",
                   help="listen on HOST, also a non-loopback address (anyone who reaches it can watch)")


def view_address(args: argparse.Namespace) -> tuple[str, int, bool] | None:
    """``(host, port, allow_remote)`` from the view flags; None when no view is asked for.

    ``--view-port`` or ``--view-host`` alone ask for the view too.

    Raises:
        ViewError: a port that is not a number in 0..65535, a non-loopback host not given with
            ``--view-host``, or two different hosts.
    """
    spec = getattr(args, "view", "")
    if spec is None and args.view_port is None and args.view_host is None:
        return None
    host, port, spec_host = DEFAULT_HOST, DEFAULT_PORT, None
    if spec:
        h, sep, p = spec.rpartition(":")
        if not sep:
            h, p = "", spec
        spec_host = h.strip("[]") or None
        try:
            port = int(p)
        except ValueError:
            raise ViewError(f"--view {spec!r}: expected [HOST:]PORT with a numeric port") from None
    if args.view_port is not None:
        port = args.view_port
    if not 0 <= port <= 65535:
        raise ViewError(f"view port must be in 0..65535, got {port}")
    host = spec_host or host
    allow = False
    if args.view_host is not None:
        named = args.view_host.strip("[]")
        if spec_host is not None and spec_host != named:
            raise ViewError(f"--view {spec!r} and --view-host {args.view_host!r} name different hosts")
        host, allow = named, True
    check_host(host, allow)
    return host, port, allow


def scene_from_scenario(scenario: Any, payload_kg: float | None = None) -> SceneSpec:
    """The scene of a scenario: its robot (with ``payload_kg`` when given), terrain and actuator sizes."""
    robot = scenario.robot if payload_kg is None else replace(scenario.robot, payload_kg=float(payload_kg))
    world = scenario.world
    look = ActuatorLook(**{k: getattr(world, k) for k in ("cylinder_length_m", "cylinder_radius_m",
                                                          "piston_length_m", "piston_radius_m")})
    return SceneSpec(robot, scenario.name, terrain_json(world.terrain), look)


def open_live_view(args: argparse.Namespace, scenario: Any) -> Any:
    """The live view of ``naza walk`` when asked for (printing its address), else None."""
    addr = view_address(args)
    if addr is None:
        return None
    if getattr(args, "distributed", False):
        raise ViewError("--view watches an in-process run; with --distributed the plant runs in its own process "
                        "(record the run with --out and replay it: naza view DIR)")
    from naza.view.live import LiveView

    view = LiveView(scene_from_scenario(scenario), *addr)
    print(f"naza walk: live view on {view.url} (open it in a browser)", file=sys.stderr, flush=True)
    return view


def chain_ticks(*callbacks: Callable[[Any], None] | None) -> Callable[[Any], None]:
    """One ``on_tick`` calling every given callback in order (None skipped)."""
    live = [c for c in callbacks if c is not None]

    def on_tick(run: Any) -> None:
        for c in live:
            c(run)

    return on_tick


# ------------------------------------------------------------------------------------
# naza view RUN_DIR
def add_view_parser(sub: argparse._SubParsersAction, load_scenario: Callable[[str], Any],
                    formatter: type = argparse.HelpFormatter) -> None:
    """Register ``naza view``; ``load_scenario(name_or_path)`` reads a scenario (the robot and the terrain)."""
    p = sub.add_parser("view", help="replay a recorded run in a 3D view in the browser (play, pause, scrub)",
                       description="Serve a recorded run directory (naza walk --out DIR: walk.csv and summary.json) "
                       "as a 3D view with plots, on loopback. The robot and the terrain come from the scenario "
                       "named in summary.json (--scenario for a TOML file of your own). Units: SI.",
                       formatter_class=formatter)
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory")
    p.add_argument("--scenario", default=None, help="scenario name or TOML path the run came from "
                   "(default: the one named in summary.json)")
    p.add_argument("--view", nargs="?", const="", default=None, metavar="[HOST:]PORT",
                   help=f"address of the view (default {DEFAULT_HOST}:{DEFAULT_PORT}; loopback only unless "
                   "--view-host names it)")
    add_view_args(p, walk=False)
    p.add_argument("--screenshot", metavar="PNG", default=None,
                   help="write a PNG of the page (headless Chromium) at --at and exit instead of serving")
    p.add_argument("--at", type=float, default=None, metavar="S", help="with --screenshot: the time shown (s)")
    p.add_argument("--size", default="1400x820", metavar="WxH", help="with --screenshot: page size (CSS pixels)")
    p.set_defaults(func=lambda args: main_view(args, load_scenario))


def replay_scene(record: Any, load_scenario: Callable[[str], Any], scenario: str | None) -> tuple[SceneSpec, str]:
    """The scene of a record: from its scenario (``scenario`` or the summary's), else the default robot.

    Returns the scene and a note (empty when the scenario was found).
    """
    from legs.errors import ConfigError
    from robot.config import RobotConfig

    summary = record.summary
    payload = summary.get("payload_kg")
    name = scenario or summary.get("scenario")
    if scenario is not None or name:
        try:
            return scene_from_scenario(load_scenario(name), payload), ""
        except (ConfigError, OSError) as exc:
            if scenario is not None:       # the user named it: their error
                raise
            note = f"scenario {name!r} of summary.json not found ({exc}); drawing the default robot on flat ground"
    else:
        note = "summary.json names no scenario; drawing the default robot on flat ground"
    robot = RobotConfig()
    leg = robot.leg
    if summary.get("force_limit_n"):
        leg = replace(leg, thrust_limit_n=float(summary["force_limit_n"]))
    robot = replace(robot, leg=leg, payload_kg=float(payload or 0.0))
    return SceneSpec(robot, str(name or ""), {"kind": "flat"}), note


def main_view(args: argparse.Namespace, load_scenario: Callable[[str], Any]) -> int:
    """Run ``naza view``."""
    from naza.view.runs import load_run
    from naza.view.server import ReplaySource, ViewServer

    record = load_run(args.run_dir)
    spec, note = replay_scene(record, load_scenario, args.scenario)
    if note:
        print(f"naza view: note: {note}", file=sys.stderr)
    source = ReplaySource(spec, record)
    if args.screenshot:
        return _screenshot(args, source)
    addr = view_address(args) or (DEFAULT_HOST, DEFAULT_PORT, False)
    server = ViewServer(source, *addr)
    print(f"naza view: {args.run_dir} ({len(record)} samples, {record.t_s[0]:.3f}-{record.t_s[-1]:.3f} s) on "
          f"{server.url} (Ctrl-C stops)", file=sys.stderr, flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        return 0
    finally:
        server.close()


def _screenshot(args: argparse.Namespace, source: Any) -> int:
    from naza.view.browser import screenshot
    from naza.view.server import ViewServer

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size must be WxH in pixels, got {args.size!r}") from None
    at = source.record.t_s[-1] if args.at is None else args.at
    k = source.record.index_at(at)
    with ViewServer(source, DEFAULT_HOST, 0) as server:
        errors = screenshot(server.url, args.screenshot, w, h, before=f"window.nazaView.seek({float(at)!r})",
                            settle=f"window.nazaView.shown && window.nazaView.shown.i === {k}")
    for e in errors:
        print(f"naza view: page console: {e}", file=sys.stderr)
    print(f"naza view: wrote {args.screenshot} (t = {source.record.t_s[k]:.3f} s)", file=sys.stderr)
    return 1 if errors else 0
