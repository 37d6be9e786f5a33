"""QGroundControl ``.plan`` files (JSON): mission items, geofence and rally points.

Written as QGC writes them (``fileType: Plan``, ``version: 1``, mission
``version: 2``, PX4 multirotor, one ``SimpleItem`` per MAVLink item from
:func:`mission.mavlink.to_mavlink`, NaN params as ``null``).  Read back: simple
items, and ``survey`` / ``CorridorScan`` complex items as the flattened
waypoints QGC stores in their ``TransectStyleComplexItem.Items``.  A
``StructureScan`` has no flattened form in the file and is refused with a
message saying so.

The route's cruise speed travels as ``hoverSpeed`` (a multirotor's cruise);
validation limits (max altitude/distance, endurance) are not part of a
``.plan`` and take their defaults on import.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from flights.common.config import read_text_file
from flights.common.errors import UserError
from flights.common.frames import GeoPoint
from mission.mavlink import (
    FRAME_GLOBAL,
    MavItem,
    from_mavlink,
    to_mavlink,
)
from mission.route import Route
from mission.spec import FenceCircle, FencePolygon, Geofence, RallyPoint

PX4_FIRMWARE, MULTIROTOR = 12, 2
ALT_MODE_RELATIVE, ALT_MODE_AMSL = 1, 2


def _jnum(v: float):
    return None if isinstance(v, float) and math.isnan(v) else v


def _simple_item(m: MavItem, jump_id: int) -> dict:
    params = [*m.params, m.x, m.y, m.z]
    item = {
        "autoContinue": bool(m.autocontinue),
        "command": m.command,
        "doJumpId": jump_id,
        "frame": m.frame,
        "params": [_jnum(float(p)) for p in params],
        "type": "SimpleItem",
    }
    if m.frame in (0, 3):
        item["AMSLAltAboveTerrain"] = None
        item["Altitude"] = m.z
        item["AltitudeMode"] = ALT_MODE_AMSL if m.frame == FRAME_GLOBAL else ALT_MODE_RELATIVE
    return item


def plan_dict(route: Route) -> dict:
    """The ``.plan`` JSON document of a route."""
    items = [_simple_item(m, k + 1) for k, m in enumerate(to_mavlink(route.items, route.home))]
    fence = route.geofence
    return {
        "fileType": "Plan",
        "geoFence": {
            "circles": [
                {"circle": {"center": [c.lat, c.lon], "radius": c.radius}, "inclusion": c.inclusion, "version": 1}
                for c in fence.circles
            ],
            "polygons": [
                {"inclusion": p.inclusion, "polygon": [[lat, lon] for lat, lon in p.points], "version": 1}
                for p in fence.polygons
            ],
            "version": 2,
        },
        "groundStation": "uavdepth",
        "mission": {
            "cruiseSpeed": route.cruise_speed,
            "firmwareType": PX4_FIRMWARE,
            "globalPlanAltitudeMode": ALT_MODE_RELATIVE,
            "hoverSpeed": route.cruise_speed,
            "items": items,
            "plannedHomePosition": [route.home.lat, route.home.lon, route.home.alt],
            "vehicleType": MULTIROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [[r.lat, r.lon, r.alt] for r in route.rally], "version": 2},
        "version": 1,
    }


def dumps_plan(route: Route) -> str:
    return json.dumps(plan_dict(route), indent=4, allow_nan=False) + "\n"


def write_plan(route: Route, path: str | Path) -> None:
    Path(path).write_text(dumps_plan(route), encoding="utf-8")


# ---------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, message: str) -> UserError:
        return UserError(f"{self.source}: {where}: {message}" if where else f"{self.source}: {message}")

    def get(self, obj: dict, key: str, where: str, kind=None):
        if not isinstance(obj, dict) or key not in obj:
            return self._missing(where, key)
        value = obj[key]
        if kind is not None and not isinstance(value, kind):
            name = {list: "a list", dict: "an object", int: "an integer"}.get(kind, str(kind))
            raise self.fail(f"{where}.{key}" if where else key, f"expected {name}, got {json.dumps(value)[:40]}")
        return value

    def _missing(self, where: str, key: str):
        raise self.fail(f"{where}.{key}" if where else key, "required key is missing")

    def number(self, v, where: str) -> float:
        if v is None:
            return math.nan
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where, f"expected a number, got {json.dumps(v)[:40]}")
        return float(v)

    def simple(self, item: dict, where: str) -> MavItem:
        command = self.get(item, "command", where, int)
        frame = self.get(item, "frame", where, int)
        params = self.get(item, "params", where, list)
        if len(params) != 7:
            raise self.fail(f"{where}.params", f"expected 7 params, got {len(params)}")
        p = [self.number(v, f"{where}.params[{i}]") for i, v in enumerate(params)]
        for i in (4, 5):  # lat/lon of a global item must be numbers
            if math.isnan(p[i]):
                p[i] = 0.0
        if math.isnan(p[6]):
            p[6] = 0.0
        auto = item.get("autoContinue", True)
        return MavItem(command, frame, (p[0], p[1], p[2], p[3]), p[4], p[5], p[6], bool(auto))

    def items(self, items: list, where: str) -> list[MavItem]:
        out: list[MavItem] = []
        for i, item in enumerate(items):
            w = f"{where}[{i}]"
            kind = self.get(item, "type", w, str)
            if kind == "SimpleItem":
                out.append(self.simple(item, w))
            elif kind == "ComplexItem":
                ctype = item.get("complexItemType")
                if ctype in ("survey", "CorridorScan"):
                    ts = self.get(item, "TransectStyleComplexItem", w, dict)
                    flat = self.get(ts, "Items", f"{w}.TransectStyleComplexItem", list)
                    out.extend(self.items(flat, f"{w}.TransectStyleComplexItem.Items"))
                else:
                    raise self.fail(
                        w,
                        f"complex item {ctype!r} has no flattened waypoints in the file; "
                        "only survey and CorridorScan can be imported (convert it to waypoints in QGC)",
                    )
            else:
                raise self.fail(f"{w}.type", f"unknown item type {kind!r}; expected SimpleItem or ComplexItem")
        return out


def loads_plan(text: str, source: str = "<plan>") -> Route:
    """Parse a ``.plan`` document; every problem is a UserError naming the file and the field."""
    r = _Reader(source)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise r.fail(
            "", f"not valid JSON (line {exc.lineno}: {exc.msg}) — is it a QGroundControl .plan file?"
        ) from None
    if not isinstance(doc, dict):
        raise r.fail("", "a .plan file must be a JSON object")
    ftype = doc.get("fileType")
    if ftype != "Plan":
        raise r.fail("fileType", f"is {ftype!r}, expected 'Plan' — is this a QGroundControl .plan file?")
    if doc.get("version") != 1:
        raise r.fail("version", f"{doc.get('version')!r} is not supported (expected 1, as QGroundControl writes)")
    mission = r.get(doc, "mission", "", dict)
    if mission.get("version") != 2:
        raise r.fail("mission.version", f"{mission.get('version')!r} is not supported (expected 2)")
    home_pos = r.get(mission, "plannedHomePosition", "mission", list)
    if len(home_pos) != 3:
        raise r.fail("mission.plannedHomePosition", "expected [lat, lon, alt]")
    lat, lon, alt = (r.number(v, "mission.plannedHomePosition") for v in home_pos)
    try:
        home = GeoPoint(lat, lon, 0.0 if math.isnan(alt) else alt)
    except ValueError as exc:
        raise r.fail("mission.plannedHomePosition", str(exc)) from None
    mav = r.items(r.get(mission, "items", "mission", list), "mission.items")
    cruise = mission.get("hoverSpeed") or mission.get("cruiseSpeed") or 8.0

    polygons, circles = [], []
    fence = doc.get("geoFence") or {}
    for i, p in enumerate(fence.get("polygons", [])):
        w = f"geoFence.polygons[{i}]"
        pts = r.get(p, "polygon", w, list)
        if len(pts) < 3:
            raise r.fail(f"{w}.polygon", f"needs at least 3 points, got {len(pts)}")
        polygons.append(
            FencePolygon(tuple((r.number(a, w), r.number(b, w)) for a, b in pts), bool(p.get("inclusion", True)))
        )
    for i, c in enumerate(fence.get("circles", [])):
        w = f"geoFence.circles[{i}]"
        circ = r.get(c, "circle", w, dict)
        centre = r.get(circ, "center", f"{w}.circle", list)
        radius = r.number(r.get(circ, "radius", f"{w}.circle"), f"{w}.circle.radius")
        circles.append(
            FenceCircle(r.number(centre[0], w), r.number(centre[1], w), radius, bool(c.get("inclusion", True)))
        )
    rally = []
    for i, pt in enumerate((doc.get("rallyPoints") or {}).get("points", [])):
        w = f"rallyPoints.points[{i}]"
        if not isinstance(pt, list) or len(pt) != 3:
            raise r.fail(w, "expected [lat, lon, alt]")
        rally.append(RallyPoint(lat=r.number(pt[0], w), lon=r.number(pt[1], w), alt=r.number(pt[2], w)))
    try:
        items = from_mavlink(mav, home)
    except ValueError as exc:
        raise r.fail("mission.items", str(exc)) from None
    return Route(
        home=home,
        items=tuple(items),
        geofence=Geofence(polygons=tuple(polygons), circles=tuple(circles)),
        rally=tuple(rally),
        cruise_speed=float(cruise),
        name=Path(source).stem,
    )


def read_plan(path: str | Path) -> Route:
    return loads_plan(read_text_file(path), str(path))
