"""Mission files from ArduPilot's and QGroundControl's own test folders (tests/fixtures/missions, see its README):
each reads to the route its tool would fly, or is refused with a message saying why; plus the semantics
behind them (lat/lon/alt 0 as "unset", sequence gaps, terrain altitudes, old QGC formats, vehicle types)."""

import json
import math
from pathlib import Path

import pytest

from flights.common.errors import UserError
from flights.common.frames import GeoPoint
from mission import Route, load_route
from mission.formats.qgc import dumps_plan, loads_plan
from mission.formats.wpl import dumps_wpl, loads_wpl
from mission.spec import LandItem, LoiterItem, MavlinkItem, RtlItem, SpeedItem, TakeoffItem, WaypointItem
from mission.validate import errors, validate_route

FIXTURES = Path(__file__).parents[1] / "fixtures" / "missions"


def _types(route):
    return [i.TYPE for i in route.items]


def _amsl(route, item):
    return route.point(item).alt


def test_ardupilot_pause_continue_reads_as_arducopter_flies_it():
    """The file that planned as an 11,762 km route at ground level: lat/lon 0 is "here", alt 0 "this altitude"."""
    route = load_route(FIXTURES / "ardupilot_PAUSE_CONTINUE_copter_mission.txt")
    assert route.home == GeoPoint(-35.363262, 149.165237, 584.090027)
    assert _types(route) == ["takeoff"] + ["waypoint"] * 7 + ["rtl"]
    assert route.items[0].alt == 20.0
    wps = route.items[1:8]
    # items 2 and 3 say altitude 0: the altitude the copter is at (the take-off's 20 m), not the ground
    assert [round(_amsl(route, w) - route.home.alt, 3) for w in wps] == [20, 20, 40, 20, 20, 20, 20]
    assert (wps[0].lat, wps[0].lon) == (-35.364652, 149.163501)
    # item 8 is all zeros: stay where item 7 put the vehicle, at its altitude
    assert (wps[-1].lat, wps[-1].lon, wps[-1].alt) == (wps[-2].lat, wps[-2].lon, wps[-2].alt)
    assert all(w.yaw_mode == "next" for w in wps)  # yaw 0 is unset, not "face north"
    assert 700 < route.length_m() < 800
    assert validate_route(route) == []


@pytest.mark.parametrize(
    "name, types, first, last_alt",
    [
        (
            "ardupilot_RTLSpeed_copter_rtl_speed.txt",
            ["takeoff", "waypoint", "waypoint", "rtl"],
            (-35.361374, 149.164917, 604.080017),
            None,
        ),
        (
            "ardupilot_DO_CHANGE_SPEED_mission.txt",
            ["takeoff", "speed"] + ["waypoint"] * 4 + ["rtl"],
            (-35.362656, 149.165072, 604.09),
            None,
        ),
        (
            "ardupilot_CMAC-toff-land.txt",  # a plane's take-off (pitch 15 in p1) is still a take-off
            ["takeoff"] + ["waypoint"] * 4 + ["land"],
            (-35.365833, 149.162278, 664.0),
            584.0,
        ),
        (
            "ardupilot_SplineTerrain_wp.txt",  # the spline waypoint (82) stays a raw item
            ["takeoff", "mavlink", "waypoint", "rtl"],
            (-35.363214, 149.165905, 634.090027),
            None,
        ),
        ("qgc_MissionPlanner.waypoints", ["waypoint"] * 5, (47.661298, -122.103274, 105.21), 105.21),
    ],
)
def test_public_wpl_files_read_to_their_routes(name, types, first, last_alt):
    route = load_route(FIXTURES / name)
    assert _types(route) == types
    p = route.point(next(i for i in route.items if isinstance(i, WaypointItem)))
    assert (p.lat, p.lon) == first[:2] and p.alt == pytest.approx(first[2])
    if last_alt is not None:
        assert route.point(route.items[-1]).alt == pytest.approx(last_alt)
    assert not any(isinstance(i, MavlinkItem) and i.command in (16, 20, 21, 22, 178) for i in route.items)


