"""The embedded runtime of ``naza walk``: status on Zenoh and UDP from the in-process loop.

One Zenoh session in peer mode, listening on loopback (``tcp/127.0.0.1:7447`` by default), no
router and no scouting: ``naza status`` or any Zenoh client on the machine connects to it and
reads the robot's body state, gait phase and per-leg status while it walks. Optionally the
same messages go as UDP datagrams to a monitor (``naza monitor``).
"""

from __future__ import annotations

import numpy as np

from sim.robot_run import RobotRun


def status_messages(run: RobotRun, deadline_misses: np.ndarray, qp_failures: np.ndarray) -> tuple[dict, dict, list]:
    """body_state, gait_phase and leg_status messages of the run's last tick."""
    tr = run.trace
    t = float(tr.t_s[-1])
    host = run.host
    body = {"t_s": t, "pose": [float(v) for v in tr.body_pose[-1]], "twist": [float(v) for v in tr.body_twist[-1]],
            "mode": host.mode.value}
    gait_name, phase, in_swing = host.gait_status(t)
    gait = {"t_s": t, "gait": gait_name, "phase": phase, "in_swing": [bool(v) for v in in_swing]}
    legs = []
    for i, (s, c, r) in enumerate(zip(run.last_sensors, run.last_commands, run.last_references, strict=True)):
        est = np.asarray(c.pose_estimate, dtype=float)
        err = float(np.linalg.norm(est[:3] - r.pose[:3])) if np.all(np.isfinite(est)) else None
        legs.append({"t_s": t, "leg": i, "lengths_m": [float(v) for v in s.lengths_m],
                     "rates_mps": [float(v) for v in s.rates_mps], "thrust_n": [float(v) for v in c.thrust_n],
                     "tracking_error_m": err, "solve_us": max(0.0, float(c.solve_time_us)),
                     "mpc_status": str(c.status)[:128], "deadline_misses": int(deadline_misses[i]),
                     "qp_failures": int(qp_failures[i])})
    return body, gait, legs


class EmbeddedStatus:
    """Publishes the in-process run's status on Zenoh (and UDP) at a limited rate.

    Args:
        robot_name: robot name in the key space.
        listen: Zenoh listen endpoint (loopback by default).
        rate_hz: status rate per simulated second.
        udp: ``(host, port)`` of a monitor, or None.
    """

    def __init__(self, robot_name: str = "naza", listen: str | None = None, rate_hz: float = 100.0,
                 udp: tuple[str, int] | None = None, zenoh_on: bool = True) -> None:
        from comms.session import DEFAULT_LISTEN, SessionConfig, open_session
        from comms.status import StatusPublisher

        self.session = None
        self.publisher = None
        self.udp = None
        self.endpoint = listen or DEFAULT_LISTEN
        if zenoh_on:
            cfg = SessionConfig(mode="peer", listen=(self.endpoint,), robot=robot_name)
            self.session = open_session(cfg)
            self.publisher = StatusPublisher(self.session, cfg.keys, 6, rate_hz=rate_hz)
        if udp is not None:
            from comms.udp import UdpStatusSender

            self.udp = UdpStatusSender(udp[0], udp[1], rate_hz=rate_hz)
        self._misses = np.zeros(6, dtype=int)
        self._fails = np.zeros(6, dtype=int)

    def on_tick(self, run: RobotRun) -> None:
        """Count this tick's misses and failures; publish when due."""
        dt_us = run.sample_time_s * 1e6
        for i, c in enumerate(run.last_commands):
            self._misses[i] += c.solve_time_us > dt_us
            self._fails[i] += not c.ok
        t = float(run.trace.t_s[-1])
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

