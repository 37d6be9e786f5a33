"""Routes that must never be flown: NaN/inf/null or out-of-range numbers, bad .plan/WPL shapes, too many items.

Every one is refused with one message that names the file and the key (or line); a Route object with such a
number cannot even be made, so nothing downstream (exporters, the MAVSDK upload) ever sees one.
"""

import json
import math
import time

import pytest

from flights.common.errors import UserError
from flights.common.frames import GeoPoint
from mission import Route
from mission.formats.qgc import dumps_plan, loads_plan
from mission.formats.wpl import dumps_wpl, loads_wpl
from mission.plan import PlanError, route_from_spec
from mission.spec import (
    MAX_ROUTE_ITEMS,
    CorridorItem,
    FenceCircle,
    FencePolygon,
    Geofence,
    Home,
    LoiterItem,
    MavlinkItem,
    MissionSpec,
    OrbitItem,
    RallyPoint,
    RtlItem,
    SpeedItem,
    SurveyItem,
    TakeoffItem,
    WaypointItem,
)

HOME = GeoPoint(47.397742, 8.545594, 488.0)
NAN, INF = float("nan"), float("inf")


def _route(**kw) -> Route:
    items = (
        TakeoffItem(alt=30.0),
        WaypointItem(lat=47.3982, lon=8.5459, alt=30.0, speed=6.0),
        LoiterItem(lat=47.3985, lon=8.5462, alt=35.0, time=5.0),
        RtlItem(),
    )
    square = ((47.396, 8.543), (47.400, 8.543), (47.400, 8.548), (47.396, 8.548))
    fence = Geofence(polygons=(FencePolygon(square),), circles=(FenceCircle(47.3977, 8.5456, 800.0),))
    return Route(HOME, kw.pop("items", items), geofence=fence, rally=(RallyPoint(lat=47.398, lon=8.546),), **kw)


# ---------------------------------------------------------------------------
# The Route itself: the one place every route passes through
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "build, words",
    [
        (lambda: _route(items=(WaypointItem(lat=NAN, lon=8.5, alt=30.0),)), "items[0] (waypoint): lat nan"),
        (lambda: _route(items=(WaypointItem(lat=47.0, lon=INF, alt=30.0),)), "items[0] (waypoint): lon inf"),
        (lambda: _route(items=(WaypointItem(lat=91.0, lon=8.5, alt=30.0),)), "lat 91.0 is outside [-90, 90]"),
        (lambda: _route(items=(WaypointItem(lat=47.0, lon=-181.0, alt=30.0),)), "lon -181.0 is outside [-180, 180]"),
        (lambda: _route(items=(WaypointItem(lat=47.0, lon=8.5, alt=NAN),)), "items[0] (waypoint): alt nan"),
        (lambda: _route(items=(SpeedItem(speed=INF),)), "items[0] (speed): speed inf"),
        (lambda: _route(items=(TakeoffItem(alt=NAN),)), "items[0] (takeoff): alt nan"),
        (lambda: _route(items=(MavlinkItem(command=31000, frame=3, x=95.0),)), "items[0] (mavlink): x 95.0"),
        (lambda: _route(items=(MavlinkItem(command=183, params=(INF, None, None, None)),)), "params[0] inf"),
        (lambda: Route(HOME, (RtlItem(),), rally=(RallyPoint(lat=91.0, lon=8.5),)), "rally[0]: lat 91.0"),
        (lambda: Route(HOME, (RtlItem(),), rally=(RallyPoint(lat=47.0, lon=8.5, alt=NAN),)), "rally[0]: alt nan"),
        (
            lambda: Route(HOME, (RtlItem(),), geofence=Geofence(circles=(FenceCircle(NAN, 8.5, 10.0),))),
            "geofence.circles[0]: lat nan",
        ),
        (
            lambda: Route(HOME, (RtlItem(),), geofence=Geofence(polygons=(FencePolygon(((47, 8), (47, 9), (91, 9))),))),
            "geofence.polygons[0].points[2]: lat 91",
        ),
        (lambda: Route(GeoPoint(47.0, 8.0, NAN), (RtlItem(),)), "home: alt nan"),
        (lambda: _route(cruise_speed=NAN), "cruise_speed nan"),
        (lambda: _route(cruise_speed=0.0), "cruise_speed 0.0 must be positive"),
        (lambda: _route(endurance=INF), "endurance inf"),
    ],
)
def test_a_route_with_a_bad_number_cannot_exist(build, words):
    with pytest.raises(ValueError) as err:
        build()
    assert words in str(err.value)