def test_do_change_speed_items_are_speeds_and_one_is_over_our_limit():
    route = load_route(FIXTURES / "ardupilot_DO_CHANGE_SPEED_mission.txt")
    assert [i.speed for i in route.items if isinstance(i, SpeedItem)] == [4.0]  # the first, before any waypoint
    assert [i.speed for i in route.items if isinstance(i, WaypointItem)] == [15.0, 10.0, 16.0, None]
    assert [(v.index, v.message) for v in errors(validate_route(route))] == [
        (4, "speed 16 m/s is above max_speed 15 m/s")
    ]


def test_loiter_turns_at_zero_position_loiter_where_the_copter_is():
    route = load_route(FIXTURES / "ardupilot_LoiterTurns_copter_loiterturns_mission.txt")
    assert _types(route) == ["takeoff", "loiter", "loiter", "loiter", "land"]
    first = route.items[1]
    assert isinstance(first, LoiterItem) and first.turns == 1.0 and first.radius == 5.0 and first.clockwise
    assert (first.lat, first.lon) == (route.home.lat, route.home.lon)  # x/y 0: above home after the take-off
    assert route.alt_relative(first) == 20.0  # alt 0: the take-off's altitude
    assert [route.alt_relative(i) for i in route.items[2:4]] == [25.0, 30.0]
    assert route.items[-1] == LandItem()
    assert validate_route(route) == []


def test_land_then_take_off_again():
    route = load_route(FIXTURES / "ardupilot_AUTO_LAND_TO_BRAKE_mission.txt")
    assert len(route.items) == 17
    assert _types(route).count("takeoff") == 2 and _types(route).count("land") == 2
    lands = [i for i in route.items if isinstance(i, LandItem)]
    assert (lands[0].lat, lands[0].lon) == (-20.558941, -47.415046)  # p4 1 (yaw) is ignored by a copter
    assert [i.command for i in route.items if isinstance(i, MavlinkItem)] == [211, 93]  # gripper, delay
    assert route.max_alt() == 35.0 and validate_route(route) == []


def test_take_off_only():
    route = load_route(FIXTURES / "ardupilot_MAVLandedStateTakeoff_copter_mission.txt")
    assert route.items == (TakeoffItem(alt=30.0),)


def test_a_file_without_home_is_refused():
    with pytest.raises(UserError) as err:
        load_route(FIXTURES / "ardupilot_TakeoffAlt_copter_takeoff.txt")
    assert str(err.value).startswith(f"{FIXTURES / 'ardupilot_TakeoffAlt_copter_takeoff.txt'}:2: home is at latitude 0")
    assert "no home position" in str(err.value)


def test_terrain_frame_is_refused_or_read_flat():
    path = FIXTURES / "ardupilot_TerrainDBPreArm_terrain_wp.txt"
    with pytest.raises(UserError) as err:
        load_route(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}:3: altitude 100 m is above terrain (frame 10, MAV_FRAME_GLOBAL_TERRAIN_ALT)")
    assert "--terrain flat" in msg and "no terrain data" in msg
    route = load_route(path, terrain="flat")
    assert _types(route) == ["waypoint"] * 3
    assert [route.alt_relative(i) for i in route.items] == [100.0] * 3
    assert _amsl(route, route.items[0]) == pytest.approx(685.05)


def test_qgc_pre_v2_items_are_read_as_qgc_converts_them():
    """SectionTest.plan: mission version 2 but items in the old form (``coordinate`` plus four params)."""
    route = load_route(FIXTURES / "qgc_SectionTest.plan")
    assert _types(route) == ["takeoff", "waypoint", "waypoint", "mavlink", "waypoint"]
    assert route.items[0] == TakeoffItem(alt=20.0, lat=47.63311996, lon=-122.090763)
    assert (route.items[1].lat, route.items[1].lon, route.items[1].alt) == (47.63369112, -122.08925023, 20)
    assert _amsl(route, route.items[-1]) == 40.0  # 20 m above a home at 20 m AMSL
    raw = route.items[3]
    assert (raw.command, raw.frame, raw.z) == (205, 2, 2.0)
    assert route.cruise_speed == 5.0  # hoverSpeed


@pytest.mark.parametrize("name", ["qgc_OldFileFormat.mission"])
def test_qgc_old_mission_format_is_named(name, tmp_path):
    path = FIXTURES / name
    with pytest.raises(UserError) as err:
        load_route(path)
    assert str(err.value) == (
        f"{path}: this is QGroundControl's old .mission format (version 2, no fileType), which .plan replaced; "
        "uavdepth reads .plan — open the file in QGroundControl and save it as a .plan"
    )
    as_txt = tmp_path / "old.txt"  # the same under a WPL name: named as well, never "expected the header"
    as_txt.write_bytes(path.read_bytes())
    with pytest.raises(UserError, match="old .mission format"):
        load_route(as_txt)


