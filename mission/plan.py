"""Planners: turn a mission spec (explicit items plus survey/orbit/corridor planners) into a Route.

Geometry is done with shapely in a local metric frame: ENU metres at home
(x east, y north), from :mod:`flights.common.frames`; results go back to
lat/lon.  Each planner returns plain route items (waypoints, speed and
camera items), so a planned route is just a list of MAVLink-ready items.

Choices where the request was silent:

* survey lines are ``ceil(width / spacing)`` parallel lines centred on the
  polygon (so the outer ones are at most half a spacing inside its edges and
  their footprints reach them), clipped to the polygon; each leg then runs
  on beyond the polygon as far as its swath still needs photos (slanted
  edges, acute corners) plus ``turnaround`` metres, where the vehicle turns;
  lines are flown boustrophedon from the pattern end nearest the vehicle;
* camera triggering (distance) starts before the first line and stops after
  the last one, so photos are also taken on the run-ons and turns;
* with ``command_cruise`` the route gets a ``speed`` item with the cruise
  speed after its take-off, so the vehicle flies what the estimate assumes;
* an orbit's waypoints face the centre through DO_SET_ROI_LOCATION; the
  polygon has the fewest vertices whose chords stay within
  ``max_chord_error`` of the circle (and at least 8 per lap);
* corridor passes are offsets of the centre line (shapely ``offset_curve``),
  evenly spread over ``width``, alternating direction.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon
from shapely.validation import explain_validity

from flights.common.errors import UserError
from flights.common.frames import GeoPoint, enu_to_geodetic, geodetic_to_enu
from mission.route import PlannedArea, Route
from mission.route_checks import RouteError
from mission.spec import (
    MAX_ROUTE_ITEMS,
    PLANNER_TYPES,
    CameraItem,
    CorridorItem,
    LandItem,
    LoiterItem,
    MissionSpec,
    OrbitItem,
    RtlItem,
    SpeedItem,
    SurveyItem,
    TakeoffItem,
    WaypointItem,
)


class PlanError(UserError):
    """A planner cannot make a route from what was asked (bad polygon, nothing to fly)."""


# ---------------------------------------------------------------------------
# Local metric frame helpers
# ---------------------------------------------------------------------------


def to_local(home: GeoPoint, latlon) -> np.ndarray:
    """(lat, lon) pairs -> (east, north) metres at home."""
    a = np.asarray(latlon, dtype=float).reshape(-1, 2)
    enu = geodetic_to_enu(a[:, 0], a[:, 1], home.alt, home)
    return enu[:, :2]


def ne_to_local(ne) -> np.ndarray:
    """(north, east) pairs -> (east, north)."""
    a = np.asarray(ne, dtype=float).reshape(-1, 2)
    return a[:, ::-1].copy()


def to_latlon(home: GeoPoint, en) -> np.ndarray:
    """(east, north) metres at home -> (lat, lon) pairs."""
    a = np.asarray(en, dtype=float).reshape(-1, 2)
    geo = enu_to_geodetic(a[:, 0], a[:, 1], 0.0, home)
    return geo[:, :2]


def footprint(alt: float, fov_deg: float) -> float:
    """Ground width seen by a nadir camera with field of view ``fov_deg`` from ``alt`` metres."""
    return 2.0 * alt * math.tan(math.radians(fov_deg) / 2.0)


def line_spacing(alt: float, hfov_deg: float, side_overlap: float) -> float:
    """Distance between survey lines: the across-track footprint less the side overlap."""
    return footprint(alt, hfov_deg) * (1.0 - side_overlap)


def trigger_distance(alt: float, vfov_deg: float, front_overlap: float) -> float:
    """Distance between photos along a line: the along-track footprint less the front overlap."""
    return footprint(alt, vfov_deg) * (1.0 - front_overlap)


def _check_count(n: int, what: str) -> None:
    """Refuse, before making them, more waypoints than a route may hold (a hang or an out-of-memory otherwise)."""
    if n > MAX_ROUTE_ITEMS:
        limit = f"more than the {MAX_ROUTE_ITEMS} items a route may have"
        raise PlanError(f"{what}: {limit} — fly higher, overlap less or split the area")


def checked_polygon(points_en, what: str) -> Polygon:
    """A valid shapely polygon, or a PlanError that says what is wrong with it."""
    poly = Polygon(points_en)
    if not poly.is_valid:
        raise PlanError(f"{what}: the polygon is not valid ({explain_validity(poly)}) — is it self-intersecting?")
    if poly.area <= 0:
        raise PlanError(f"{what}: the polygon has no area")
    return poly


# ---------------------------------------------------------------------------
# Survey
# ---------------------------------------------------------------------------


def survey_lines(poly: Polygon, spacing: float, angle_deg: float) -> list[np.ndarray]:
    """Parallel lines across ``poly`` in direction ``angle_deg`` (clockwise from north), clipped to it.

    Returns (2, 2) arrays of (east, north) end points, ordered across the polygon.
    """
    theta = math.radians(angle_deg)
    d = np.array([math.sin(theta), math.cos(theta)])  # along-line unit vector (east, north)
    n = np.array([d[1], -d[0]])  # across-line unit vector
    pts = np.asarray(poly.exterior.coords)
    across = pts @ n
    along = pts @ d
    lo, hi = across.min(), across.max()
    width = hi - lo
    count = max(1, math.ceil(width / spacing - 1e-9))
    _check_count(count * 2, f"survey: {count} lines {spacing:.3g} m apart")
    # Centre the lines: the outer ones are at most half a spacing inside the edges.
    offsets = lo + (width - (count - 1) * spacing) / 2 + spacing * np.arange(count) if count > 1 else [lo + width / 2]
    reach = along.max() - along.min() + 10.0
    mid_along = (along.max() + along.min()) / 2
    lines = []
    for off in offsets:
        c = n * off + d * mid_along
        seg = LineString([c - d * reach, c + d * reach]).intersection(poly)
        for part in getattr(seg, "geoms", [seg]):
            if part.is_empty or part.length < 1e-6 or part.geom_type != "LineString":
                continue
            a, b = np.asarray(part.coords)[[0, -1]]
            if np.dot(b - a, d) < 0:
                a, b = b, a
            lines.append(np.array([a, b]))
    return lines


def coverage_extension(poly: Polygon, a: np.ndarray, b: np.ndarray, width: float, length: float) -> tuple[float, float]:
    """How far beyond its ends (a, b) a line must keep taking photos for its swath to cover the polygon.

    Where the polygon's edge is slanted to the line, the swath (``width`` across)
    reaches the polygon further along than the line's centre does; photos
    (``length`` along track) taken up to half a footprint short of that cover it.
    """
    u = (b - a) / max(np.linalg.norm(b - a), 1e-9)
    n = np.array([-u[1], u[0]])
    s_a, s_b = float(a @ u), float(b @ u)
    reach = poly.length + width + length
    c = (a + b) / 2
    strip = Polygon(
        [
            c + n * width / 2 - u * reach,
            c + n * width / 2 + u * reach,
            c - n * width / 2 + u * reach,
            c - n * width / 2 - u * reach,
        ]
    )
    pieces = poly.intersection(strip)
    seg = LineString([a, b])
    along = []
    for piece in getattr(pieces, "geoms", [pieces]):
        if piece.geom_type == "Polygon" and piece.buffer(1e-6).intersects(seg):
            along.extend(np.asarray(piece.exterior.coords) @ u)
    if not along:
        return 0.0, 0.0
    return max(0.0, s_a - (min(along) + length / 2)), max(0.0, (max(along) - length / 2) - s_b)


def _plan_survey(item: SurveyItem, home: GeoPoint, start_en: np.ndarray) -> tuple[list, np.ndarray]:
    pts = to_local(home, item.polygon) if item.polygon is not None else ne_to_local(item.polygon_ne)
    poly = checked_polygon(pts, "survey")
    spacing = line_spacing(item.alt, item.hfov_deg, item.side_overlap)
    angles = [item.angle_deg] + ([item.angle_deg + 90.0] if item.crosshatch else [])
    out: list = []
    here = start_en
    if item.trigger:
        out.append(CameraItem("distance", round(trigger_distance(item.alt, item.vfov_deg, item.front_overlap), 3)))
    first_wp = True
    for angle in angles:
        lines = survey_lines(poly, spacing, angle)
        if not lines:
            raise PlanError("survey: no survey line fits in the polygon")
        # Start at whichever end of the pattern is nearest to where the vehicle is.
        options = [(order, flip) for order in (1, -1) for flip in (False, True)]
        order, flip = min(options, key=lambda o: np.linalg.norm(lines[:: o[0]][0][1 if o[1] else 0] - here))
        lines = lines[::order]
        for a, b in lines:
            if flip:
                a, b = b, a
            flip = not flip
            u = (b - a) / max(np.linalg.norm(b - a), 1e-9)
            ext_a, ext_b = coverage_extension(
                poly, a, b, footprint(item.alt, item.hfov_deg), footprint(item.alt, item.vfov_deg)
            )
            ends = [a - u * (ext_a + item.turnaround), b + u * (ext_b + item.turnaround)]
            for p in to_latlon(home, ends):
                speed = item.speed if first_wp else None
                first_wp = False
                out.append(
                    WaypointItem(lat=float(p[0]), lon=float(p[1]), alt=item.alt, alt_mode=item.alt_mode, speed=speed)
                )
            here = ends[1]
    if item.trigger:
        out.append(CameraItem("distance", 0.0))
    return out, here


# ---------------------------------------------------------------------------
# Orbit
# ---------------------------------------------------------------------------


def orbit_vertices_per_lap(radius: float, max_chord_error: float) -> int:
    """Fewest polygon vertices whose chords stay within ``max_chord_error`` of the circle (>= 8)."""
    if max_chord_error >= radius:
        return 8
    half_angle = math.acos(1.0 - max_chord_error / radius)
    return max(8, math.ceil(math.pi / half_angle))


def _plan_orbit(item: OrbitItem, home: GeoPoint) -> tuple[list, np.ndarray]:
    centre = to_local(home, [(item.lat, item.lon)])[0] if item.lat is not None else np.array([item.east, item.north])
    per_lap = orbit_vertices_per_lap(item.radius, item.max_chord_error)
    steps = max(1, math.ceil(per_lap * item.laps - 1e-9))
    _check_count(steps + 1, f"orbit: {steps + 1} waypoints ({per_lap} a lap to keep within max_chord_error)")
    sign = 1.0 if item.direction == "cw" else -1.0
    bearings = math.radians(item.start_deg) + sign * np.linspace(0.0, 2 * math.pi * item.laps, steps + 1)
    en = centre + item.radius * np.stack([np.sin(bearings), np.cos(bearings)], axis=1)
    c_lat, c_lon = to_latlon(home, [centre])[0]
    out: list = []
    for k, p in enumerate(to_latlon(home, en)):
        kw = dict(lat=float(p[0]), lon=float(p[1]), alt=item.alt, alt_mode=item.alt_mode)
        if item.face_centre:
            kw.update(yaw_mode="poi", poi_lat=float(c_lat), poi_lon=float(c_lon), poi_alt=0.0)
        if k == 0 and item.speed is not None:
            kw["speed"] = item.speed
        out.append(WaypointItem(**kw))
    return out, en[-1]


# ---------------------------------------------------------------------------
# Corridor
# ---------------------------------------------------------------------------


def corridor_offsets(item: CorridorItem) -> np.ndarray:
    """Signed offsets (m, left positive) of the passes from the centre line."""
    if item.passes is not None:
        n = item.passes
    else:
        spacing = line_spacing(item.alt, item.hfov_deg, item.side_overlap)
        n = max(1, math.ceil(item.width / spacing - 1e-9))
        _check_count(n, f"corridor: {n} passes {spacing:.3g} m apart")  # before np.arange(10**9)
    if n == 1:
        return np.zeros(1)
    step = item.width / n
    return -item.width / 2 + step / 2 + step * np.arange(n)


def _plan_corridor(item: CorridorItem, home: GeoPoint, start_en: np.ndarray) -> tuple[list, np.ndarray]:
    pts = to_local(home, item.path) if item.path is not None else ne_to_local(item.path_ne)
    centre = LineString(pts)
    if not centre.is_simple:
        raise PlanError("corridor: the path crosses itself")
    offsets = corridor_offsets(item)
    _check_count(len(offsets) * len(pts), f"corridor: {len(offsets)} passes of {len(pts)} points")
    out: list = []
    if item.trigger:
        out.append(CameraItem("distance", round(trigger_distance(item.alt, item.vfov_deg, item.front_overlap), 3)))
    passes = []
    for off in offsets:
        line = centre if abs(off) < 1e-9 else shapely.offset_curve(centre, float(off), join_style="mitre")
        if line.geom_type != "LineString":  # a sharp turn can split an offset line into pieces
            at = f"a pass at {off:.1f} m from the centre line"
            raise PlanError(f"corridor: {at} breaks apart at a sharp turn; smooth the path or narrow the corridor")
        coords = np.asarray(line.coords)
        if len(coords) < 2:
            raise PlanError(f"corridor: a pass at {off:.1f} m from the centre line vanishes; the corridor is too wide")
        passes.append(coords)
    # Start with whichever end of the first pass is nearer.
    forward = np.linalg.norm(passes[0][0] - start_en) <= np.linalg.norm(passes[0][-1] - start_en)
    here = start_en
    for k, coords in enumerate(passes):
        c = coords if forward else coords[::-1]
        forward = not forward
        u0 = (c[1] - c[0]) / max(np.linalg.norm(c[1] - c[0]), 1e-9)
        u1 = (c[-1] - c[-2]) / max(np.linalg.norm(c[-1] - c[-2]), 1e-9)
        c = np.vstack([c[0] - u0 * item.turnaround, c[1:-1], c[-1] + u1 * item.turnaround])
        for j, p in enumerate(to_latlon(home, c)):
            speed = item.speed if (k == 0 and j == 0) else None
            out.append(
                WaypointItem(lat=float(p[0]), lon=float(p[1]), alt=item.alt, alt_mode=item.alt_mode, speed=speed)
            )
        here = c[-1]
    if item.trigger:
        out.append(CameraItem("distance", 0.0))
    return out, here


# ---------------------------------------------------------------------------
# The whole mission
# ---------------------------------------------------------------------------


def _with_route_alt(item, index: int, alt: float | None):
    """A planner item without ``alt`` flies at the altitude the route is at (``alt`` m above home) when it starts."""
    if item.alt is not None:
        return item
    if alt is None:
        raise PlanError(
            f"route[{index}] ({item.TYPE}): no alt, and no item before it gives one (a takeoff or a positioned item); "
            "give it an alt"
        )
    return dataclasses.replace(item, alt=alt, alt_mode="relative")


def expand(spec: MissionSpec) -> list:
    """The spec's route with every planner replaced by the items it plans.

    Planners without ``alt`` inherit the route's altitude where they start, as a new item does in QGroundControl.
    """
    home = spec.home.geo()
    here = np.zeros(2)
    alt: float | None = None  # metres above home of the route so far (None before a take-off or positioned item)
    out: list = []
    for index, item in enumerate(spec.route):
        if isinstance(item, PLANNER_TYPES):
            item = _with_route_alt(item, index, alt)
        if isinstance(item, TakeoffItem):
            alt = item.alt
        elif getattr(item, "alt", None) is not None and hasattr(item, "alt_mode"):
            alt = item.alt - home.alt if item.alt_mode == "amsl" else item.alt
        if isinstance(item, SurveyItem):
            items, here = _plan_survey(item, home, here)
        elif isinstance(item, OrbitItem):
            items, here = _plan_orbit(item, home)
        elif isinstance(item, CorridorItem):
            items, here = _plan_corridor(item, home, here)
        else:
            items = [item]
            if getattr(item, "north", None) is not None:
                here = np.array([item.east, item.north])
            elif getattr(item, "lat", None) is not None:
                here = to_local(home, [(item.lat, item.lon)])[0]
        out.extend(items)
    for poly in spec.geofence.polygons:
        checked_polygon(to_local(home, poly.points), "geofence")
    return _finish(spec, _command_cruise(spec, out))


def _command_cruise(spec: MissionSpec, items: list) -> list:
    """Tell the vehicle the cruise speed before the first leg, unless the route already does."""
    if not spec.command_cruise:
        return items
    for item in items:
        if isinstance(item, SpeedItem):
            return items
        if isinstance(item, (WaypointItem, LoiterItem, LandItem)):
            at = 1 if items and isinstance(items[0], TakeoffItem) else 0
            return [*items[:at], SpeedItem(speed=spec.cruise_speed), *items[at:]]
    return items


def _finish(spec: MissionSpec, items: list) -> list:
    if spec.finish == "none" or (items and isinstance(items[-1], (LandItem, RtlItem))):
        return items
    if spec.finish == "rtl":
        return [*items, RtlItem()]
    if spec.finish == "land_here":
        return [*items, LandItem()]
    # Home at the altitude (above home) of the last positioned item.
    last = next((i for i in reversed(items) if isinstance(i, (WaypointItem, LoiterItem, TakeoffItem))), None)
    alt = 10.0 if last is None else last.alt
    if getattr(last, "alt_mode", "relative") == "amsl":
        alt -= spec.home.alt
    return [*items, WaypointItem(north=0.0, east=0.0, alt=alt), LandItem(north=0.0, east=0.0)]


def planned_areas(spec: MissionSpec) -> tuple[PlannedArea, ...]:
    """The areas the spec's planners cover, in lat/lon (what ``plan --png`` draws under the path)."""
    home = spec.home.geo()

    def latlon(geo, ne):
        pts = geo if geo is not None else to_latlon(home, ne_to_local(ne))
        return tuple((float(a), float(b)) for a, b in pts)

    out = []
    for i, item in enumerate(spec.route):
        if isinstance(item, SurveyItem):
            out.append(PlannedArea("survey", i, latlon(item.polygon, item.polygon_ne)))
        elif isinstance(item, CorridorItem):
            out.append(PlannedArea("corridor", i, latlon(item.path, item.path_ne), item.width))
        elif isinstance(item, OrbitItem):
            centre = [(item.lat, item.lon)] if item.lat is not None else None
            out.append(PlannedArea("orbit", i, latlon(centre, [(item.north, item.east)]), item.radius))
    return tuple(out)


