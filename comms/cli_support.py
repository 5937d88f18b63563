"""What every comms sub-command's ``main_x(args)`` shares: stopping on signals, link errors, JSON lines."""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGTERM and SIGINT while inside the block (the previous handlers are restored).

    Handlers are installed only in the main thread; elsewhere the event is never set by signals.
    """
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    for sig in previous:
        signal.signal(sig, lambda *_: stop.set())
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


_Main = Callable[[argparse.Namespace], int]


def reports_link_errors(name: str) -> Callable[[_Main], _Main]:
    """Decorator: a session that cannot open, or a port in use, gives exit code 2 and one line on stderr."""

    def wrap(main: _Main) -> _Main:
        @functools.wraps(main)
        def run(args: argparse.Namespace) -> int:
            try:
                return main(args)
            except OSError as exc:  # SessionError is a ConnectionError, hence an OSError
                print(f"naza {name}: error: {exc}", file=sys.stderr)
                return 2

        return run

    return wrap


def print_line(obj: Any) -> None:
    """Print ``obj`` as one compact JSON line (NaN and infinity refused), flushed."""
    print(json.dumps(obj, separators=(",", ":"), allow_nan=False), flush=True)


__all__ = ["print_line", "reports_link_errors", "stop_on_signals"]
