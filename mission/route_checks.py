"""What every :class:`mission.Route` must satisfy to exist: finite numbers, coordinates in range, few enough items.

:class:`~mission.route.Route` runs :func:`check_route` when it is made, so a
route with a NaN, an infinity, a latitude of 91 or 10^6 items cannot reach
an exporter, the validator or the MAVSDK upload, however it was built (spec,
``.plan``, WPL, a download, or code).  Readers check the same things first
with the file's own keys and lines; this is the backstop that makes it true
for everything.  Limits that a valid route may break (fence, altitude,
speed, endurance) are :mod:`mission.validate`'s business, not this module's.
"""

from __future__ import annotations

import dataclasses
import math

from mission.mavlink import LATLON_FRAMES
from mission.spec import MAX_ROUTE_ITEMS, MavlinkItem

# Route-wide numbers that divide something (durations) must be positive as well as finite.
_POSITIVE = ("cruise_speed", "max_speed", "accel", "climb_rate", "descent_rate")
_FINITE = ("min_alt", "endurance", "reserve")
_LAT = (-90.0, 90.0)
_LON = (-180.0, 180.0)


class RouteError(ValueError):
    """A number no route may hold; ``str()`` names where (``items[3] (waypoint): lat nan ...``)."""


def _number(where: str, name: str, v, bounds: tuple[float, float] | None = None) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RouteError(f"{where}{name} {v!r} is not a number")
    if not math.isfinite(v):
        raise RouteError(f"{where}{name} {v} is not a finite number")
    if bounds is not None and not bounds[0] <= v <= bounds[1]:
        raise RouteError(f"{where}{name} {v} is outside [{bounds[0]:g}, {bounds[1]:g}]")


def _bounds(name: str) -> tuple[float, float] | None:
    if name in ("lat", "poi_lat"):
        return _LAT
    if name in ("lon", "poi_lon"):
        return _LON
    return None


def check_item(index: int, item) -> None:
    """Every number of one route item finite (``None`` stays allowed), and lat/lon in range."""
    where = f"items[{index}] ({item.TYPE}): "
    for f in dataclasses.fields(item):
        v = getattr(item, f.name)
        if f.name == "params":
            for k, p in enumerate(v):
                if p is not None:  # None is MAVLink's NaN: "unset"
                    _number(where, f"params[{k}]", p)
        elif isinstance(v, float) or (isinstance(v, int) and not isinstance(v, bool)):
            _number(where, f.name, v, _bounds(f.name))
    if isinstance(item, MavlinkItem) and item.frame in LATLON_FRAMES:
        _number(where, "x", item.x, _LAT)  # x/y of a global frame are lat/lon
        _number(where, "y", item.y, _LON)


def check_route(route) -> None:
    """Raise :class:`RouteError` naming the first number no route may hold (or too many items)."""
    if len(route.items) > MAX_ROUTE_ITEMS:
        raise RouteError(f"{len(route.items)} items; a route may have at most {MAX_ROUTE_ITEMS}")
    home = route.home
    _number("home: ", "lat", home.lat, _LAT)
    _number("home: ", "lon", home.lon, _LON)
    _number("home: ", "alt", home.alt)
    for name in _POSITIVE:
        v = getattr(route, name)
        _number("", name, v)
        if v <= 0:
            raise RouteError(f"{name} {v} must be positive")
    for name in _FINITE:
        if getattr(route, name) is not None:
            _number("", name, getattr(route, name))
    for i, item in enumerate(route.items):
        check_item(i, item)
    for i, r in enumerate(route.rally):
        _number(f"rally[{i}]: ", "lat", r.lat, _LAT)
        _number(f"rally[{i}]: ", "lon", r.lon, _LON)
        _number(f"rally[{i}]: ", "alt", r.alt)
    fence = route.geofence
    for i, poly in enumerate(fence.polygons):
        for k, (lat, lon) in enumerate(poly.points):
            _number(f"geofence.polygons[{i}].points[{k}]: ", "lat", lat, _LAT)
            _number(f"geofence.polygons[{i}].points[{k}]: ", "lon", lon, _LON)
    for i, c in enumerate(fence.circles):
        _number(f"geofence.circles[{i}]: ", "lat", c.lat, _LAT)
        _number(f"geofence.circles[{i}]: ", "lon", c.lon, _LON)
        _number(f"geofence.circles[{i}]: ", "radius", c.radius, (0.0, math.inf))
    for name in ("max_alt", "max_distance"):
        if getattr(fence, name) is not None:
            _number("geofence: ", name, getattr(fence, name))
