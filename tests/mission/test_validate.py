"""Validation: geofence zones, altitude/distance/speed limits, endurance with reserve, structure, --strict."""

import pytest

from mission import route_from_spec
from mission.spec import (
    FenceCircle,
    FencePolygon,
    Geofence,
    Home,
    MissionSpec,
    RtlItem,
    SpeedItem,
    TakeoffItem,
    WaypointItem,
)
from mission.validate import errors, validate_route

HOME = Home(47.397742, 8.545594, 488.0)
# A square 400 m on a side centred on home (lat/lon), built from metres.
D_LAT, D_LON = 200 / 111_200, 200 / 75_300
SQUARE = (
    (HOME.lat - D_LAT, HOME.lon - D_LON),
    (HOME.lat - D_LAT, HOME.lon + D_LON),
    (HOME.lat + D_LAT, HOME.lon + D_LON),
    (HOME.lat + D_LAT, HOME.lon - D_LON),
)


def _route(*wps, **kw):
    """Take-off, the given items, RTL (no cruise speed item, so item k of ``wps`` is route item k + 1)."""
    spec = MissionSpec(home=HOME, route=(TakeoffItem(alt=20.0), *wps, RtlItem()), command_cruise=False, **kw)
    return route_from_spec(spec)


def test_a_clean_route_has_no_violations():
    route = _route(WaypointItem(north=100.0, east=50.0, alt=30.0), geofence=Geofence(polygons=(FencePolygon(SQUARE),)))
    assert validate_route(route) == []


def test_waypoint_outside_inclusion_fence_names_index_and_coordinates():
    route = _route(
        WaypointItem(north=100.0, east=0.0, alt=30.0),
        WaypointItem(north=300.0, east=0.0, alt=30.0),
        geofence=Geofence(polygons=(FencePolygon(SQUARE),)),
    )
    v = errors(validate_route(route))
    assert [x.index for x in v] == [2, 3]  # the waypoint, and the RTL leg from outside
    assert "outside the geofence's inclusion zone" in v[0].message
    lat, lon, alt = v[0].coords
    assert lat == pytest.approx(route.items[2].lat) and alt == pytest.approx(HOME.alt + 30.0)
    assert str(v[0]).startswith("error: item 2 at (47.40")


def test_leg_through_an_exclusion_circle_is_caught_even_with_both_ends_outside():
    c_lat = HOME.lat + 100 / 111_200
    no_go = FenceCircle(c_lat, HOME.lon, 20.0, inclusion=False)
    route = _route(WaypointItem(north=200.0, east=0.0, alt=30.0), geofence=Geofence(circles=(no_go,)))
    v = errors(validate_route(route))
    assert v and v[0].index == 1 and "crosses a geofence exclusion zone" in v[0].message
    inside = _route(WaypointItem(north=100.0, east=5.0, alt=30.0), geofence=Geofence(circles=(no_go,)))
    assert "inside a geofence exclusion zone" in errors(validate_route(inside))[0].message


def test_self_intersecting_fence_polygon_is_an_error():
    bowtie = (SQUARE[0], SQUARE[2], SQUARE[1], SQUARE[3])
    from mission.route import Route

    route = Route(HOME.geo(), (TakeoffItem(alt=10.0), RtlItem()), geofence=Geofence(polygons=(FencePolygon(bowtie),)))
    v = errors(validate_route(route))
    assert any("self-intersecting" in x.message and x.index is None for x in v)


def test_altitude_distance_and_speed_limits():
    route = _route(
        WaypointItem(north=50.0, east=0.0, alt=150.0),
        WaypointItem(north=700.0, east=0.0, alt=30.0, speed=20.0),
        SpeedItem(speed=25.0),
        max_speed=15.0,
        geofence=Geofence(max_alt=120.0, max_distance=500.0),
    )
    text = " | ".join(str(x) for x in validate_route(route))
    assert "item 2" in text and "above the fence's max_alt 120 m" in text
    assert "beyond the fence's max_distance 500 m" in text
    assert "speed 20 m/s is above max_speed 15 m/s" in text and "speed 25 m/s" in text
    assert len(errors(validate_route(route))) == 4


def test_endurance_with_reserve():
    wp = WaypointItem(north=400.0, east=0.0, alt=30.0)
    duration = _route(wp).duration_s()
    assert validate_route(_route(wp, endurance=duration * 1.5, reserve=0.2)) == []
    eats = validate_route(_route(wp, endurance=duration * 1.1, reserve=0.2))
    assert [x.severity for x in eats] == ["warning"] and "reserve" in eats[0].message
    short = errors(validate_route(_route(wp, endurance=duration * 0.9)))
    assert "longer than the endurance" in short[0].message


def test_structure_warnings_and_strict():
    route = route_from_spec(MissionSpec(home=HOME, route=(WaypointItem(north=10.0, east=0.0, alt=1.0),)))
    v = validate_route(route)
    assert {x.severity for x in v} == {"warning"}
    text = " ".join(x.message for x in v)
    assert "does not start with a takeoff" in text and "hover at the end" in text and "below min_alt" in text
    assert errors(v) == []
    assert len(errors(validate_route(route, strict=True))) == len(v)


def test_empty_route_is_an_error():
    route = route_from_spec(MissionSpec(home=HOME))
    assert errors(validate_route(route))[0].message == "the route has no items"