def route_from_spec(spec: MissionSpec, name: str = "") -> Route:
    """Plan a :class:`Route` from a mission spec: planners expanded, positions resolved to lat/lon.

    A planned route that no route may be (too many items; a coordinate out of range, e.g. ``north``
    metres beyond the pole) is a :class:`PlanError`.
    """
    items = expand(spec)
    try:
        return _route(spec, items, name, planned_areas(spec))
    except RouteError as exc:
        raise PlanError(f"{name + ': ' if name else ''}the planned route cannot be flown: {exc}") from None


def _route(spec: MissionSpec, items: list, name: str, areas=()) -> Route:
    return Route(
        home=spec.home.geo(),
        items=tuple(items),
        geofence=spec.geofence,
        rally=spec.rally,
        cruise_speed=spec.cruise_speed,
        max_speed=spec.max_speed,
        min_alt=spec.min_alt,
        endurance=spec.endurance,
        reserve=spec.reserve,
        accel=spec.accel,
        climb_rate=spec.climb_rate,
        descent_rate=spec.descent_rate,
        name=name,
        areas=tuple(areas),
    )


def plan_route(source, terrain: str | None = None) -> Route:
    """A Route from a MissionSpec, or from a file: a flight spec / mission YAML, a QGC ``.plan`` or a WPL file
    (``terrain``: how altitudes above terrain are read, see :func:`mission.formats.load_route`)."""
    if isinstance(source, MissionSpec):
        return route_from_spec(source)
    if isinstance(source, Route):
        return source
    from mission.formats import load_route

    return load_route(Path(source), terrain)
