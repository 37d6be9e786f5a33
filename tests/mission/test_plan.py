"""Planners: survey spacing, containment and coverage; orbit and corridor geometry; the route model."""

import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from flights.common.config import parse_yaml
from flights.common.frames import GeoPoint
from flights.spec import load_demo_spec
from mission import Route, route_from_spec
from mission.plan import PlanError, footprint, line_spacing, survey_lines, to_local, trigger_distance
from mission.spec import (
    CameraItem,
    CorridorItem,
    Home,
    MissionSpec,
    OrbitItem,
    SpeedItem,
    SurveyItem,
    TakeoffItem,
    WaypointItem,
)

HOME = Home(47.397742, 8.545594, 488.0)
# An irregular, non-convex area (north, east metres of home).
AREA_NE = ((20.0, 20.0), (30.0, 220.0), (110.0, 160.0), (190.0, 230.0), (170.0, 10.0), (90.0, 60.0))


def _survey(**kw):
    item = SurveyItem(polygon_ne=AREA_NE, **{"alt": 40.0, "angle_deg": 30.0, **kw})
    return item, route_from_spec(MissionSpec(home=HOME, route=(TakeoffItem(alt=40.0), item)))


def _lines_en(route: Route) -> list[np.ndarray]:
    """The survey's flown lines, (east, north) metres, in order: consecutive waypoint pairs."""
    wps = [i for i in route.items if isinstance(i, WaypointItem)]
    en = to_local(route.home, [(w.lat, w.lon) for w in wps])
    return [en[k : k + 2] for k in range(0, len(en), 2)]


def _area() -> Polygon:
    return Polygon([(e, n) for n, e in AREA_NE])


def test_survey_spacing_follows_the_footprint_formula():
    item, route = _survey(hfov_deg=60.0, side_overlap=0.6)
    expected = 2 * 40.0 * math.tan(math.radians(30.0)) * (1 - 0.6)
    assert line_spacing(40.0, 60.0, 0.6) == pytest.approx(expected)
    lines = _lines_en(route)
    theta = math.radians(30.0)
    across = np.array([math.cos(theta), -math.sin(theta)])  # perpendicular to the line direction
    offsets = sorted({round(float(seg[0] @ across), 3) for seg in lines})
    gaps = np.diff(offsets)
    assert len(gaps) >= 5
    assert np.allclose(gaps, expected, atol=0.01)
    # The camera fires every along-track footprint less the front overlap.
    cam = [i for i in route.items if isinstance(i, CameraItem)]
    assert cam[0].value == pytest.approx(trigger_distance(40.0, item.vfov_deg, item.front_overlap), abs=1e-3)
    assert cam[-1].value == 0.0


def test_every_survey_line_lies_inside_the_polygon():
    item, route = _survey(turnaround=15.0)
    area = _area()
    spacing = line_spacing(item.alt, item.hfov_deg, item.side_overlap)
    inner = survey_lines(area, spacing, item.angle_deg)
    assert len(inner) >= 5
    for seg in inner:
        assert area.buffer(1e-6).contains(shapely.LineString(seg))
    # The flown legs are those lines, extended (outside the polygon) by the turnaround and
    # as far as their swath still needs photos.
    flown = _lines_en(route)
    assert len(flown) == len(inner)
    for leg in flown:
        u = (leg[1] - leg[0]) / np.linalg.norm(leg[1] - leg[0])
        # (Where a notch is narrower than the swath, a leg may run on over the next piece of its line.)
        match = [s for s in inner if shapely.LineString(leg).buffer(1e-3).contains(shapely.LineString(s))]
        assert match
        ends = [sorted(m @ u) for m in match]  # its own line has the turnaround on both sides (mm: via lat/lon)
        assert any(s0 - leg[0] @ u >= 15.0 - 0.01 and leg[1] @ u - s1 >= 15.0 - 0.01 for s0, s1 in ends)
        assert not area.buffer(-0.5).contains(shapely.Point(leg[0]))


