"""The live view of a run: a tick callback that publishes frames to the view's server.

:class:`LiveView` serves the page (:class:`naza.view.server.ViewServer` with a
:class:`naza.view.server.LiveSource`) and, given as a run's ``on_tick`` callback, turns the
run's last :class:`robot.tick.TickRecord` into a frame at most ``rate_hz`` times per second of
wall time (the page draws what the simulation has reached; the simulation never waits for it).
It reads the record only (``run.last``), so it watches any runner that exposes one.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from naza.view.scene import SceneSpec
from naza.view.server import DEFAULT_HOST, DEFAULT_PORT, LiveSource, ViewServer


class LiveView:
    """Serve the live page and publish a run's ticks to it.

    Args:
        spec: the scene.
        host: address (loopback unless ``allow_remote``).
        port: TCP port (0: any free one).
        allow_remote: the address was given on purpose (``--view-host``).
        rate_hz: frames per second of wall time, at most.

    Raises:
        naza.view.server.ViewError: the port is in use or the address refused.
    """

    def __init__(self, spec: SceneSpec, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 allow_remote: bool = False, rate_hz: float = 25.0) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        self.source = LiveSource(spec)
        self.server = ViewServer(self.source, host, port, allow_remote)
        self._period_s = 1.0 / rate_hz
        self._next_s = 0.0
        self.published = 0
        """Frames published so far."""

    @property
    def url(self) -> str:
        """The page's address."""
        return self.server.url

    def on_tick(self, run: Any) -> None:
        """Publish ``run.last`` (a :class:`robot.tick.TickRecord`) when a frame is due."""
        now = time.monotonic()
        rec = getattr(run, "last", None)
        if rec is None or now < self._next_s:
            return
        self._next_s = now + self._period_s
        self.publish(rec)

    def publish(self, rec: Any) -> None:
        """Publish one tick record now (it needs a host and a body)."""
        host, after = rec.out.host, rec.after
        if host is None or after is None:
            return
        foot_act = np.array([s.true_pose for s in rec.sensors])
        foot_ref = np.array([r.pose for r in host.targets])
        framer = self.source.framer
        frame = framer.frame(rec.t_s, after.body_pose, host.body_ref, foot_act, foot_ref, rec.out.thrust_n,
                             host.stance_w, host.mode)
        row = framer.series_row(rec.t_s, after.body_pose, host.body_ref, rec.out.thrust_n, host.stance_w)
        self.source.publish(frame, row)
        self.published += 1

    def end(self, reason: str = "finished") -> None:
        """Tell the pages the run ended (they keep what they show)."""
        self.source.end(reason)

    def close(self, reason: str = "ended") -> None:
        """End the streams (telling the pages ``reason``) and stop serving."""
        if self.source.ended is None:
            self.end(reason)
        self.server.close()