# -- the semantics, on small files of our own ---------------------------------------------------------------

HOME = "0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t400.0\t1"


def _wpl(*rows):
    return "QGC WPL 110\n" + "\n".join([HOME, *rows]) + "\n"


def test_sequence_gap_is_refused_naming_it():
    text = _wpl(
        "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20\t1",
        "2\t0\t3\t16\t0\t0\t0\t0\t47.001\t8.0\t20\t1",
        "4\t0\t0\t20\t0\t0\t0\t0\t0\t0\t0\t1",
    )
    with pytest.raises(UserError) as err:
        loads_wpl(text, "gap.waypoints")
    assert str(err.value).startswith("gap.waypoints:5: item index 4 follows 2 — item 3 is missing")
    with pytest.raises(UserError, match="item index 1 follows 1 — the numbers must count up by 1"):
        loads_wpl(_wpl("1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20\t1", "1\t0\t0\t20\t0\t0\t0\t0\t0\t0\t0\t1"), "d.txt")


def test_json_and_wpl_under_each_others_names_are_read():
    route = loads_wpl(_wpl("1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20\t1"), "w.txt")
    assert loads_plan(dumps_wpl(route), "w.plan").items == route.items
    assert loads_wpl(dumps_plan(route), "p.waypoints").items == route.items


def test_takeoff_in_amsl_frame_and_yaw_set_are_kept_as_meant():
    route = loads_wpl(
        _wpl(
            "1\t0\t0\t22\t0\t0\t0\t0\t0\t0\t430\t1",  # AMSL take-off: 30 m above a home at 400 m
            "2\t0\t3\t16\t0\t0\t0\t90\t47.001\t8.0\t0\t1",  # yaw 90 is a heading; alt 0 the take-off's
        ),
        "t.waypoints",
    )
    assert route.items[0] == TakeoffItem(alt=30.0)
    wp = route.items[1]
    assert wp.yaw_mode == "fixed" and wp.heading_deg == 90.0 and wp.alt == 30.0


def _plan_doc(items, **mission):
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {"version": 2, "plannedHomePosition": [47.0, 8.0, 400.0], "items": items, **mission},
    }


def _item(command, frame, params, **extra):
    return {"type": "SimpleItem", "command": command, "frame": frame, "params": params, "autoContinue": True, **extra}


TAKEOFF = _item(22, 3, [0, 0, 0, None, 47.0, 8.0, 30])


def test_qgc_calculated_above_terrain_without_amsl_is_refused_or_read_flat():
    wp = _item(16, 0, [0, 0, 0, None, 47.001, 8.0, None], AltitudeMode=3, Altitude=50, AMSLAltAboveTerrain=None)
    text = json.dumps(_plan_doc([TAKEOFF, wp]))
    with pytest.raises(UserError) as err:
        loads_plan(text, "t.plan")
    msg = str(err.value)
    assert msg.startswith("t.plan: mission.items[1]: altitude 50 m is above terrain (AltitudeMode 3")
    assert "--terrain flat" in msg
    route = loads_plan(text, "t.plan", terrain="flat")
    assert route.alt_relative(route.items[1]) == 50.0 and route.point(route.items[1]).alt == 450.0
    # with the AMSL altitude QGC looked up, the item flies it
    wp["params"][6] = 512.5
    route = loads_plan(json.dumps(_plan_doc([TAKEOFF, wp])), "t.plan")
    assert route.items[1].alt_mode == "amsl" and route.point(route.items[1]).alt == 512.5


def test_qgc_terrain_frame_is_refused_or_read_flat():
    text = json.dumps(_plan_doc([TAKEOFF, _item(16, 10, [0, 0, 0, None, 47.001, 8.0, 25], AltitudeMode=4)]))
    with pytest.raises(UserError, match=r"^t.plan: mission.items\[1\]: altitude 25 m is above terrain \(frame 10"):
        loads_plan(text, "t.plan")
    assert loads_plan(text, "t.plan", terrain="flat").items[1].alt == 25.0
    with pytest.raises(UserError, match="--terrain srtm: unknown terrain model; use flat"):
        loads_plan(text, "t.plan", terrain="srtm")


