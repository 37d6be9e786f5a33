"""GeoJSON export for maps (RFC 7946: [lon, lat, alt] order, WGS84).

One FeatureCollection: the flown path as a LineString (altitudes AMSL),
each positioned item as a numbered Point, home, rally points, and fence
polygons and circles (circles as 64-gon Polygons with their ``radius`` kept
as a property) with ``inclusion`` in their properties.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from flights.common.frames import GeoPoint, enu_to_geodetic, ned_to_geodetic
from mission.route import Route


def _circle_ring(lat: float, lon: float, radius: float, n: int = 64) -> list:
    centre = GeoPoint(lat, lon, 0.0)
    a = np.linspace(0, 2 * math.pi, n + 1)
    geo = enu_to_geodetic(radius * np.sin(a), radius * np.cos(a), 0.0, centre)
    return [[float(g[1]), float(g[0])] for g in geo]


def geojson_dict(route: Route) -> dict:
    feats = []
    path = route.path_ned()
    geo = ned_to_geodetic(path[:, 0], path[:, 1], path[:, 2], route.home)
    feats.append(
        {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": [[float(g[1]), float(g[0]), float(g[2])] for g in geo]},
            "properties": {"kind": "path", "length_m": route.length_m(), "duration_s": route.duration_s()},
        }
    )
    h = route.home
    feats.append(
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [h.lon, h.lat, h.alt]},
            "properties": {"kind": "home"},
        }
    )
    for i, item in enumerate(route.items):
        p = route.point(item)
        if p is None:
            continue
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [p.lon, p.lat, p.alt]},
                "properties": {
                    "kind": "item",
                    "index": i,
                    "type": item.TYPE,
                    "alt_rel_m": route.alt_relative(item) if hasattr(item, "alt") else 0.0,
                },
            }
        )
    for r in route.rally:
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [r.lon, r.lat, h.alt + r.alt]},
                "properties": {"kind": "rally"},
            }
        )
    for poly in route.geofence.polygons:
        ring = [[lon, lat] for lat, lon in poly.points]
        ring.append(ring[0])
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "Polygon", "coordinates": [ring]},
                "properties": {"kind": "fence", "inclusion": poly.inclusion},
            }
        )
    for c in route.geofence.circles:
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "Polygon", "coordinates": [_circle_ring(c.lat, c.lon, c.radius)]},
                "properties": {"kind": "fence", "inclusion": c.inclusion, "radius": c.radius, "center": [c.lon, c.lat]},
            }
        )
    return {"type": "FeatureCollection", "features": feats, "properties": {"name": route.name}}


def write_geojson(route: Route, path: str | Path) -> None:
    Path(path).write_text(json.dumps(geojson_dict(route), indent=1) + "\n", encoding="utf-8")