def test_a_route_has_at_most_max_route_items():
    Route(HOME, (RtlItem(),) * MAX_ROUTE_ITEMS)
    with pytest.raises(ValueError, match=rf"{MAX_ROUTE_ITEMS + 1} items; a route may have at most {MAX_ROUTE_ITEMS}"):
        Route(HOME, (RtlItem(),) * (MAX_ROUTE_ITEMS + 1))


# ---------------------------------------------------------------------------
# .plan files
# ---------------------------------------------------------------------------


def _plan_doc() -> dict:
    return json.loads(dumps_plan(_route()))


def _wp(doc: dict) -> int:
    """The index in mission.items of the first waypoint."""
    return next(k for k, it in enumerate(doc["mission"]["items"]) if it["command"] == 16)


def _set(path):
    """An edit that sets a key path (a list of keys/indices; the last may be a callable index) to a value."""

    def edit(doc, value):
        obj = doc
        keys = [k(doc) if callable(k) else k for k in path]
        for k in keys[:-1]:
            obj = obj[k]
        obj[keys[-1]] = value

    return edit


WP = ["mission", "items", _wp, "params"]


@pytest.mark.parametrize(
    "path, value, words",
    [
        (WP + [4], None, "mission.items[{wp}].params[4]: latitude is null"),
        (WP + [5], None, "mission.items[{wp}].params[5]: longitude is null"),
        (WP + [4], NAN, "mission.items[{wp}].params[4]: latitude is NaN"),
        (WP + [5], INF, "mission.items[{wp}].params[5]: longitude is Infinity"),
        (WP + [6], None, "mission.items[{wp}].params[6]: altitude is null"),
        (WP + [4], 91.0, "mission.items[{wp}].params[4]: latitude 91.0 is outside [-90, 90]"),
        (WP + [5], 200.0, "mission.items[{wp}].params[5]: longitude 200.0 is outside [-180, 180]"),
        (WP + [0], INF, "mission.items[{wp}].params[0]: Infinity is not a number a vehicle can fly"),
        (WP + [0], "x", "mission.items[{wp}].params[0]: expected a number"),
        (["mission", "plannedHomePosition", 0], None, "mission.plannedHomePosition[0]: latitude is null"),
        (["mission", "plannedHomePosition", 1], 181.0, "mission.plannedHomePosition[1]: longitude 181.0 is outside"),
        (["mission", "plannedHomePosition", 2], NAN, "mission.plannedHomePosition[2]: altitude is NaN"),
        (["mission", "hoverSpeed"], "fast", 'mission.hoverSpeed: expected a number, got "fast"'),
        (["mission", "hoverSpeed"], NAN, "mission.hoverSpeed: NaN is not a speed"),
        (["mission", "hoverSpeed"], -3, "mission.hoverSpeed: -3 is not a speed"),
        (["mission", "cruiseSpeed"], [5], "mission.cruiseSpeed: expected a number"),
        (["geoFence"], [], "geoFence: expected an object, got []"),
        (["geoFence", "polygons"], {}, "geoFence.polygons: expected a list"),
        (["geoFence", "polygons", 0, "polygon", 1], [47.0, 8.5, 10.0], "geoFence.polygons[0].polygon[1]: expected"),
        (["geoFence", "polygons", 0, "polygon", 2], [None, 8.5], "geoFence.polygons[0].polygon[2][0]: latitude is"),
        (["geoFence", "polygons", 0, "polygon", 0], [91, 8.5], "geoFence.polygons[0].polygon[0][0]: latitude 91"),
        (["geoFence", "circles", 0, "circle", "center"], [47.0], "geoFence.circles[0].circle.center: expected"),
        (["geoFence", "circles", 0, "circle", "center"], [NAN, 8.5], "geoFence.circles[0].circle.center[0]: lat"),
        (["geoFence", "circles", 0, "circle", "radius"], None, "geoFence.circles[0].circle.radius: radius is null"),
        (["geoFence", "circles", 0, "circle", "radius"], -5, "geoFence.circles[0].circle.radius: -5"),
        (["geoFence", "circles", 0], "round", "geoFence.circles[0]: expected an object"),
        (["rallyPoints", "points", 0], [91.0, 8.5, 30.0], "rallyPoints.points[0][0]: latitude 91.0 is outside"),
        (["rallyPoints", "points", 0, 2], None, "rallyPoints.points[0][2]: altitude is null"),
        (["rallyPoints"], [[47.0, 8.5, 30.0]], "rallyPoints: expected an object"),
        (["mission", "items", 0], "takeoff", "mission.items[0]: expected an object"),
    ],
)
def test_bad_plan_values_name_the_key(path, value, words):
    doc = _plan_doc()
    wp = _wp(doc)
    _set(path)(doc, value)
    text = json.dumps(doc)  # NaN and Infinity as Python's json writes them (and json.loads reads them)
    with pytest.raises(UserError) as err:
        loads_plan(text, "bad.plan")
    message = str(err.value)
    assert message.startswith("bad.plan: ") and "\n" not in message
    assert words.format(wp=wp) in message, message


