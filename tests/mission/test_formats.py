"""File formats: lossless round trips (.plan, WPL, YAML), QGC specifics, pymavlink reads our WPL, GeoJSON, PNG."""

import json
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flights.common.errors import UserError
from mission import load_route, plan_route, route_from_spec, save_route
from mission.formats.qgc import dumps_plan, loads_plan
from mission.formats.wpl import dumps_wpl, loads_wpl
from mission.formats.yamlfile import dumps_yaml, loads_yaml
from mission.mavlink import from_mavlink, to_mavlink
from mission.spec import CorridorItem, Home, MissionSpec, OrbitItem, SurveyItem, TakeoffItem, WaypointItem

from .strategies import homes, mav_items, routes

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(routes())
def test_plan_round_trip_is_lossless(route):
    back = loads_plan(dumps_plan(route), "r.plan")
    assert back.home == route.home
    assert back.items == route.items
    assert back.geofence.polygons == route.geofence.polygons
    assert back.geofence.circles == route.geofence.circles
    assert back.rally == route.rally
    assert back.cruise_speed == route.cruise_speed


@FAST
@given(routes())
def test_wpl_round_trip_is_lossless(route):
    back = loads_wpl(dumps_wpl(route), "r.waypoints")
    assert back.home == route.home
    assert back.items == route.items


@FAST
@given(routes())
def test_yaml_round_trip_is_lossless(route):
    back = loads_yaml(dumps_yaml(route), "r.yaml")
    assert back == route  # home, items, fence, rally and every limit


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_importing_any_mavlink_items_loses_nothing(data):
    """Whatever another tool wrote, from_mavlink -> to_mavlink gives back the same items."""
    home = data.draw(homes)
    mav = data.draw(st.lists(mav_items(home), max_size=12))
    back = to_mavlink(from_mavlink(mav, home), home)
    assert len(back) == len(mav)
    assert all(a.same(b) for a, b in zip(back, mav)), (mav, back)


def _survey_route():
    spec = MissionSpec(
        home=Home(47.397742, 8.545594, 488.0),
        route=(
            TakeoffItem(alt=40.0),
            SurveyItem(polygon_ne=((20, 20), (20, 150), (120, 150), (120, 20)), alt=40.0, speed=6.0),
            OrbitItem(north=60.0, east=80.0, radius=25.0, alt=40.0),
        ),
        finish="rtl",
    )
    return route_from_spec(spec)


def test_wpl_is_read_by_pymavlink(tmp_path):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavwp

    route = _survey_route()
    path = tmp_path / "survey.waypoints"
    save_route(route, path)
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(path))
    ours = to_mavlink(route.items, route.home)
    assert n == len(ours) + 1  # plus the home line
    home = loader.wp(0)
    assert (home.x, home.y, home.z) == pytest.approx((route.home.lat, route.home.lon, route.home.alt))
    for k, m in enumerate(ours, start=1):
        w = loader.wp(k)
        assert (w.seq, w.command, w.frame) == (k, m.command, m.frame)
        got = np.array([w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z], dtype=float)
        want = np.array([*m.params, m.x, m.y, m.z], dtype=float)
        assert np.allclose(got, want, equal_nan=True, rtol=1e-6, atol=1e-6)


def test_plan_file_looks_like_qgc_wrote_it(tmp_path):
    route = _survey_route()
    path = tmp_path / "survey.plan"
    save_route(route, path)
    doc = json.loads(path.read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    mission = doc["mission"]
    assert mission["version"] == 2 and mission["firmwareType"] == 12 and mission["vehicleType"] == 2
    assert mission["plannedHomePosition"] == [route.home.lat, route.home.lon, route.home.alt]
    wp = next(i for i in mission["items"] if i["command"] == 16)
    assert wp["type"] == "SimpleItem" and len(wp["params"]) == 7 and wp["params"][3] is None  # NaN yaw as null
    assert wp["AltitudeMode"] == 1 and wp["Altitude"] == 40.0
    assert [i["doJumpId"] for i in mission["items"]] == list(range(1, len(mission["items"]) + 1))
    assert load_route(path).items == route.items


def test_qgc_survey_complex_item_is_flattened_on_import():
    simple = [
        {
            "type": "SimpleItem",
            "command": 22,
            "frame": 3,
            "params": [0, 0, 0, None, 47.0, 8.0, 30],
            "autoContinue": True,
        },
    ]
    flat = [
        {"type": "SimpleItem", "command": 206, "frame": 2, "params": [12.5, 0, 1, 0, 0, 0, 0]},
        {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 47.001, 8.001, 50]},
        {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 47.002, 8.001, 50]},
        {"type": "SimpleItem", "command": 206, "frame": 2, "params": [0, 0, 0, 0, 0, 0, 0]},
    ]
    survey = {
        "type": "ComplexItem",
        "complexItemType": "survey",
        "version": 5,
        "polygon": [[47.001, 8.0], [47.002, 8.0], [47.002, 8.002]],
        "TransectStyleComplexItem": {"Items": flat, "CameraTriggerInTurnAround": True},
    }
    doc = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {"version": 2, "plannedHomePosition": [47.0, 8.0, 400.0], "items": simple + [survey]},
    }
    route = loads_plan(json.dumps(doc), "qgc.plan")
    assert [i.TYPE for i in route.items] == ["takeoff", "camera", "waypoint", "waypoint", "camera"]
    assert route.items[1].value == 12.5 and route.items[-1].value == 0.0
    assert route.items[2].lat == 47.001 and route.items[3].alt == 50.0
    structure = dict(survey, complexItemType="StructureScan")
    doc["mission"]["items"] = [structure]
    with pytest.raises(UserError, match=r"mission.items\[0\]: complex item 'StructureScan'"):
        loads_plan(json.dumps(doc), "qgc.plan")


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda d: d.update(fileType="GeoFence"), "fileType: is 'GeoFence', expected 'Plan'"),
        (lambda d: d.update(version=2), "version: 2 is not supported"),
        (lambda d: d["mission"].pop("items"), "mission.items: required key is missing"),
        (lambda d: d["mission"]["items"][0].update(params=[1, 2]), "mission.items[0].params: expected 7 params"),
        (lambda d: d["mission"]["items"][0].pop("command"), "mission.items[0].command: required key is missing"),
        (lambda d: d["mission"].pop("plannedHomePosition"), "mission.plannedHomePosition: required key is missing"),
    ],
)
def test_bad_plan_files_name_the_field(edit, words):
    doc = json.loads(dumps_plan(_survey_route()))
    edit(doc)
    with pytest.raises(UserError) as err:
        loads_plan(json.dumps(doc), "bad.plan")
    assert str(err.value).startswith("bad.plan: ")
    assert words in str(err.value)


