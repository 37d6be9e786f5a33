"""Reading QGroundControl ``.plan`` files: every shape and number checked, every problem one line naming the key.

What is read: simple items, and ``survey`` / ``CorridorScan`` complex items
as the flattened waypoints QGC stores in their ``TransectStyleComplexItem.Items``
(a ``StructureScan`` has none and is refused, saying so); the geofence's
polygons and circles; rally points; ``hoverSpeed`` (else ``cruiseSpeed``) as
the route's cruise speed.

What is refused, each as ``FILE: key.path: message``: a wrong type anywhere
(``geoFence`` as a list, a fence point with three values, ``hoverSpeed:
"fast"``); a latitude, longitude or altitude that is ``null``, NaN or
infinite (QGC writes NaN as ``null``; a missing position is never (0, 0));
a latitude outside [-90, 90] or longitude outside [-180, 180]; an infinite
param (``null`` params P1..P4 are MAVLink's "unset" and stay allowed); more
items than a route may have; files over ``MAX_ROUTE_FILE_BYTES``; JSON nested
too deeply to parse; QGC's old ``.mission`` format and plans for vehicles
that are not multicopters (:mod:`mission.formats.qgc_kinds`); altitudes
above terrain without ``terrain="flat"`` (:mod:`mission.formats.frames`).

Also read: items in QGC's pre-v2 item format (``coordinate`` plus four
params, as QGC itself converts them), a version-1 geofence ``polygon``, and
a plan for ArduPilot (``firmwareType`` 3) as ArduPilot flies it
(:mod:`mission.formats.ardupilot`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from flights.common.config import read_text_file
from flights.common.errors import UserError
from flights.common.frames import GeoPoint
from mission.formats import MAX_ROUTE_FILE_BYTES, TOO_MANY_ITEMS
from mission.formats.ardupilot import as_ardupilot_flies
from mission.formats.frames import check_terrain, no_terrain, resolve_frames
from mission.formats.qgc_kinds import ARDUPILOT_FIRMWARE, check_document, check_mission
from mission.mavlink import FRAME_GLOBAL_RELATIVE_ALT, LATLON_FRAMES, MAX_MAV_ITEMS, MavItem, from_mavlink
from mission.route import Route
from mission.spec import MAX_ROUTE_ITEMS, FenceCircle, FencePolygon, Geofence, RallyPoint

_NEEDS_POSITION = " — every item in a global frame needs a position"
_LAT, _LON = (-90, 90), (-180, 180)
ALT_MODE_ABOVE_TERRAIN = 3  # QGC's "calculated above terrain": params[6] is the AMSL altitude QGC looked up


def _show(v) -> str:
    """A value as the file writes it (``null``, ``NaN``, ``"fast"``), cut short."""
    try:
        return json.dumps(v)[:40]
    except (TypeError, ValueError):
        return repr(v)[:40]


class _Reader:
    def __init__(self, source: str, terrain: str | None = None):
        self.source = source
        self.terrain = terrain
        self.wheres: list[str] = []  # the key path of each MAVLink item read, for later messages

    def fail(self, where: str, message: str) -> UserError:
        return UserError(f"{self.source}: {where}: {message}" if where else f"{self.source}: {message}")

    def of(self, value, kind, where: str):
        """``value`` if it is of ``kind`` (bool is never an integer), else a message naming ``where``."""
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            name = {list: "a list", dict: "an object", int: "an integer", str: "a string", bool: "true or false"}
            raise self.fail(where, f"expected {name.get(kind, kind)}, got {_show(value)}")
        return value

    def get(self, obj: dict, key: str, where: str, kind=None):
        sub = f"{where}.{key}" if where else key
        if key not in obj:
            raise self.fail(sub, "required key is missing")
        return obj[key] if kind is None else self.of(obj[key], kind, sub)

    def optional(self, obj: dict, key: str, where: str, kind, default):
        """An optional key; ``null`` counts as absent, as QGC's own reader treats it."""
        value = obj.get(key)
        return default if value is None else self.of(value, kind, f"{where}.{key}" if where else key)

    def number(self, v, where: str, nan_ok: bool = True) -> float:
        """A param: ``null`` is NaN (MAVLink's "unset"); infinity never is a number a vehicle can fly."""
        if v is None and nan_ok:
            return math.nan
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where, f"expected a number, got {_show(v)}")
        if math.isinf(v) or (math.isnan(v) and not nan_ok):
            raise self.fail(where, f"{_show(v)} is not a number a vehicle can fly")
        return float(v)

    def coordinate(self, v, where: str, what: str, bounds=None, why: str = "") -> float:
        """A latitude, longitude or altitude: a finite number (in ``bounds``); null or NaN is never (0, 0)."""
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            raise self.fail(where, f"{what} is {_show(v)}{why}")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where, f"expected a number for the {what}, got {_show(v)}")
        if bounds is not None and not bounds[0] <= v <= bounds[1]:
            raise self.fail(where, f"{what} {_show(v)} is outside [{bounds[0]}, {bounds[1]}]")
        return float(v)

    def latlon(self, pair, where: str, n: int = 2) -> tuple[float, ...]:
        """``[lat, lon]`` (``n`` 2) or ``[lat, lon, alt]`` (``n`` 3), each checked."""
        shape = "[lat, lon]" if n == 2 else "[lat, lon, alt]"
        if not isinstance(pair, list) or len(pair) != n:
            got = f"{len(pair)} value{'s' * (len(pair) != 1)}" if isinstance(pair, list) else _show(pair)
            raise self.fail(where, f"expected {shape}, got {got}")
        out = (
            self.coordinate(pair[0], f"{where}[0]", "latitude", _LAT),
            self.coordinate(pair[1], f"{where}[1]", "longitude", _LON),
        )
        return out + ((self.coordinate(pair[2], f"{where}[2]", "altitude"),) if n == 3 else ())

    def positive(self, v, where: str, what: str) -> float:
        if v is None:
            raise self.fail(where, f"{what} is null")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where, f"expected a number, got {_show(v)}")
        if not (math.isfinite(v) and v > 0):
            unit = "m/s" if what == "speed" else "metres"
            raise self.fail(where, f"{_show(v)} is not a {what} (a positive number of {unit})")
        return float(v)

    def simple(self, item: dict, where: str) -> MavItem:
        command = self.get(item, "command", where, int)
        frame = self.get(item, "frame", where, int)
        if not 0 <= command <= 65535:
            raise self.fail(f"{where}.command", f"{command} is not a MAVLink command (0..65535)")
        if not 0 <= frame <= 255:
            raise self.fail(f"{where}.frame", f"{frame} is not a MAVLink frame (0..255)")
        params = self.get(item, "params", where, list)
        if "coordinate" in item and len(params) == 4:  # QGC's pre-v2 item: x/y/z in "coordinate", as QGC reads it
            coordinate = self.get(item, "coordinate", where, list)
            if len(coordinate) != 3:
                raise self.fail(f"{where}.coordinate", f"expected [lat, lon, alt], got {len(coordinate)} values")
            params = params + coordinate
        if len(params) != 7:
            raise self.fail(f"{where}.params", f"expected 7 params, got {len(params)}")
        p = [self.number(v, f"{where}.params[{i}]") for i, v in enumerate(params[:4])]
        w = f"{where}.params"
        if item.get("AltitudeMode") == ALT_MODE_ABOVE_TERRAIN and params[6] is None and frame in LATLON_FRAMES:
            height = item.get("Altitude")
            if self.terrain is None or isinstance(height, bool) or not isinstance(height, (int, float)):
                why = "AltitudeMode 3, and QGC had no terrain heights to write its AMSL altitude in params[6]"
                raise self.fail(where, no_terrain(height if isinstance(height, (int, float)) else math.nan, why))
            params, frame = [*params[:6], height], FRAME_GLOBAL_RELATIVE_ALT  # flat: above terrain is above home
        if frame in LATLON_FRAMES:  # x/y are latitude/longitude: a missing one is never (0, 0)
            x = self.coordinate(params[4], f"{w}[4]", "latitude", _LAT, _NEEDS_POSITION)
            y = self.coordinate(params[5], f"{w}[5]", "longitude", _LON, _NEEDS_POSITION)
            z = self.coordinate(params[6], f"{w}[6]", "altitude", None, _NEEDS_POSITION)
        else:  # unused x/y/z: QGC writes 0 or null
            x, y, z = (0.0 if math.isnan(v) else v for v in (self.number(params[k], f"{w}[{k}]") for k in (4, 5, 6)))
        auto = self.of(item.get("autoContinue", True), bool, f"{where}.autoContinue")
        return MavItem(command, frame, (p[0], p[1], p[2], p[3]), x, y, z, auto)

    def items(self, items: list, where: str, out: list[MavItem], nested: bool = False) -> list[MavItem]:
        for i, item in enumerate(items):
            w = f"{where}[{i}]"
            self.of(item, dict, w)
            kind = self.get(item, "type", w, str)
            if kind == "SimpleItem":
                out.append(self.simple(item, w))
                self.wheres.append(w)
            elif kind == "ComplexItem" and not nested:
                ctype = item.get("complexItemType")
                if ctype not in ("survey", "CorridorScan"):
                    raise self.fail(
                        w,
                        f"complex item {ctype!r} has no flattened waypoints in the file; "
                        "only survey and CorridorScan can be imported (convert it to waypoints in QGC)",
                    )
                ts = self.get(item, "TransectStyleComplexItem", w, dict)
                flat = self.get(ts, "Items", f"{w}.TransectStyleComplexItem", list)
                self.items(flat, f"{w}.TransectStyleComplexItem.Items", out, nested=True)
            else:
                expected = "SimpleItem" if nested else "SimpleItem or ComplexItem"
                raise self.fail(f"{w}.type", f"unknown item type {kind!r}; expected {expected}")
            if len(out) > MAX_MAV_ITEMS:
                raise self.fail("mission.items", f"more than {MAX_MAV_ITEMS} MAVLink items; {TOO_MANY_ITEMS}")
        return out

    def fence(self, doc: dict) -> Geofence:
        fence = self.optional(doc, "geoFence", "", dict, {})
        polygons, circles = [], []
        old = self.optional(fence, "polygon", "geoFence", list, [])  # a version-1 fence: one inclusion polygon
        if old:
            if len(old) < 3:
                raise self.fail("geoFence.polygon", f"needs at least 3 points, got {len(old)}")
            polygons.append(FencePolygon(tuple(self.latlon(pt, f"geoFence.polygon[{k}]") for k, pt in enumerate(old))))
        for i, p in enumerate(self.optional(fence, "polygons", "geoFence", list, [])):
            w = f"geoFence.polygons[{i}]"
            pts = self.get(self.of(p, dict, w), "polygon", w, list)
            if len(pts) < 3:
                raise self.fail(f"{w}.polygon", f"needs at least 3 points, got {len(pts)}")
            points = tuple(self.latlon(pt, f"{w}.polygon[{k}]") for k, pt in enumerate(pts))
            polygons.append(FencePolygon(points, self.optional(p, "inclusion", w, bool, True)))
        for i, c in enumerate(self.optional(fence, "circles", "geoFence", list, [])):
            w = f"geoFence.circles[{i}]"
            circ = self.get(self.of(c, dict, w), "circle", w, dict)
            lat, lon = self.latlon(self.get(circ, "center", f"{w}.circle"), f"{w}.circle.center")
            radius = self.positive(self.get(circ, "radius", f"{w}.circle"), f"{w}.circle.radius", "radius")
            circles.append(FenceCircle(lat, lon, radius, self.optional(c, "inclusion", w, bool, True)))
        return Geofence(polygons=tuple(polygons), circles=tuple(circles))

    def rally(self, doc: dict) -> tuple[RallyPoint, ...]:
        rally = self.optional(doc, "rallyPoints", "", dict, {})
        points = self.optional(rally, "points", "rallyPoints", list, [])
        out = []
        for i, pt in enumerate(points):
            lat, lon, alt = self.latlon(pt, f"rallyPoints.points[{i}]", n=3)
            out.append(RallyPoint(lat=lat, lon=lon, alt=alt))
        return tuple(out)


