"""The geofence: is the vehicle outside GF_MAX_HOR_DIST / GF_MAX_VER_DIST or the uploaded fence (mission type 1)?

An uploaded fence is inclusion / exclusion polygons (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_*,
param1 = the vertex count, repeated on every vertex) and circles
(MAV_CMD_NAV_FENCE_CIRCLE_*, param1 = the radius), tested in the local
north/east plane: outside every inclusion shape (when there are any) or
inside any exclusion shape is a breach.  The commander reacts (GF_ACTION).
"""

from __future__ import annotations

import math

from flights.common.frames import GeoPoint
from sim.autopilot.items import FENCE_CIRCLE_EXCLUSION, FENCE_CIRCLE_INCLUSION, FENCE_POLYGON_INCLUSION, MissionItem
from sim.autopilot.items import item_north_east as _north_east


class Geofence:
    def __init__(self, params, origin: GeoPoint):
        self.params = params
        self.origin = origin
        self.items: list[MissionItem] = []
        self._shapes = None  # (inclusions, exclusions), built on first use

    def set_fence(self, items: list[MissionItem]) -> None:
        self.items = items
        self._shapes = None

    def breached(self, p, home_ned: tuple[float, float, float]) -> bool:
        """Whether the position ``p`` (local NED) is outside the fence around home (``home_ned``)."""
        P = self.params
        dn, de = p[0] - home_ned[0], p[1] - home_ned[1]
        if P["GF_MAX_HOR_DIST"] > 0 and math.hypot(dn, de) > P["GF_MAX_HOR_DIST"]:
            return True
        if P["GF_MAX_VER_DIST"] > 0 and home_ned[2] - p[2] > P["GF_MAX_VER_DIST"]:
            return True
        if not self.items:
            return False
        if self._shapes is None:
            self._shapes = self._build(self.items)
        from shapely.geometry import Point  # shapely takes ~0.2 s to import: only a vehicle with a fence pays it

        pt = Point(p[0], p[1])
        inclusions, exclusions = self._shapes
        if inclusions and not any(s.contains(pt) for s in inclusions):
            return True
        return any(s.contains(pt) for s in exclusions)

    def _build(self, items: list[MissionItem]):
        from shapely.geometry import Point, Polygon

        inclusions, exclusions = [], []
        i = 0
        while i < len(items):
            it = items[i]
            if it.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
                shape = Point(*_north_east(it, self.origin)).buffer(it.param1)
                (inclusions if it.command == FENCE_CIRCLE_INCLUSION else exclusions).append(shape)
                i += 1
                continue
            count = max(int(it.param1), 1)
            verts = [_north_east(v, self.origin) for v in items[i : i + count]]
            if len(verts) >= 3:
                (inclusions if it.command == FENCE_POLYGON_INCLUSION else exclusions).append(Polygon(verts))
            i += count
        return inclusions, exclusions
