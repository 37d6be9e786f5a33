"""Route files: QGC ``.plan``, ``QGC WPL 110``, our YAML, GeoJSON and PNG, chosen by file extension."""

from __future__ import annotations

from pathlib import Path

from flights.common.errors import UserError
from mission.spec import MAX_ROUTE_ITEMS

READ_SUFFIXES = {
    ".plan": "plan",
    ".waypoints": "wpl",
    ".wpl": "wpl",
    ".txt": "wpl",
    ".mission": "wpl",
    ".yaml": "yaml",
    ".yml": "yaml",
}
WRITE_SUFFIXES = {**READ_SUFFIXES, ".geojson": "geojson", ".png": "png"}
# The most a route file (.plan, WPL) may be: QGC writes a 10,000-item route with speeds and points of
# interest as ~15 MB of indented JSON.  Anything bigger is refused before it is read.
MAX_ROUTE_FILE_BYTES = 32 * 2**20
TOO_MANY_ITEMS = f"a route may have at most {MAX_ROUTE_ITEMS} items (PX4 boards store 500 MAVLink items)"


def load_route(path: str | Path, terrain: str | None = None):
    """Read a route from a ``.plan``, WPL (``.waypoints``/``.txt``) or YAML (flight spec or mission) file.

    ``terrain`` (``None`` or ``"flat"``, :mod:`mission.formats.frames`) says how altitudes above terrain
    in a ``.plan`` or WPL file are read; without it they are refused.
    """
    p = Path(path)
    kind = READ_SUFFIXES.get(p.suffix.lower())
    if kind is None:
        raise UserError(f"{p}: unknown route file type {p.suffix!r}; use {', '.join(sorted(READ_SUFFIXES))}")
    if kind == "plan":  # each reader goes through read_text_file, which names a missing file
        from mission.formats.qgc import read_plan

        return read_plan(p, terrain)
    if kind == "wpl":
        from mission.formats.wpl import read_wpl

        return read_wpl(p, terrain)
    from mission.formats.yamlfile import read_yaml

    return read_yaml(p)


def save_route(route, path: str | Path, violations=()) -> None:
    """Write a route in the format its extension names (``.plan``, ``.waypoints``, ``.yaml``, ``.geojson``, ``.png``)."""
    p = Path(path)
    kind = WRITE_SUFFIXES.get(p.suffix.lower())
    if kind is None:
        raise UserError(f"{p}: cannot export to {p.suffix!r}; use {', '.join(sorted(WRITE_SUFFIXES))}")
    if p.parent and not p.parent.exists():
        raise UserError(f"{p}: the folder {p.parent} does not exist")
    if kind == "plan":
        from mission.formats.qgc import write_plan as write
    elif kind == "wpl":
        from mission.formats.wpl import write_wpl as write
    elif kind == "yaml":
        from mission.formats.yamlfile import write_yaml as write
    elif kind == "geojson":
        from mission.formats.geojson import write_geojson as write
    else:
        from mission.formats.png import write_png

        return write_png(route, p, violations)
    return write(route, p)


__all__ = ["MAX_ROUTE_FILE_BYTES", "TOO_MANY_ITEMS", "READ_SUFFIXES", "WRITE_SUFFIXES", "load_route", "save_route"]