@pytest.mark.parametrize("crosshatch", [False, True])
def test_footprints_cover_at_least_99_percent_of_the_polygon(crosshatch):
    item, route = _survey(crosshatch=crosshatch, side_overlap=0.3, front_overlap=0.6)
    w, h = footprint(item.alt, item.hfov_deg), footprint(item.alt, item.vfov_deg)
    step = trigger_distance(item.alt, item.vfov_deg, item.front_overlap)
    shots = []
    for seg in _lines_en(route):
        length = np.linalg.norm(seg[1] - seg[0])
        u = (seg[1] - seg[0]) / length
        v = np.array([-u[1], u[0]])
        for s in np.arange(0.0, length + 1e-9, step):
            c = seg[0] + u * s
            corners = [c + a * u * h / 2 + b * v * w / 2 for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            shots.append(Polygon(corners))
    covered = shapely.union_all(shots)
    area = _area()
    x0, y0, x1, y1 = area.bounds
    xs, ys = np.meshgrid(np.arange(x0, x1, 0.5), np.arange(y0, y1, 0.5))
    inside = shapely.contains_xy(area, xs, ys)
    hit = shapely.contains_xy(covered, xs[inside], ys[inside])
    assert inside.sum() > 50_000
    assert hit.mean() >= 0.99, hit.mean()


def test_crosshatch_flies_a_second_pattern_at_right_angles():
    _, single = _survey()
    _, double = _survey(crosshatch=True)
    assert double.length_m() > 1.7 * single.length_m()
    headings = set()
    for seg in _lines_en(double):
        d = seg[1] - seg[0]
        headings.add(round(math.degrees(math.atan2(d[0], d[1])) % 180.0))
    assert headings == {30, 120}


def test_survey_starts_at_the_corner_nearest_the_vehicle():
    _, route = _survey()
    lines = _lines_en(route)
    first = lines[0][0]
    # The pattern can begin at either end of its first or its last line.
    candidates = np.vstack([lines[0], lines[-1]])
    assert np.linalg.norm(first) == pytest.approx(np.linalg.norm(candidates, axis=1).min())
    # On a rectangle, that is the corner nearest home (here the south-west one, less the turnaround).
    rect = SurveyItem(polygon_ne=((50.0, 40.0), (50.0, 240.0), (150.0, 240.0), (150.0, 40.0)), alt=40.0, turnaround=0.0)
    wp = next(i for i in route_from_spec(MissionSpec(home=HOME, route=(rect,))).items if isinstance(i, WaypointItem))
    n, e, _ = route_from_spec(MissionSpec(home=HOME, route=(wp,))).ned(wp)
    spacing = line_spacing(40.0, rect.hfov_deg, rect.side_overlap)
    assert n == pytest.approx(50.0, abs=1e-3) and 40.0 < e <= 40.0 + spacing / 2 + 1e-3


def test_self_intersecting_survey_polygon_is_refused():
    bowtie = ((0.0, 0.0), (100.0, 100.0), (0.0, 100.0), (100.0, 0.0))
    with pytest.raises(PlanError, match="self-intersecting"):
        route_from_spec(MissionSpec(home=HOME, route=(SurveyItem(polygon_ne=bowtie, alt=50.0),)))


def test_orbit_points_lie_on_the_circle_facing_the_centre():
    orbit = OrbitItem(north=100.0, east=-50.0, alt=35.0, radius=40.0, laps=2.0, direction="ccw", speed=6.0)
    route = route_from_spec(MissionSpec(home=HOME, route=(TakeoffItem(alt=35.0), orbit)))
    wps = [i for i in route.items if isinstance(i, WaypointItem)]
    ned = np.array([route.ned(w) for w in wps])
    r = np.hypot(ned[:, 0] - 100.0, ned[:, 1] + 50.0)
    assert np.allclose(r, 40.0, atol=0.01)
    assert np.allclose(ned[:, 2], -35.0, atol=0.01)
    # Chord sagitta within max_chord_error; two full laps end where they began.
    step = np.linalg.norm(np.diff(ned[:, :2], axis=0), axis=1)
    sagitta = 40.0 - np.sqrt(40.0**2 - (step / 2) ** 2)
    assert sagitta.max() <= orbit.max_chord_error + 1e-6
    assert np.linalg.norm(ned[0] - ned[-1]) < 0.01
    # Counter-clockwise seen from above: the bearing from the centre decreases.
    bearing = np.unwrap(np.arctan2(ned[:, 1] + 50.0, ned[:, 0] - 100.0))
    assert bearing[-1] - bearing[0] == pytest.approx(-4 * math.pi, abs=1e-6)
    centre = route.home
    assert all(w.yaw_mode == "poi" for w in wps)
    c = to_local(centre, [(wps[0].poi_lat, wps[0].poi_lon)])[0]
    assert c == pytest.approx([-50.0, 100.0], abs=1e-3)
    assert wps[0].speed == 6.0


def test_corridor_passes_are_offsets_of_the_centre_line():
    corridor = CorridorItem(path_ne=((0.0, 0.0), (0.0, 300.0)), width=60.0, passes=3, alt=30.0, turnaround=5.0)
    route = route_from_spec(MissionSpec(home=HOME, route=(TakeoffItem(alt=30.0), corridor)))
    wps = [i for i in route.items if isinstance(i, WaypointItem)]
    ned = np.array([route.ned(w) for w in wps])
    assert sorted({round(float(n), 2) for n in ned[:, 0]}) == [-20.0, 0.0, 20.0]
    # Alternating direction, each extended by the turnaround.
    assert ned[0, 1] == pytest.approx(-5.0, abs=0.01) and ned[1, 1] == pytest.approx(305.0, abs=0.01)
    assert ned[2, 1] == pytest.approx(305.0, abs=0.01) and ned[3, 1] == pytest.approx(-5.0, abs=0.01)
    auto = CorridorItem(path_ne=((0.0, 0.0), (0.0, 300.0)), width=60.0, alt=30.0)
    n_auto = (
        len([i for i in route_from_spec(MissionSpec(home=HOME, route=(auto,))).items if isinstance(i, WaypointItem)])
        // 2
    )
    assert n_auto == math.ceil(60.0 / line_spacing(30.0, auto.hfov_deg, auto.side_overlap))


def test_finish_modes_bring_the_vehicle_home():
    base = (TakeoffItem(alt=20.0), WaypointItem(north=50.0, east=0.0, alt=20.0))
    for finish, last in (("rtl", "rtl"), ("land_here", "land"), ("land_home", "land")):
        route = route_from_spec(MissionSpec(home=HOME, route=base, finish=finish))
        assert route.items[-1].TYPE == last
        end = route.path_ned()[-1]
        if finish != "land_here":
            assert np.allclose(end, 0.0, atol=1e-6)
        else:
            assert end == pytest.approx([50.0, 0.0, 0.0], abs=1e-3)


def test_demo_route_length_duration_bbox():
    route = route_from_spec(load_demo_spec().mission)
    # take-off 30 m, 79 m to the park corner, 207 + 221 + 207 + 221 m of streets with climbs, RTL 79 m and descent 35 m.
    assert 1075 < route.length_m() < 1085
    legs = 1080.0 / 8.0
    assert legs + 3.0 < route.duration_s() < legs + 3.0 + 80  # loiter 3 s; take-off, landing, corners cost time
    box = route.bbox()
    assert box.min_lat == pytest.approx(route.home.lat) and box.min_lon == pytest.approx(
        route.home.lon
    )  # home is the SW corner
    assert (box.max_lat - route.home.lat) * 111_200 == pytest.approx(263.0, rel=0.01)  # 263 m north
    assert route.max_alt() == 40.0
    enu = route.enu()
    assert enu[0] == pytest.approx([56.0, 56.0, 30.0], abs=1e-2)  # mm: the earth curves away from the tangent plane


def test_route_normalises_north_east_and_speed_items():
    home = GeoPoint(47.0, 8.0, 400.0)
    route = Route(home, (WaypointItem(north=100.0, east=0.0), SpeedItem(speed=4.0), SpeedItem(speed=5.0)))
    wp = route.items[0]
    assert wp.north is None and wp.lat > 47.0 and wp.speed == 4.0
    assert route.items[1] == SpeedItem(speed=5.0)
    with pytest.raises(TypeError, match="expand planners"):
        Route(home, (SurveyItem(polygon_ne=AREA_NE),))


def test_planner_items_load_from_yaml_with_errors_located():
    from flights.common.config import ConfigError, build

    text = "home: {lat: 47, lon: 8}\nroute:\n  - {type: orbit, north: 1, east: 2, radius: 0}\n"
    with pytest.raises(ConfigError, match=r"x.yaml:3: route\[0\].radius: 0.0 is out of range \[1, 10000\]"):
        build(MissionSpec, parse_yaml(text, "x.yaml").data, parse_yaml(text, "x.yaml"))


def test_distance_to_path_is_the_cross_track_error():
    route = route_from_spec(
        MissionSpec(home=HOME, route=(TakeoffItem(alt=10.0), WaypointItem(north=100.0, east=0.0, alt=10.0)))
    )
    d = route.distance_to_path([[50.0, 3.0, -10.0], [0.0, 0.0, -5.0], [120.0, 0.0, -10.0], [50.0, 0.0, -14.0]])
    assert d == pytest.approx([3.0, 0.0, 20.0, 4.0], abs=0.02)


def test_land_home_keeps_the_last_altitude_above_home_for_amsl_items():
    last = WaypointItem(north=50.0, east=0.0, alt=HOME.alt + 25.0, alt_mode="amsl")
    route = route_from_spec(MissionSpec(home=HOME, route=(TakeoffItem(alt=20.0), last), finish="land_home"))
    back_home = route.items[-2]
    assert back_home.alt_mode == "relative" and back_home.alt == pytest.approx(25.0)


def test_cruise_speed_is_commanded_once_before_the_first_leg():
    spec = MissionSpec(home=HOME, route=(TakeoffItem(alt=20.0), WaypointItem(north=50.0, east=0.0)), cruise_speed=6.5)
    items = route_from_spec(spec).items
    assert [i.TYPE for i in items] == ["takeoff", "speed", "waypoint"] and items[1].speed == 6.5
    own = MissionSpec(home=HOME, route=(SpeedItem(speed=3.0), WaypointItem(north=50.0, east=0.0)))
    assert [i.TYPE for i in route_from_spec(own).items] == ["speed", "waypoint"]
    # Re-planning a planned route (as a YAML export does) adds nothing.
    again = MissionSpec(home=HOME, route=items, command_cruise=False)
    assert route_from_spec(again).items == items


def test_landing_time_follows_px4_descent_profile():
    from mission.route import _landing_time

    # 30 m: 20 m at 1.5 m/s, 10 -> 5 m slowing to 0.7 m/s, 5 m at 0.7 m/s.
    expected = 20 / 1.5 + (5 / 0.8) * math.log(1.5 / 0.7) + 5 / 0.7
    assert _landing_time(30.0, 1.5) == pytest.approx(expected)
    assert _landing_time(3.0, 1.5) == pytest.approx(3.0 / 0.7)


@settings(max_examples=15, deadline=None)
@given(
    corners=st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=4, max_size=8),
    alt=st.floats(20, 60),
    angle=st.floats(0, 180),
    side=st.floats(0.5, 0.8),
    front=st.floats(0.6, 0.85),
)
def test_any_convex_area_is_covered_and_lines_stay_inside(corners, alt, angle, side, front):
    from shapely.geometry import MultiPoint

    hull = MultiPoint(corners).convex_hull
    assume(hull.geom_type == "Polygon" and hull.area > 2000)
    ne = tuple((y, x) for x, y in np.asarray(hull.exterior.coords)[:-1])
    item = SurveyItem(polygon_ne=ne, alt=alt, angle_deg=angle, side_overlap=side, front_overlap=front, turnaround=0.0)
    route = route_from_spec(MissionSpec(home=HOME, route=(item,), command_cruise=False))
    spacing = line_spacing(alt, item.hfov_deg, side)
    for seg in survey_lines(hull, spacing, angle):
        assert hull.buffer(1e-6).contains(shapely.LineString(seg))
    lines = _lines_en(route)  # the flown legs: the lines, extended where their swath needs photos
    w, h = footprint(alt, item.hfov_deg), footprint(alt, item.vfov_deg)
    step = trigger_distance(alt, item.vfov_deg, front)
    shots = []
    for a, b in lines:
        length = max(np.linalg.norm(b - a), 1e-9)
        u = (b - a) / length
        v = np.array([-u[1], u[0]])
        for s in np.append(np.arange(0.0, length, step), length):
            c = a + u * s
            shots.append(Polygon([c + p * u * h / 2 + q * v * w / 2 for p, q in ((-1, -1), (1, -1), (1, 1), (-1, 1))]))
    covered = shapely.union_all(shots)
    x0, y0, x1, y1 = hull.bounds
    xs, ys = np.meshgrid(np.arange(x0, x1, 1.0), np.arange(y0, y1, 1.0))
    inside = shapely.contains_xy(hull, xs, ys)
    assert shapely.contains_xy(covered, xs[inside], ys[inside]).mean() >= 0.99


