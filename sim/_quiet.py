"""Silence C-level stdout around PyBullet calls that print (``argv[0]=`` at connect).

PyBullet writes with C ``printf`` to file descriptor 1, below Python's ``sys.stdout``, so
``contextlib.redirect_stdout`` does not catch it and it lands in the middle of a command's
``--json`` output. :func:`quiet_stdout` points descriptor 1 at ``/dev/null`` for the block
(flushing both Python's and C's buffers on either side) and restores it afterwards. The
"pybullet build time" line is written to stderr at import and is left alone.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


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


__all__ = ["quiet_stdout"]
