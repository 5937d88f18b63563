"""The host's supervisor: safe stop on a fault, resume when every leg is back, the paused clock.

:class:`HostSupervisor` wraps a :class:`robot.host.HostController` and is what every runner
ticks (``robot.tick.LocalControl`` in process, the host node over Zenoh). Per tick it

1. takes the faults reported since the last tick (:meth:`report_fault`, thread-safe: a
   transport's watchdog calls it from its own thread) and the plant's own fault
   (``PlantState.fault``, reported once until the plant clears it), and commands
   :meth:`HostController.safe_stop` on the first: the gait freezes, every foot holds where it
   is, the body stays up;
2. while stopped, resumes once every leg is alive (``legs_alive()``) and has answered
   (``PlantState.legs_answering``) for ``rejoin_settle_s`` of plant time in a row;
3. runs :func:`robot.tick.host_step` on the host's clock: plant time minus the time spent
   stopped. The clock stands still while stopped, so a resumed walk goes on from the instant
   it froze.

With no fault the host's clock is the plant's (``t - 0.0``, exactly), so an in-process run and
a distributed one tick the host on the same numbers.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from robot.host import HostController, RobotMode
from robot.tick import HostStep, PlantState, host_step

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SupervisorConfig:
    """When the supervisor resumes after a safe stop."""

    resume_on_rejoin: bool = True
    """Leave the safe stop by itself once every leg is back (False: stay stopped)."""
    rejoin_settle_s: float = 0.1
    """Plant time every leg must have answered in a row before the host resumes (s): the
    rejoined leg's controller pulls its foot back onto its (frozen) reference first."""

    def __post_init__(self) -> None:
        v = self.rejoin_settle_s
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not (math.isfinite(v) and v >= 0):
            raise ValueError(f"rejoin_settle_s must be a finite number >= 0 s, got {v!r}")


@dataclass(frozen=True)
class HostFault:
    """One fault the supervisor was told of.

    Attributes:
        reason: what happened, naming the leg or node.
        leg: leg concerned (None: not leg-specific).
        detected_s: ``time.perf_counter()`` when it was reported (s), to measure detection latency.
        source: who reported it (``liveliness``, ``plant``, ...).
    """

    reason: str
    leg: int | None
    detected_s: float
    source: str


class HostSupervisor:
    """A host ticked on a plant state, with safe stop, resume and the paused clock.

    Args:
        host: the host (reset before the first tick).
        config: resume behaviour.
        legs_alive: ``legs_alive() -> bool``: every leg's controller is there (a transport's
            liveliness; default: always).
        on_fault: called with a fault the supervisor found itself (the plant's), from the tick.
    """

    def __init__(self, host: HostController, config: SupervisorConfig = SupervisorConfig(),
                 legs_alive: Callable[[], bool] | None = None,
                 on_fault: Callable[[HostFault], None] | None = None) -> None:
        self.host = host
        self.config = config
        self.legs_alive = legs_alive
        self.on_fault = on_fault
        self.faults: list[HostFault] = []
        """Every fault reported, in order."""
        self.stops: list[tuple[float, str]] = []
        """(plant time, reason) of every safe stop commanded."""
        self.resumes: list[float] = []
        """Plant time of every resume."""
        self._lock = threading.Lock()
        self._pending: list[HostFault] = []
        self._paused_s = 0.0
        self._stopped_at: float | None = None
        self._answering_since: float | None = None
        self._plant_fault_seen = False

    @property
    def mode(self) -> RobotMode:
        """The host's mode."""
        return self.host.mode

    def report_fault(self, reason: str, leg: int | None = None, source: str = "transport") -> HostFault:
        """Queue a fault: the next tick stops the robot safely (thread-safe)."""
        fault = HostFault(reason, leg, time.perf_counter(), source)
        with self._lock:
            self.faults.append(fault)
            self._pending.append(fault)
        return fault

    def host_time(self, t_plant_s: float) -> float:
        """The host's clock at plant time ``t_plant_s``: it stands still while stopped."""
        if self._stopped_at is not None:
            return self._stopped_at - self._paused_s
        return t_plant_s - self._paused_s

    def step(self, state: PlantState) -> HostStep:
        """One supervised host cycle on ``state``."""
        t_plant = state.t_s
        host = self.host
        if state.fault and host.mode is not RobotMode.SAFE_STOP and not self._plant_fault_seen:
            self._plant_fault_seen = True  # reported once; the plant clears it when the leg is back
            fault = self.report_fault(f"plant: {state.fault}", None, "plant")
            if self.on_fault is not None:
                self.on_fault(fault)
        elif not state.fault:
            self._plant_fault_seen = False
        pending: list[HostFault] = []
        if self._pending:                  # a fault reported after this look is taken at the next tick
            with self._lock:
                pending, self._pending = self._pending, []
        for fault in pending:
            if host.mode is not RobotMode.SAFE_STOP:
                self._stopped_at = t_plant
                host.safe_stop(self.host_time(t_plant), fault.reason)
                self.stops.append((t_plant, fault.reason))
        if host.mode is RobotMode.SAFE_STOP and self._stopped_at is not None:
            self._maybe_resume(t_plant, state.legs_answering)
        return host_step(host, state, self.host_time(t_plant))

    def gait_status(self, t_plant_s: float) -> tuple[str, float, object]:
        """The host's gait name, phase and swing legs at plant time ``t_plant_s``."""
        return self.host.gait_status(self.host_time(t_plant_s))

    def _maybe_resume(self, t_plant: float, answering: tuple[bool, ...] | None) -> None:
        alive = self.legs_alive() if self.legs_alive is not None else True
        if not (alive and (answering is None or all(answering))):
            self._answering_since = None
            return
        if self._answering_since is None:
            self._answering_since = t_plant
        if not self.config.resume_on_rejoin or t_plant - self._answering_since < self.config.rejoin_settle_s:
            return
        stopped_at = self._stopped_at
        if stopped_at is None:
            return
        self._paused_s += t_plant - stopped_at
        self._stopped_at = None
        self._answering_since = None
        mode = self.host.resume(self.host_time(t_plant))
        self.resumes.append(t_plant)
        log.warning("host: every leg answers again; resumed (%s) at t = %.4f s", mode.value, t_plant)
