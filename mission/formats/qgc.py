"""QGroundControl ``.plan`` files (JSON): mission items, geofence and rally points.

Written as QGC writes them (``fileType: Plan``, ``version: 1``, mission
``version: 2``, PX4 multirotor, one ``SimpleItem`` per MAVLink item from
:func:`mission.mavlink.to_mavlink`, NaN params as ``null``).  Read back by
:mod:`mission.formats.qgc_read`: simple items, and ``survey`` /
``CorridorScan`` complex items as the flattened waypoints QGC stores in their
``TransectStyleComplexItem.Items``, every shape and number checked.

The route's cruise speed travels as ``hoverSpeed`` (a multirotor's cruise);
validation limits (max altitude/distance, endurance) are not part of a
``.plan`` and take their defaults on import.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from mission.mavlink import (
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    MavItem,
    to_mavlink,
)
from mission.route import Route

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
    if m.frame in (FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT):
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


# Reading (every shape and number checked) lives in its own module.
from mission.formats.qgc_read import loads_plan, read_plan  # noqa: E402

__all__ = ["dumps_plan", "loads_plan", "plan_dict", "read_plan", "write_plan"]
