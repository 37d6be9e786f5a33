"""Fuzzing the loaders: valid-looking specs, .plan and WPL files with junk in random places.

Each generated document is a good one with a few mutations: a value replaced by junk (NaN, inf, null,
wrong types, huge or negative numbers) or by another plausible number, a key deleted, a value wrapped
in a list or a mapping.  Every
loader must either load it or raise the project's :class:`UserError` — never another exception, never
a hang — and whatever loads must plan, validate and export (a Route that exists is a flyable one).
"""

import json
import math
from datetime import timedelta

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flights.common.errors import UserError
from flights.common.frames import GeoPoint
from flights.spec import parse_spec
from mission import Route
from mission.formats.qgc import dumps_plan, loads_plan
from mission.formats.wpl import dumps_wpl, loads_wpl
from mission.plan import route_from_spec
from mission.spec import (
    CameraItem,
    FenceCircle,
    FencePolygon,
    Geofence,
    LandItem,
    LoiterItem,
    MavlinkItem,
    RallyPoint,
    RtlItem,
    SpeedItem,
    TakeoffItem,
    WaypointItem,
)
from mission.validate import validate_route

# Bounded: well under a minute for all of them on two busy cores; the deadline is what "no hang" means.
FUZZ = settings(
    max_examples=120,
    deadline=timedelta(seconds=15),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)

NAN, INF = float("nan"), float("inf")
JUNK = st.one_of(
    st.sampled_from([None, True, False, NAN, INF, -INF, 0, -1, -1e9, 1e308, -1e308, 10**30, 1e-320, "", "x", "1e999"]),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.floats(),
    st.text(max_size=6),
    st.lists(st.floats(), max_size=4),
    st.lists(st.integers(-200, 200), min_size=2, max_size=3),
    st.dictionaries(st.sampled_from(["lat", "lon", "alt", "type", "x"]), st.floats(-200, 200), max_size=2),
)

NUMBERS = st.one_of(
    st.floats(-1e7, 1e7, allow_nan=False),
    st.floats(-2.0, 2.0, allow_nan=False),
    st.integers(-200, 200),
    st.sampled_from([0, 0.1, 89.999999, 90, -90, 180, -180, 1e6, -1e6, 10000, 65535]),
)

SPEC = {
    "name": "fuzz",
    "mission": {
        "home": {"lat": 47.397742, "lon": 8.545594, "alt": 488.0},
        "cruise_speed": 6.0,
        "finish": "rtl",
        "endurance": 900,
        "route": [
            {"type": "takeoff", "alt": 20},
            {"type": "waypoint", "north": 30, "east": 10, "alt": 25, "speed": 5, "hold": 2},
            {"type": "waypoint", "lat": 47.3981, "lon": 8.5459, "alt": 30, "yaw_mode": "fixed", "heading_deg": 90},
            {"type": "loiter", "north": 40, "east": 40, "alt": 30, "time": 5, "radius": 5},
            {"type": "speed", "speed": 4},
            {"type": "camera", "mode": "interval", "value": 2},
            {"type": "mavlink", "command": 183, "params": [9, 1500, None, None]},
            {"type": "survey", "polygon_ne": [[20, 20], [20, 80], [70, 80], [70, 20]], "alt": 40},
            {"type": "orbit", "north": 50, "east": 50, "radius": 20, "alt": 30},
            {"type": "corridor", "path_ne": [[0, 0], [60, 0], [60, 60]], "width": 20, "alt": 30},
            {"type": "land", "north": 0, "east": 0},
        ],
        "rally": [{"north": 10, "east": -10, "alt": 20}],
        "geofence": {
            "polygons": [{"points": [[47.394, 8.540], [47.402, 8.540], [47.402, 8.552], [47.394, 8.552]]}],
            "circles": [{"lat": 47.3977, "lon": 8.5456, "radius": 900}],
            "max_alt": 120,
            "max_distance": 800,
        },
    },
    "vehicle": {"connect": "udpin://0.0.0.0:14540", "connect_timeout": 20, "sim": {"speed": 2, "wind": "4@270"}},
    "camera": {"width": 480, "height": 270, "rate_hz": 15, "mount": {"pitch_deg": -15}},
    "perception": {"models": ["rtsmono-xs"], "input_size": [320, 96], "threads": 2},
    "record": {"every_n": 1, "channels": ["all"]},
}


