"""How a long run ends and shows itself: stop requests from signals, the outcomes, the progress line.

:class:`StopSignals` turns the first SIGINT (Ctrl-C) or SIGTERM into a request that the run loop
honours at the next tick boundary (:meth:`StopSignals.check`), so the trace, the CSV and the MCAP
end on a whole tick; a second signal interrupts at once. The runner then writes what was run
and raises :class:`RunInterrupted` (a ``KeyboardInterrupt``: exit status 128 + the signal's
number, 130 for SIGINT and 143 for SIGTERM, the shells' convention for "ended by that signal");
an exception inside the simulation becomes :class:`RunFailed` (exit status 1) with the
exception as its cause, after the same writing.

:class:`SimProgress` is the progress line: simulated time against the duration, the real-time
factor (simulated over wall seconds, smoothed) and the wall time left at that rate.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from types import FrameType
from typing import Any, Self

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
"""The signals :class:`StopSignals` turns into stop requests."""


class RunInterrupted(KeyboardInterrupt):
    """A signal stopped the run; what was run is written.

    Attributes:
        signal_name: ``SIGINT`` or ``SIGTERM``.
        exit_code: the command's exit status (128 + the signal number).
        t_s: simulated time reached (s).
        metrics: the figures of what was run (with ``complete`` false), or None before the first tick.
    """

    def __init__(self, signal_name: str, t_s: float = 0.0, metrics: dict[str, Any] | None = None) -> None:
        self.signal_name = signal_name
        self.exit_code = 128 + int(getattr(signal.Signals, signal_name, signal.SIGINT))
        self.t_s = t_s
        self.metrics = metrics
        super().__init__(f"{signal_name} at t = {t_s:.3f} s")


class RunFailed(RuntimeError):
    """An exception inside the simulation ended the run (its ``__cause__``); what was run is written.

    Attributes:
        t_s: simulated time reached (s).
        reason: the exception's type and message.
        metrics: the figures of what was run (with ``complete`` false), or None before the first tick.
    """

    def __init__(self, reason: str, t_s: float = 0.0, metrics: dict[str, Any] | None = None) -> None:
        self.t_s = t_s
        self.reason = reason
        self.metrics = metrics
        super().__init__(f"the run failed at t = {t_s:.3f} s: {reason}")


class StopRequested(Exception):
    """Raised by :meth:`StopSignals.check` at a tick boundary after a signal (internal to the run loop)."""

    def __init__(self, signal_name: str) -> None:
        self.signal_name = signal_name
        super().__init__(signal_name)


class StopSignals:
    """Within a ``with`` block, SIGINT and SIGTERM request a stop at the next tick instead of interrupting.

    Installed only in the main thread (signal handlers can only be set there); elsewhere the block
    changes nothing and Ctrl-C interrupts as usual. A second signal raises ``KeyboardInterrupt``
    at once (a run stuck inside one tick can still be stopped). The previous handlers come back on
    leaving the block.
    """

    def __init__(self) -> None:
        self.requested: str | None = None
        """Name of the first signal received (None: none)."""
        self._previous: dict[signal.Signals, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested is not None:
            raise KeyboardInterrupt(f"second signal ({signal.Signals(signum).name})")
        self.requested = signal.Signals(signum).name

    def check(self) -> None:
        """Raise :class:`StopRequested` if a signal came (call at tick boundaries)."""
        if self.requested is not None:
            raise StopRequested(self.requested)

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


class SimProgress:
    """A progress line on stderr: simulated seconds of the total, the real-time factor, the wall time left.

    Args:
        total_s: simulated time of the whole run (s).
        desc: label in front.
        every_s: simulated time between refreshes (s).
    """

    def __init__(self, total_s: float, desc: str = "", every_s: float = 0.05) -> None:
        from tqdm import tqdm

        self.total_s = total_s
        self.every_s = every_s
        self.desc = desc
        self._bar = tqdm(total=total_s, unit="s", leave=False, mininterval=0.5, bar_format="{desc} |{bar}|",
                         desc=f"{desc} 0.00/{total_s:.2f} s simulated, RTF -, ? left")
        self._t0 = time.perf_counter()
        self._last_s = 0.0
        self._rtf = math.nan
        self._shown_s = 0.0

    def update(self, t_s: float) -> None:
        """The run reached ``t_s`` simulated seconds."""
        if t_s - self._shown_s < self.every_s and t_s < self.total_s:
            return
        now = time.perf_counter()
        wall = now - self._t0
        if wall > 0:
            rtf = (t_s - self._last_s) / wall
            # smoothed over about 20 refreshes: one slow tick (a plot, a flush) does not swing it
            self._rtf = rtf if math.isnan(self._rtf) else 0.95 * self._rtf + 0.05 * rtf
        self._t0, self._last_s = now, t_s
        left = max(0.0, self.total_s - t_s) / self._rtf if self._rtf and self._rtf > 0 else math.nan
        self._bar.set_description_str(f"{self.desc} {t_s:.2f}/{self.total_s:.2f} s simulated, RTF {self._rtf:.3f}, "
                                      f"{format_wall(left)} left", refresh=False)
        shown = min(t_s, self.total_s)
        self._bar.update(shown - self._shown_s)
        self._shown_s = shown

    @property
    def rtf(self) -> float:
        """The smoothed real-time factor (NaN before the second refresh)."""
        return self._rtf

    def close(self) -> None:
        """Remove the line."""
        self._bar.close()


def format_wall(seconds: float) -> str:
    """``1:02:03``, ``2:03`` or ``?`` for a wall-time span."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"