def test_bad_wpl_files():
    with pytest.raises(UserError, match="expected the header 'QGC WPL 110'"):
        loads_wpl("hello\n", "x.txt")
    with pytest.raises(UserError, match=r"x.txt:2: expected 12 tab-separated fields, got 3"):
        loads_wpl("QGC WPL 110\n0\t1\t0\n", "x.txt")


def test_geojson_export(tmp_path):
    route = _survey_route()
    path = tmp_path / "r.geojson"
    save_route(route, path)
    doc = json.loads(path.read_text())
    assert doc["type"] == "FeatureCollection"
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert kinds.count("path") == 1 and kinds.count("home") == 1
    line = doc["features"][0]["geometry"]
    assert line["type"] == "LineString"
    lon, lat, alt = line["coordinates"][0]  # RFC 7946: longitude first
    assert (lon, lat) == pytest.approx((route.home.lon, route.home.lat)) and alt == pytest.approx(route.home.alt)
    points = [f for f in doc["features"] if f["properties"]["kind"] == "item"]
    assert len(points) == sum(route.point(i) is not None for i in route.items)


def test_png_shows_the_route(tmp_path):
    from PIL import Image

    route = _survey_route()
    path = tmp_path / "r.png"
    save_route(route, path)
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    assert img.shape[0] > 400 and img.shape[1] > 400
    blue = (img[..., 2] > 150) & (img[..., 0] < 80)  # matplotlib's tab:blue path
    assert blue.sum() > 2000


def test_plan_route_reads_every_format(tmp_path):
    route = _survey_route()
    for name in ("r.plan", "r.waypoints", "r.yaml"):
        save_route(route, tmp_path / name)
        assert plan_route(tmp_path / name).items == route.items
    with pytest.raises(UserError, match="unknown route file type '.kml'"):
        load_route(tmp_path / "r.kml")
    assert isinstance(route.items[0], TakeoffItem) and any(isinstance(i, WaypointItem) for i in route.items)


def test_png_draws_the_planners_areas_and_keeps_item_numbers_apart():
    """plan --png: the survey polygon, the corridor band and the orbit circle under the path; no two numbers overlap."""
    import matplotlib.pyplot as plt

    from mission.formats.png import LABEL_GAP_PX, route_figure

    spec = MissionSpec(
        home=Home(47.397742, 8.545594, 488.0),
        route=(
            TakeoffItem(alt=40.0),
            SurveyItem(polygon_ne=((20, 20), (20, 150), (120, 150), (120, 20)), alt=40.0, side_overlap=0.9),
            OrbitItem(north=60.0, east=80.0, radius=25.0, alt=40.0),
            CorridorItem(path_ne=((0, 200), (150, 260)), width=40.0, passes=3),
        ),
        finish="rtl",
    )
    route = route_from_spec(spec)
    assert [(a.kind, a.index) for a in route.areas] == [("survey", 1), ("orbit", 2), ("corridor", 3)]
    fig, ax = route_figure(route)
    try:
        patches = {p.get_label(): p for p in ax.patches}
        survey = patches["survey area"].get_xy()[:4]  # (east, north) corners, closed polygon
        assert np.allclose(sorted(map(tuple, np.round(survey))), sorted([(20, 20), (150, 20), (150, 120), (20, 120)]))
        assert patches["orbit"].get_radius() == pytest.approx(25.0)
        band = patches["corridor"].get_xy()
        assert np.ptp(band[:, 0]) > 40 and np.ptp(band[:, 1]) > 150  # the 40 m band along the 162 m centre line
        # every item's number is placed unless it would land on one already drawn
        anchors = np.array([ax.transData.transform(t.xy) for t in ax.texts])
        positioned = sum(route.ned(i) is not None for i in route.items)
        assert 10 < len(anchors) < positioned  # the dense survey was thinned, and not to nothing
        gaps = np.hypot(*(anchors[:, None] - anchors[None]).transpose(2, 0, 1))
        assert gaps[~np.eye(len(anchors), dtype=bool)].min() >= LABEL_GAP_PX
        first = next(i for i, item in enumerate(route.items) if route.ned(item) is not None)
        assert str(first) in {t.get_text() for t in ax.texts}  # the first positioned item is always numbered
    finally:
        plt.close(fig)
