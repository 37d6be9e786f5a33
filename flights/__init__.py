"""flights: a flight as a whole — the spec, running it, the record (MCAP), replay, compare, and the CLI.

The public API is loaded lazily (PEP 562): ``flights.common`` is imported by
every package, and importing it must not pull in the flight pipeline (nor
``mission``, which would be circular).
"""

import importlib

_API = {
    "FlightSpec": "flights.spec",
    "load_spec": "flights.spec",
    "parse_spec": "flights.spec",
    "load_demo_spec": "flights.spec",
}

__all__ = sorted(_API)


def __getattr__(name: str):
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'flights' has no attribute {name!r}")