def _route() -> Route:
    home = GeoPoint(47.397742, 8.545594, 488.0)
    items = (
        TakeoffItem(alt=20.0),
        WaypointItem(lat=47.3981, lon=8.5459, alt=25.0, speed=5.0),
        WaypointItem(lat=47.3983, lon=8.5461, alt=25.0, yaw_mode="poi", poi_lat=47.398, poi_lon=8.546),
        LoiterItem(lat=47.3985, lon=8.5462, alt=30.0, turns=2.0, radius=8.0),
        SpeedItem(speed=4.0),
        CameraItem("distance", 10.0),
        MavlinkItem(command=183, params=(9.0, 1500.0, None, None)),
        LandItem(lat=47.3978, lon=8.5457),
        RtlItem(),
    )
    square = ((47.394, 8.540), (47.402, 8.540), (47.402, 8.552), (47.394, 8.552))
    fence = Geofence(polygons=(FencePolygon(square),), circles=(FenceCircle(47.3977, 8.5456, 900.0, False),))
    return Route(home, items, geofence=fence, rally=(RallyPoint(lat=47.398, lon=8.546, alt=20.0),), cruise_speed=6.0)


def _paths(obj, prefix=()):
    """Every key path in a JSON-like tree (the root excluded)."""
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        yield prefix + (k,)
        yield from _paths(v, prefix + (k,))


@st.composite
def mutated(draw, base):
    """A deep copy of ``base`` with 1-4 mutations at random key paths."""
    doc = json.loads(json.dumps(base))
    for _ in range(draw(st.integers(1, 4))):
        paths = list(_paths(doc))
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        action = draw(st.sampled_from(["junk", "junk", "number", "number", "delete", "wrap_list", "wrap_dict"]))
        if action == "number":  # another plausible number: extreme or negative values that may well load
            parent[key] = draw(NUMBERS)
        elif action == "junk":
            parent[key] = draw(JUNK)
        elif action == "delete":
            del parent[key]
        elif action == "wrap_list":
            parent[key] = [parent[key]]
        else:
            parent[key] = {"value": parent[key]}
    return doc


def _flyable(route: Route) -> None:
    """What any Route that exists must survive: validation and every text export."""
    validate_route(route)
    route.duration_s()
    json.loads(dumps_plan(route))  # allow_nan=False: a NaN anywhere would raise here
    loads_wpl(dumps_wpl(route), "again.waypoints")


@FUZZ
@given(mutated(SPEC))
def test_specs_with_junk_load_or_are_a_user_error(doc):
    text = yaml.safe_dump(doc, sort_keys=False)
    try:
        spec = parse_spec(text, "fuzz.yaml")
        route = route_from_spec(spec.mission)
    except UserError:
        return
    _flyable(route)


@FUZZ
@given(mutated(json.loads(dumps_plan(_route()))))
def test_plan_files_with_junk_load_or_are_a_user_error(doc):
    text = json.dumps(doc)  # NaN/Infinity as Python (and some other tools) write them
    try:
        route = loads_plan(text, "fuzz.plan")
    except UserError:
        return
    _flyable(route)


TOKENS = st.one_of(
    st.sampled_from(["nan", "NaN", "inf", "-inf", "1e999", "abc", "", "-1", "91", "181", "99999999999999999999"]),
    st.floats().map(repr),
    st.integers(-(10**6), 10**6).map(str),
)


@FUZZ
@given(st.data())
def test_wpl_files_with_junk_load_or_are_a_user_error(data):
    lines = dumps_wpl(_route()).splitlines()
    for _ in range(data.draw(st.integers(1, 4))):
        n = data.draw(st.integers(1, len(lines) - 1))
        fields = lines[n].split("\t")
        action = data.draw(st.sampled_from(["token", "token", "token", "drop_field", "drop_line", "dup_line"]))
        if action == "token":
            fields[data.draw(st.integers(0, len(fields) - 1))] = data.draw(TOKENS)
            lines[n] = "\t".join(fields)
        elif action == "drop_field":
            lines[n] = "\t".join(fields[:-1])
        elif action == "drop_line" and len(lines) > 2:
            del lines[n]
        else:
            lines.insert(n, lines[n])
    try:
        route = loads_wpl("\n".join(lines) + "\n", "fuzz.waypoints")
    except UserError:
        return
    assert all(math.isfinite(v) for v in (route.home.lat, route.home.lon, route.home.alt))
    _flyable(route)


@settings(max_examples=80, deadline=timedelta(seconds=10), database=None)
@given(st.text(alphabet="{}[]:,&*!|>-'\"# \n\tab01.nan", max_size=120))
def test_yaml_junk_text_is_a_user_error_or_loads(text):
    try:
        parse_spec(text, "junk.yaml")
    except UserError:
        pass