def loads_plan(text: str, source: str = "<plan>", terrain: str | None = None) -> Route:
    """Parse a ``.plan`` document; every problem is a UserError naming the file and the field."""
    check_terrain(terrain)
    if text.lstrip().startswith("QGC WPL"):  # a WPL file with a .plan name
        from mission.formats.wpl import loads_wpl

        return loads_wpl(text, source, terrain)
    r = _Reader(source, terrain)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise r.fail(
            "", f"not valid JSON (line {exc.lineno}: {exc.msg}) — is it a QGroundControl .plan file?"
        ) from None
    except RecursionError:
        raise r.fail("", "nested too deeply to be a QGroundControl .plan file") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise r.fail("", f"not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise r.fail("", "a .plan file must be a JSON object")
    ftype = doc.get("fileType")
    check_document(source, doc)
    if ftype != "Plan":
        raise r.fail("fileType", f"is {ftype!r}, expected 'Plan' — is this a QGroundControl .plan file?")
    if doc.get("version") != 1:
        raise r.fail("version", f"{doc.get('version')!r} is not supported (expected 1, as QGroundControl writes)")
    mission = r.get(doc, "mission", "", dict)
    check_mission(source, mission)
    home = GeoPoint(*r.latlon(r.get(mission, "plannedHomePosition", "mission"), "mission.plannedHomePosition", n=3))
    raw = r.get(mission, "items", "mission", list)
    if len(raw) > MAX_MAV_ITEMS:
        raise r.fail("mission.items", f"{len(raw)} items; {TOO_MANY_ITEMS}")
    mav = resolve_frames(r.items(raw, "mission.items", []), terrain, lambda k: f"{source}: {r.wheres[k]}")
    if mission.get("firmwareType") == ARDUPILOT_FIRMWARE:
        mav = as_ardupilot_flies(mav, home)
    speeds = [  # a multirotor's cruise is hoverSpeed; null counts as absent
        r.positive(mission[k], f"mission.{k}", "speed")
        for k in ("hoverSpeed", "cruiseSpeed")
        if mission.get(k) is not None
    ]
    geofence, rally = r.fence(doc), r.rally(doc)
    try:
        items = from_mavlink(mav, home)
    except ValueError as exc:
        raise r.fail("mission.items", str(exc)) from None
    if len(items) > MAX_ROUTE_ITEMS:
        raise r.fail("mission.items", f"{len(items)} route items; {TOO_MANY_ITEMS}")
    try:
        cruise = speeds[0] if speeds else 8.0
        return Route(home, tuple(items), geofence=geofence, rally=rally, cruise_speed=cruise, name=Path(source).stem)
    except ValueError as exc:  # the backstop (mission.route_checks): what the checks above missed
        raise r.fail("", f"not a route that can be flown: {exc}") from None


def read_plan(path: str | Path, terrain: str | None = None) -> Route:
    return loads_plan(read_text_file(path, MAX_ROUTE_FILE_BYTES), str(path), terrain)
