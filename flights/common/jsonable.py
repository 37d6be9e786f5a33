"""Plain JSON values from results: NaN and inf become None (JSON has neither), numpy values become Python ones.

Every writer of JSON in uavdepth (the record's JSON channels, ``metrics.json``,
``uavdepth eval``'s output) passes its data through :func:`jsonable`, so a
missing number is ``null`` everywhere and never the ``NaN`` token, which
Python's ``json`` writes by default but no JSON parser (Foxglove's included)
accepts.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def jsonable(v: Any) -> Any:
    """``v`` with dicts (keys as ``str``), lists, tuples and numpy arrays walked; non-finite floats -> None."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, np.generic):
        return jsonable(v.item())
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


__all__ = ["jsonable"]
