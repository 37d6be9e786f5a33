"""Check a route before it is flown: geofence, altitude/distance/speed limits, endurance, structure.

:func:`validate_route` returns a list of :class:`Violation`; each names the
item index (``None`` for the route as a whole) and its coordinates.  Errors
make ``uavdepth plan`` fail; warnings are printed, and become errors with
``--strict``.

Rules (PX4's semantics where there is a choice):

* fence — with inclusion zones, every point and every leg of the flown path
  must lie inside their union; no point or leg may enter an exclusion zone;
  a self-intersecting fence polygon is an error of its own;
* ``geofence.max_alt`` (metres above home — flat ground at home's altitude
  is assumed, there is no terrain model) and ``geofence.max_distance``
  (horizontal, from home) are errors; an in-flight point below ``min_alt`` is
  a warning;
* a speed above ``max_speed`` is an error;
* endurance: a route longer than ``endurance`` is an error, one that eats into
  the ``reserve`` (flies longer than ``endurance * (1 - reserve)``) a warning;
* a route that does not take off first, or does not end in land/RTL
  (the vehicle would hover until its battery runs out), is a warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from shapely.geometry import LineString, Point, Polygon
from shapely.ops import unary_union
from shapely.validation import explain_validity

from flights.common.frames import ned_to_geodetic
from mission.route import Route
from mission.spec import LandItem, LoiterItem, RtlItem, SpeedItem, TakeoffItem, WaypointItem


@dataclass(frozen=True)
class Violation:
    """One problem with a route; ``coords`` are (lat, lon, alt AMSL) of the offending item."""

    severity: Literal["error", "warning"]
    index: int | None
    coords: tuple[float, float, float] | None
    message: str

    def __str__(self) -> str:
        where = "route" if self.index is None else f"item {self.index}"
        if self.coords is not None:
            lat, lon, alt = self.coords
            where += f" at ({lat:.7f}, {lon:.7f}, {alt:.1f} m AMSL)"
        return f"{self.severity}: {where}: {self.message}"


def fence_zones(route: Route) -> tuple[object | None, object | None, list[str]]:
    """(union of inclusion zones or None, union of exclusion zones or None, problems) in ENU metres."""
    inc, exc, problems = [], [], []
    for k, poly in enumerate(route.geofence.polygons):
        pts = route.east_north([p[0] for p in poly.points], [p[1] for p in poly.points])
        shape = Polygon(pts)
        if not shape.is_valid:
            problems.append(f"fence polygon {k} is not valid ({explain_validity(shape)}) — is it self-intersecting?")
            shape = shape.buffer(0)
        (inc if poly.inclusion else exc).append(shape)
    for c in route.geofence.circles:
        centre = route.east_north(c.lat, c.lon)
        (inc if c.inclusion else exc).append(Point(centre).buffer(c.radius, quad_segs=64))
    return (unary_union(inc) if inc else None), (unary_union(exc) if exc else None), problems


def validate_route(route: Route, strict: bool = False) -> list[Violation]:
    """Every problem found, errors first in item order; ``strict`` turns warnings into errors."""
    out: list[Violation] = []

    def add(sev, index, message, ned=None, item=None):
        coords = None
        p = route.point(item) if item is not None else None
        if p is not None:
            coords = (p.lat, p.lon, p.alt)
        elif ned is not None:
            g = ned_to_geodetic(ned[0], ned[1], ned[2], route.home)
            coords = (float(g[0]), float(g[1]), float(g[2]))
        out.append(Violation(sev, index, coords, message))

    items = route.items
    if not items:
        add("error", None, "the route has no items")
        return out

    # -- structure --
    flying = [i for i in items if not isinstance(i, SpeedItem)]
    if flying and not isinstance(flying[0], TakeoffItem):
        add("warning", 0, "the route does not start with a takeoff item (the vehicle must already be flying)")
    if not isinstance(items[-1], (LandItem, RtlItem)):
        add("warning", len(items) - 1, "the route does not end with land or rtl: the vehicle will hover at the end")

    # -- limits per item --
    fence = route.geofence
    if route.cruise_speed > route.max_speed:
        add("error", None, f"cruise speed {route.cruise_speed:g} m/s is above max_speed {route.max_speed:g} m/s")
    for i, item in enumerate(items):
        speed = getattr(item, "speed", None) if isinstance(item, (WaypointItem, SpeedItem)) else None
        if speed is not None and speed > route.max_speed:
            add("error", i, f"speed {speed:g} m/s is above max_speed {route.max_speed:g} m/s", item=item)
        if isinstance(item, TakeoffItem):
            alt = item.alt
        elif isinstance(item, (WaypointItem, LoiterItem)):
            alt = route.alt_relative(item)
            if alt < route.min_alt:
                add("warning", i, f"altitude {alt:.1f} m above home is below min_alt {route.min_alt:g} m", item=item)
        else:
            continue
        if fence.max_alt is not None and alt > fence.max_alt:
            add(
                "error",
                i,
                f"altitude {alt:.1f} m above home is above the fence's max_alt {fence.max_alt:g} m",
                item=item,
            )
        ned = route.ned(item)
        if ned is not None and fence.max_distance is not None:
            dist = math.hypot(ned[0], ned[1])
            if dist > fence.max_distance:
                add(
                    "error",
                    i,
                    f"{dist:.0f} m from home is beyond the fence's max_distance {fence.max_distance:g} m",
                    item=item,
                )

    # -- geofence zones --
    inc, exc, problems = fence_zones(route)
    for msg in problems:
        add("error", None, msg)
    if inc is not None:
        inc = inc.buffer(1e-6)  # a point on the fence line counts as inside
    if inc is not None or exc is not None:
        home_pt = Point(0.0, 0.0)
        if inc is not None and not inc.contains(home_pt):
            add("error", None, "home is outside the geofence's inclusion zone", ned=(0.0, 0.0, 0.0))
        if exc is not None and exc.contains(home_pt):
            add("error", None, "home is inside a geofence exclusion zone", ned=(0.0, 0.0, 0.0))
        verts = route.path()
        reported: set[int] = set()
        for k, v in enumerate(verts):
            if v.index < 0 or v.index in reported:
                continue
            pt = Point(v.ned[1], v.ned[0])
            item = items[v.index]
            if inc is not None and not inc.contains(pt):
                add("error", v.index, "outside the geofence's inclusion zone", ned=v.ned, item=item)
                reported.add(v.index)
                continue
            if exc is not None and exc.contains(pt):
                add("error", v.index, "inside a geofence exclusion zone", ned=v.ned, item=item)
                reported.add(v.index)
                continue
            prev = verts[k - 1]
            leg = LineString([(prev.ned[1], prev.ned[0]), (v.ned[1], v.ned[0])])
            if leg.length < 1e-6:
                continue
            if inc is not None and not inc.contains(leg):
                add("error", v.index, "the leg to this item leaves the geofence's inclusion zone", ned=v.ned, item=item)
                reported.add(v.index)
            elif exc is not None and leg.intersects(exc) and not leg.touches(exc):
                add("error", v.index, "the leg to this item crosses a geofence exclusion zone", ned=v.ned, item=item)
                reported.add(v.index)
        for r in route.rally:
            pt = Point(*route.east_north(r.lat, r.lon))
            bad = (inc is not None and not inc.contains(pt)) or (exc is not None and exc.contains(pt))
            if bad:
                out.append(
                    Violation(
                        "warning", None, (r.lat, r.lon, route.home.alt + r.alt), "a rally point is outside the geofence"
                    )
                )

    # -- endurance --
    if route.endurance is not None:
        duration = route.duration_s()
        usable = route.endurance * (1.0 - route.reserve)
        if duration > route.endurance:
            add(
                "error",
                None,
                f"estimated flight time {duration:.0f} s is longer than the endurance {route.endurance:.0f} s",
            )
        elif duration > usable:
            add(
                "warning",
                None,
                f"estimated flight time {duration:.0f} s eats into the {route.reserve:.0%} reserve "
                f"(usable {usable:.0f} s of {route.endurance:.0f} s)",
            )

    if strict:
        out = [Violation("error", v.index, v.coords, v.message) for v in out]
    out.sort(key=lambda v: (v.severity != "error", -1 if v.index is None else v.index))
    return out


def errors(violations: list[Violation]) -> list[Violation]:
    return [v for v in violations if v.severity == "error"]