@pytest.mark.parametrize(
    "vehicle, name", [(1, "fixed wing"), (10, "ground rover"), (12, "submarine"), (20, "VTOL"), (99, "MAV_TYPE 99")]
)
def test_a_plan_for_another_vehicle_is_refused(vehicle, name):
    text = json.dumps(_plan_doc([TAKEOFF], vehicleType=vehicle, firmwareType=12))
    with pytest.raises(UserError) as err:
        loads_plan(text, "v.plan")
    assert str(err.value).startswith(
        f"v.plan: mission.vehicleType: {vehicle} is a plan for a {name}, not a multicopter"
    )


@pytest.mark.parametrize("vehicle", [2, 13, 14, None])
def test_a_multicopter_plan_is_read(vehicle):
    extra = {} if vehicle is None else {"vehicleType": vehicle}
    assert loads_plan(json.dumps(_plan_doc([TAKEOFF], **extra)), "v.plan").items == (TakeoffItem(alt=30.0),)


def test_an_ardupilot_plan_reads_as_ardupilot_flies_it():
    items = [
        _item(22, 3, [0, 0, 0, 0, 0, 0, 30]),
        _item(16, 3, [0, 0, 0, 0, 47.001, 8.0, 0]),
        _item(20, 0, [0, 0, 0, 0, 0, 0, 0]),
    ]
    route = loads_plan(json.dumps(_plan_doc(items, firmwareType=3, vehicleType=2)), "a.plan")
    assert route.items == (
        TakeoffItem(alt=30.0),
        WaypointItem(lat=47.001, lon=8.0, alt=30.0, acceptance_radius=0.0),
        RtlItem(),
    )
    px4 = loads_plan(json.dumps(_plan_doc(items, firmwareType=12)), "p.plan")  # PX4: yaw 0 is north
    assert px4.items[1].yaw_mode == "fixed" and px4.items[1].heading_deg == 0.0


def test_real_zeros_of_our_own_files_survive_a_wpl_round_trip():
    """Home at (0, 0), a waypoint at (0, 0) and 0 m, a heading of north: written so that no reader takes them for
    ArduPilot's "unset"."""
    home = GeoPoint(0.0, 0.0, 10.0)
    route = Route(
        home,
        (
            TakeoffItem(alt=5.0),
            WaypointItem(lat=0.0, lon=0.0, alt=0.0, yaw_mode="fixed", heading_deg=0.0),
            LoiterItem(lat=0.0001, lon=0.0, alt=0.0, time=5.0),
            LandItem(),
        ),
    )
    text = dumps_wpl(route)
    back = loads_wpl(text, "z.waypoints")
    assert back.home == home and back.items == route.items
    assert math.copysign(1.0, back.items[1].heading_deg) < 0  # written -0.0: read as the same number


def test_cli_refuses_terrain_altitudes_unless_terrain_flat(cli):
    from tests.helpers import free_udp_port

    path = FIXTURES / "ardupilot_TerrainDBPreArm_terrain_wp.txt"
    out = cli("plan", str(path))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip().count("\n") == 0 and "above terrain" in out.stderr and "--terrain flat" in out.stderr
    out = cli("plan", str(path), "--terrain", "flat")
    assert out.returncode == 0, out.stderr
    assert "100.0 m above home" in out.stdout
    url = f"udpin://127.0.0.1:{free_udp_port()}"
    out = cli("mission", "upload", str(path), "--connect", url, "--timeout", "1")
    assert out.returncode == 2 and "above terrain" in out.stderr and url not in out.stderr  # refused before the link


def test_a_version_1_mission_layout_is_named():
    doc = _plan_doc([TAKEOFF])
    doc["mission"]["version"] = 1
    with pytest.raises(UserError, match=r"^v.plan: mission.version: 1 is QGroundControl's version-1 mission layout"):
        loads_plan(json.dumps(doc), "v.plan")


def test_a_mission_file_type_is_named_as_the_old_format():
    doc = {"fileType": "Mission", "version": 1, "items": [], "complexItems": [], "MAV_AUTOPILOT": 3}
    with pytest.raises(UserError, match=r"old .mission format \(version 1, fileType Mission\)"):
        loads_plan(json.dumps(doc), "m.mission")