def test_a_plan_nested_100k_deep_is_a_message_not_a_recursion_error():
    text = '{"fileType": "Plan", "version": 1, "mission": ' + "[" * 100_000 + "]" * 100_000 + "}"
    with pytest.raises(UserError, match=r"deep\.plan: nested too deeply"):
        loads_plan(text, "deep.plan")


def test_a_plan_with_too_many_items_is_refused():
    doc = _plan_doc()
    rtl = {"type": "SimpleItem", "command": 20, "frame": 2, "params": [0] * 7, "autoContinue": True}
    doc["mission"]["items"] = [rtl] * (MAX_ROUTE_ITEMS + 1)
    with pytest.raises(UserError, match=rf"big\.plan: mission\.items: .*at most {MAX_ROUTE_ITEMS}"):
        loads_plan(json.dumps(doc), "big.plan")


def test_null_params_of_a_loiter_or_camera_item_stay_raw_not_nan():
    """QGC writes NaN params as null; where a typed item would get a NaN field the item stays a raw one."""
    doc = _plan_doc()
    loiter = next(it for it in doc["mission"]["items"] if it["command"] == 19)
    loiter["params"][0] = None  # NAV_LOITER_TIME with no time
    route = loads_plan(json.dumps(doc), "q.plan")
    raw = [i for i in route.items if isinstance(i, MavlinkItem)]
    assert len(raw) == 1 and raw[0].command == 19 and raw[0].params[0] is None
    again = loads_plan(dumps_plan(route), "q.plan")
    assert again.items == route.items


# ---------------------------------------------------------------------------
# WPL files
# ---------------------------------------------------------------------------


def _wpl_lines() -> list[str]:
    return dumps_wpl(_route()).splitlines()