def test_corner_speed_is_an_arc_inside_the_acceptance_radius():
    wp = WaypointItem(north=50.0, east=0.0, alt=10.0, acceptance_radius=2.0)
    route = route_from_spec(MissionSpec(home=HOME, route=(wp,), accel=2.0, command_cruise=False))
    assert route._corner_speed(0, math.pi / 2) == pytest.approx(2.0)  # arc radius 2 m, 2 m/s^2 sideways
    assert route._corner_speed(0, math.radians(20)) == pytest.approx(math.sqrt(4.0 / math.tan(math.radians(10))))
    assert route._corner_speed(0, math.pi) == 0.0  # turning back: stop
    # A 90-degree dog-leg costs time against a straight line of the same length.
    straight = route_from_spec(
        MissionSpec(home=HOME, route=(TakeoffItem(alt=10.0), WaypointItem(north=200.0, east=0.0, alt=10.0)))
    )
    dogleg = route_from_spec(
        MissionSpec(
            home=HOME,
            route=(
                TakeoffItem(alt=10.0),
                WaypointItem(north=100.0, east=0.0, alt=10.0),
                WaypointItem(north=100.0, east=100.0, alt=10.0),
            ),
        )
    )
    assert dogleg.length_m() == pytest.approx(straight.length_m(), abs=0.01)
    assert dogleg.duration_s() > straight.duration_s() + 1.0


