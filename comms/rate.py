"""Rate limiting on the caller's clock, and rate measurement per topic (like ``ros2 topic hz``)."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from comms.checks import check_positive


class RateLimiter:
    """Lets an event through at most ``rate_hz`` times per second of the caller's clock.

    The clock is whatever ``t_s`` the caller passes (simulated time in simulation), so a run
    that is slower or faster than real time still publishes ``rate_hz`` messages per simulated
    second. Due times lie on a fixed grid (no drift); a clock that jumps backwards restarts it.

    Args:
        rate_hz: largest rate (Hz, > 0).

    Raises:
        ValueError: rate_hz is not a finite number > 0.
    """

    def __init__(self, rate_hz: float) -> None:
        check_positive("rate_hz", rate_hz)
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self._eps = self.period_s * 1e-6
        self._next_s: float | None = None

    def reset(self) -> None:
        """Let the next event through whatever its time."""
        self._next_s = None

    def is_due(self, t_s: float) -> bool:
        """Whether an event at ``t_s`` (s) would pass (without consuming the slot)."""
        nxt = self._next_s
        return nxt is None or t_s >= nxt - self._eps or t_s < nxt - 2 * self.period_s

    def take(self, t_s: float) -> bool:
        """Consume the slot at ``t_s`` (s) if it is due; True when the event may go."""
        if not self.is_due(t_s):
            return False
        nxt = self._next_s
        if nxt is None or t_s < nxt - 2 * self.period_s:
            self._next_s = t_s + self.period_s
        else:
            skipped = math.floor((t_s - nxt + self._eps) / self.period_s)
            self._next_s = nxt + (skipped + 1) * self.period_s
        return True


@dataclass(frozen=True)
class RateStats:
    """Arrival statistics of one topic over the meter's window."""

    count: int
    """Messages received in total."""
    rate_hz: float
    """Average rate over the window (Hz; NaN with fewer than two arrivals)."""
    min_period_s: float
    """Shortest gap between arrivals in the window (s)."""
    max_period_s: float
    """Longest gap (s)."""
    std_period_s: float
    """Standard deviation of the gaps (s)."""
    window: int
    """Arrivals the figures are computed over."""

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-friendly dict (NaN as None)."""
        out: dict[str, float | int | None] = {}
        for k, v in self.__dict__.items():
            out[k] = None if isinstance(v, float) and not math.isfinite(v) else v
        return out


class RateMeter:
    """Measures message rates per topic on the wall clock; thread-safe.

    Args:
        window: arrivals kept per topic (the figures are over the last ``window``).
        clock: monotonic clock in seconds (injected for tests).
    """

    def __init__(self, window: int = 1000, clock: Callable[[], float] = time.monotonic) -> None:
        if not isinstance(window, int) or window < 2:
            raise ValueError(f"window must be an integer >= 2, got {window!r}")
        self._window = window
        self._clock = clock
        self._arrivals: dict[str, deque[float]] = {}
        self._counts: dict[str, int] = {}
        self._lock = threading.Lock()

    def tick(self, topic: str, t_s: float | None = None) -> None:
        """Record one arrival on ``topic`` at ``t_s`` (default: now)."""
        t = self._clock() if t_s is None else t_s
        with self._lock:
            q = self._arrivals.get(topic)
            if q is None:
                q = self._arrivals[topic] = deque(maxlen=self._window)
                self._counts[topic] = 0
            q.append(t)
            self._counts[topic] += 1

    def stats(self) -> dict[str, RateStats]:
        """Figures per topic, sorted by topic."""
        with self._lock:
            snap = {k: (list(v), self._counts[k]) for k, v in self._arrivals.items()}
        out = {}
        for topic in sorted(snap):
            times, count = snap[topic]
            gaps = [b - a for a, b in zip(times[:-1], times[1:], strict=True)]
            if gaps:
                mean = (times[-1] - times[0]) / len(gaps)
                rate = 1.0 / mean if mean > 0 else math.inf
                std = math.sqrt(sum((g - mean) ** 2 for g in gaps) / len(gaps))
                out[topic] = RateStats(count, rate, min(gaps), max(gaps), std, len(times))
            else:
                nan = math.nan
                out[topic] = RateStats(count, nan, nan, nan, nan, len(times))
        return out

    def format(self) -> str:
        """Text lines like ``ros2 topic hz``: one per topic."""
        lines = []
        for topic, s in self.stats().items():
            if s.window < 2:
                lines.append(f"{topic}: {s.count} message(s), no rate yet")
            else:
                lines.append(f"{topic}: average rate {s.rate_hz:.2f} Hz  min {s.min_period_s:.4f} s  "
                             f"max {s.max_period_s:.4f} s  std dev {s.std_period_s:.5f} s  window {s.window}")
        return "\n".join(lines) if lines else "no messages yet"