@pytest.mark.parametrize(
    "line, field, value, words",
    [
        (3, 8, "nan", "bad.waypoints:4: latitude is nan"),
        (3, 9, "inf", "bad.waypoints:4: longitude is inf"),
        (3, 10, "nan", "bad.waypoints:4: altitude is nan"),
        (3, 8, "91.0", "bad.waypoints:4: latitude 91.0 is outside [-90, 90]"),
        (3, 9, "-180.5", "bad.waypoints:4: longitude -180.5 is outside [-180, 180]"),
        (3, 4, "inf", "bad.waypoints:4: P1 inf is not a number a vehicle can fly"),
        (1, 10, "nan", "bad.waypoints:2: home: altitude is nan"),
        (1, 8, "nan", "bad.waypoints:2: home: latitude is nan"),
    ],
)
def test_bad_wpl_values_name_the_line(line, field, value, words):
    lines = _wpl_lines()
    fields = lines[line].split("\t")
    fields[field] = value
    lines[line] = "\t".join(fields)
    with pytest.raises(UserError) as err:
        loads_wpl("\n".join(lines) + "\n", "bad.waypoints")
    assert words in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_nan_params_stay_allowed_in_wpl():
    """NaN in P1..P4 is MAVLink's "unset" (a waypoint's yaw): still read, and the round trip is exact."""
    route = _route()
    text = dumps_wpl(route)
    assert "\tnan\t" in text
    assert loads_wpl(text, "ok.waypoints").items == route.items


def test_a_wpl_with_too_many_lines_is_refused():
    head = _wpl_lines()[:2]
    rtl = "\t".join(["1", "0", "2", "20", *["0.0"] * 7, "1"])
    text = "\n".join(head + [rtl] * (3 * MAX_ROUTE_ITEMS + 1)) + "\n"
    with pytest.raises(UserError, match=rf"big\.waypoints: .*at most {MAX_ROUTE_ITEMS}"):
        loads_wpl(text, "big.waypoints")


def test_good_files_still_round_trip():
    route = _route()
    assert loads_plan(dumps_plan(route), "r.plan").items == route.items
    assert loads_wpl(dumps_wpl(route), "r.waypoints").items == route.items
    assert not math.isnan(loads_plan(dumps_plan(route), "r.plan").home.alt)


# ---------------------------------------------------------------------------
# Planners: refuse before making more items than a route may hold
# ---------------------------------------------------------------------------

SPEC_HOME = Home(47.397742, 8.545594, 488.0)


@pytest.mark.parametrize(
    "item, words",
    [
        (  # 1 m up with a 1° camera: 0.9 mm between lines over 2 km would be 2.3 million lines
            SurveyItem(polygon_ne=((0, 0), (0, 2000), (2000, 2000), (2000, 0)), alt=1.0, hfov_deg=1.0),
            "survey: ",
        ),
        (OrbitItem(north=0.0, east=0.0, radius=10000.0, laps=100.0, max_chord_error=0.01), "orbit: "),
        (CorridorItem(path_ne=((0, 0), (500, 0)), width=10000.0, alt=1.0, hfov_deg=1.0), "corridor: "),
    ],
)
def test_planners_refuse_more_items_than_a_route_may_hold_quickly(item, words):
    start = time.monotonic()
    with pytest.raises(PlanError) as err:
        route_from_spec(MissionSpec(home=SPEC_HOME, route=(TakeoffItem(alt=20.0), item)))
    assert str(err.value).startswith(words) and f"the {MAX_ROUTE_ITEMS} items a route may have" in str(err.value)
    assert time.monotonic() - start < 10


def test_a_corridor_that_breaks_apart_at_a_sharp_turn_is_a_plan_error():
    corridor = CorridorItem(path_ne=((0, 0), (60, 0), (-7_199_836, 60)), width=20.0, alt=30.0)
    with pytest.raises(PlanError, match="breaks apart at a sharp turn"):
        route_from_spec(MissionSpec(home=SPEC_HOME, route=(corridor,)))


def test_a_planned_route_out_of_range_is_a_plan_error_naming_the_item():
    with pytest.raises(PlanError, match=r"items\[1\] \(waypoint\): lat nan is not a finite number"):
        route_from_spec(MissionSpec(home=SPEC_HOME, route=(WaypointItem(north=1e300, east=5.0),)))
