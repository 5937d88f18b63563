"""The one import of PyBullet, without its build banner; C-level stdout silenced where it prints.

PyBullet writes with C ``printf`` below Python's ``sys.stdout`` / ``sys.stderr``, so
``contextlib.redirect_stdout`` does not catch it:

- at import, the C library prints "pybullet build time: ..." (to stderr in the builds seen
  here). This module imports ``pybullet`` and ``pybullet_utils.bullet_client`` once with file
  descriptors 1 and 2 pointed at a temporary file, then writes back everything but that
  line. Every module that needs PyBullet imports it from here
  (``from sim._quiet import bullet_client, pybullet``), so no command prints the banner.
- at connect, ``argv[0]=`` lands in the middle of a command's ``--json`` output:
  :func:`quiet_stdout` points descriptor 1 at ``/dev/null`` for the block (flushing both
  Python's and C's buffers on either side) and restores it afterwards.
"""

from __future__ import annotations

import ctypes
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


def _flush_c_stdio() -> None:
    """Flush every C stdio stream (``fflush(NULL)``), so nothing buffered crosses the swap."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library handle (unusual platforms): best effort
        pass


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Redirect file descriptor 1 to ``/dev/null`` inside the block, then restore it.

    Re-entrant and exception-safe. A process whose descriptor 1 is closed is left as is.
    """
    try:
        saved = os.dup(1)
    except OSError:                       # descriptor 1 closed: nothing to protect
        yield
        return
    try:
        if sys.stdout is not None:
            sys.stdout.flush()
        _flush_c_stdio()
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
        finally:
            os.close(devnull)
        try:
            yield
        finally:
            _flush_c_stdio()
            os.dup2(saved, 1)
    finally:
        os.close(saved)


BANNER_PREFIX = b"pybullet build time:"
"""Start of the line PyBullet's C library prints when it is imported."""


@contextmanager
def _without_banner() -> Iterator[None]:
    """Capture descriptors 1 and 2 for the block, then write back all but PyBullet's banner line.

    A descriptor that is closed is left as is. Lines are written back to the descriptor they
    were written to, in order within each.
    """
    saved: list[tuple[int, int, Any]] = []
    if sys.stdout is not None:
        sys.stdout.flush()
    if sys.stderr is not None:
        sys.stderr.flush()
    _flush_c_stdio()
    try:
        for fd in (1, 2):
            try:
                keep = os.dup(fd)
            except OSError:                   # closed: nothing to protect
                continue
            capture = tempfile.TemporaryFile()
            os.dup2(capture.fileno(), fd)
            saved.append((fd, keep, capture))
        yield
    finally:
        if sys.stdout is not None:
            sys.stdout.flush()
        if sys.stderr is not None:
            sys.stderr.flush()
        _flush_c_stdio()
        for fd, keep, capture in saved:
            os.dup2(keep, fd)
            os.close(keep)
            capture.seek(0)
            rest = b"".join(line for line in capture.read().splitlines(keepends=True)
                            if not line.startswith(BANNER_PREFIX))
            capture.close()
            if rest:
                os.write(fd, rest)


with _without_banner():
    import pybullet  # noqa: E402
    from pybullet_utils import bullet_client  # noqa: E402

__all__ = ["BANNER_PREFIX", "bullet_client", "pybullet", "quiet_stdout"]
