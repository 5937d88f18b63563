"""The embedded runtime of ``naza walk``: status on Zenoh and UDP from the in-process loop.

One Zenoh session in peer mode, listening on loopback (``tcp/127.0.0.1:7447`` by default), no
router and no scouting: ``naza status`` or any Zenoh client on the machine connects to it and
reads the robot's body state, gait phase and per-leg status while it walks. Optionally the
same messages go as UDP datagrams to a monitor (``naza monitor``).
"""

from __future__ import annotations

import numpy as np

from comms.status import leg_status_message
from sim.robot_run import RobotRun


def status_messages(run: RobotRun, deadline_misses: np.ndarray, qp_failures: np.ndarray) -> tuple[dict, dict, list]:
    """body_state, gait_phase and leg_status messages of the run's last tick."""
    rec = run.last
    if rec is None or rec.after is None or rec.out.host is None or rec.out.commands is None:
        raise ValueError("status_messages: the run has no completed tick yet")
    t = rec.t_s
    host = rec.out.host
    body = {"t_s": t, "pose": [float(v) for v in rec.after.body_pose],
            "twist": [float(v) for v in rec.after.body_twist], "mode": host.mode}
    gait_name, phase, in_swing = run.supervisor.gait_status(t)
    gait = {"t_s": t, "gait": gait_name, "phase": phase, "in_swing": [bool(v) for v in in_swing]}
    legs = [leg_status_message(t, i, s, r, c, deadline_misses[i], qp_failures[i])
            for i, (s, c, r) in enumerate(zip(rec.sensors, rec.out.commands, host.targets, strict=True))]
    return body, gait, legs


class EmbeddedStatus:
    """Publishes the in-process run's status on Zenoh (and UDP) at a limited rate.

    Args:
        robot_name: robot name in the key space.
        listen: Zenoh listen endpoint (loopback by default).
        rate_hz: status rate per simulated second.
        udp: ``(host, port)`` of a monitor, or None.
        zenoh_on: open the Zenoh session (False: UDP only, or nothing).
        n_legs: legs of the robot (the scenario's ``robot.n_legs``).
        insecure: no warning for a plain non-loopback ``listen`` (``naza walk --insecure``).
    """

    def __init__(self, robot_name: str = "naza", listen: str | None = None, rate_hz: float = 100.0,
                 udp: tuple[str, int] | None = None, zenoh_on: bool = True, n_legs: int = 6,
                 insecure: bool = False) -> None:
        from comms.session import DEFAULT_LISTEN, SessionConfig, open_session
        from comms.status import StatusPublisher

        self.session = None
        self.publisher = None
        self.udp = None
        self.endpoint = listen or DEFAULT_LISTEN
        if zenoh_on:
            cfg = SessionConfig(mode="peer", listen=(self.endpoint,), robot=robot_name, insecure=insecure)
            self.session = open_session(cfg)
            self.publisher = StatusPublisher(self.session, cfg.keys, n_legs, rate_hz=rate_hz)
        if udp is not None:
            from comms.udp import UdpStatusSender

            self.udp = UdpStatusSender(udp[0], udp[1], rate_hz=rate_hz)
        self._misses = np.zeros(n_legs, dtype=int)
        self._fails = np.zeros(n_legs, dtype=int)

    def on_tick(self, run: RobotRun) -> None:
        """Count this tick's misses and failures; publish when due."""
        rec = run.last
        if rec is None:
            return
        dt_us = run.sample_time_s * 1e6
        self._misses += rec.out.solve_us > dt_us
        self._fails += ~rec.out.ok
        t = rec.t_s
        due_z = self.publisher is not None and self.publisher.due(t)
        due_u = self.udp is not None and self.udp.limiter.is_due(t)
        if not (due_z or due_u):
            return
        body, gait, legs = status_messages(run, self._misses, self._fails)
        if self.publisher is not None:
            self.publisher.publish(t, body=body, gait=gait, legs=legs)
        if self.udp is not None:
            self.udp.publish(t, body=body, gait=gait)

    def close(self) -> None:
        """Undeclare and close everything."""
        if self.publisher is not None:
            self.publisher.close()
        if self.session is not None:
            self.session.close()
        if self.udp is not None:
            self.udp.close()

