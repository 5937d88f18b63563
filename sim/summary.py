"""Standard JSON for the figures every run reports: NaN and infinity become null, numpy becomes lists.

Python's ``json`` writes NaN as the bare token ``NaN``, which is not JSON; a figure that could not
be computed (a sine fit without a full period, a median of nothing) is ``null`` in our outputs.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def standard_json(obj: Any) -> Any:
    """``obj`` with non-finite floats as None and numpy scalars and arrays as Python values, recursively."""
    if isinstance(obj, (np.ndarray, np.generic)):
        obj = obj.tolist()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: standard_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [standard_json(v) for v in obj]
    return obj


def dumps(obj: Any) -> str:
    """``obj`` as indented standard JSON."""
    return json.dumps(standard_json(obj), indent=2, allow_nan=False)


def write_json(obj: Any, path: str) -> str:
    """Write ``obj`` as indented standard JSON to ``path``; returns the path."""
    with open(path, "w") as fh:
        fh.write(dumps(obj) + "\n")
    return path