def test_planners_without_alt_fly_at_the_routes_altitude_where_they_start():
    """An orbit, corridor or survey without alt inherits the altitude of the item before it (QGC's habit)."""
    home = HOME
    route = route_from_spec(
        MissionSpec(
            home=home,
            route=(
                TakeoffItem(alt=60.0),
                SurveyItem(polygon_ne=((20.0, 20.0), (20.0, 80.0), (80.0, 80.0))),  # at the take-off's 60 m
                WaypointItem(north=0.0, east=100.0, alt=home.alt + 45.0, alt_mode="amsl"),  # 45 m above home
                OrbitItem(north=0.0, east=150.0, radius=30.0),  # at 45 m
                CorridorItem(path_ne=((0.0, 200.0), (0.0, 400.0)), width=20.0, passes=2),  # at 45 m too
                OrbitItem(north=0.0, east=450.0, radius=20.0, alt=25.0),  # its own
            ),
        )
    )
    wps = [i for i in route.items if isinstance(i, WaypointItem)]
    alts = [round(route.alt_relative(w), 6) for w in wps]
    east = [route.ned(w)[1] for w in wps]
    survey = [a for a, e in zip(alts, east) if 1 < e < 95]  # (the finish's waypoint over home is at east 0)
    later = [a for a, e in zip(alts, east) if 99 < e < 430]
    assert set(survey) == {60.0} and len(survey) >= 4
    assert set(later) == {45.0} and len(later) > 10
    assert 25.0 in alts
    # with nothing before it to inherit from, the planner says so instead of guessing
    with pytest.raises(PlanError, match=r"route\[0\] \(orbit\): no alt, and no item before it gives one"):
        route_from_spec(MissionSpec(home=home, route=(OrbitItem(north=10.0, east=0.0, radius=20.0),)))
