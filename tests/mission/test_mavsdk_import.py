"""MAVSDK's own importers read our exported .plan (and WPL) and yield exactly the items our driver uploads.

``MissionRaw.import_qgroundcontrol_mission`` is a plugin method, so it needs a
connected system: a pymavlink heartbeat over UDP loopback stands in for the
vehicle (nothing else is asked of it).
"""

import asyncio
import math
import os
import threading

import pytest

os.environ.setdefault("MAVLINK20", "1")

from mission import route_from_spec, save_route  # noqa: E402
from mission.autopilot import Autopilot, _to_raw, raw_mission_items  # noqa: E402
from mission.mavlink import fence_to_mavlink, rally_to_mavlink  # noqa: E402
from mission.spec import (  # noqa: E402
    CameraItem,
    FencePolygon,
    Geofence,
    Home,
    LandItem,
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
from tests.helpers import free_udp_port  # noqa: E402


class Heartbeat:
    """A MAVLink heartbeat from system 1 / component 1 (PX4 quadrotor) at 5 Hz, sent to 127.0.0.1:port."""

    def __init__(self, port: int):
        from pymavlink import mavutil

        self.link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.wait(0.2):
            self.link.mav.heartbeat_send(2, 12, 0, 0, 3)

    def __enter__(self):
        self.link.mav.heartbeat_send(2, 12, 0, 0, 3)
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2)
        self.link.close()


def _every_item_route():
    home = Home(47.397742, 8.545594, 488.0)
    spec = MissionSpec(
        home=home,
        route=(
            TakeoffItem(alt=25.0),
            WaypointItem(north=40.0, east=10.0, alt=25.0, speed=5.0, hold=2.0, acceptance_radius=3.0),
            WaypointItem(north=60.0, east=30.0, alt=510.0, alt_mode="amsl", yaw_mode="fixed", heading_deg=90.0),
            SpeedItem(speed=7.0),
            CameraItem("interval", 2.0),
            LoiterItem(north=60.0, east=60.0, alt=30.0, turns=2.0, radius=15.0, clockwise=False),
            CameraItem("interval", 0.0),
            SurveyItem(polygon_ne=((80, 0), (80, 60), (130, 60), (130, 0)), alt=40.0),
            OrbitItem(north=100.0, east=-40.0, radius=20.0, alt=35.0),
            WaypointItem(north=10.0, east=0.0, alt=20.0),
            MavlinkItem(command=183, params=(9.0, 1500.0, None, None)),  # DO_SET_SERVO, passed through as is
            LandItem(north=0.0, east=0.0),
            RtlItem(),
        ),
        geofence=Geofence(
            polygons=(FencePolygon(((47.3960, 8.5430), (47.4000, 8.5430), (47.4000, 8.5480), (47.3960, 8.5480))),),
        ),
        rally=(RallyPoint(north=-20.0, east=15.0, alt=20.0),),
    )
    return route_from_spec(spec)


def _fields(m):
    return (m.seq, m.frame, m.command, m.current, m.autocontinue, m.x, m.y, m.mission_type)


def _floats_equal(a, b):
    # The importer stores params as float32, as MAVLink does.
    import numpy as np

    for name in ("param1", "param2", "param3", "param4", "z"):
        x, y = np.float32(getattr(a, name)), np.float32(getattr(b, name))
        if not (x == y or (math.isnan(x) and math.isnan(y))):
            return False
    return True


@pytest.mark.timeout(60)
def test_mavsdk_importer_reads_our_plan_as_the_items_we_upload(tmp_path):
    route = _every_item_route()
    path = tmp_path / "every.plan"
    save_route(route, path)
    wpl_path = tmp_path / "every.waypoints"
    save_route(route, wpl_path)
    port = free_udp_port()

    async def run():
        with Heartbeat(port):
            ap = await Autopilot.connect(f"udpin://127.0.0.1:{port}", timeout_s=10)
            try:
                from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

                importer = MissionRawAsync(ap.system)  # MAVSDK's own plugin on the driver's connection
                plan = await importer.import_qgroundcontrol_mission(str(path))
                wpl = await importer.import_mission_planner_mission(str(wpl_path))
                importer.destroy()
                return plan, wpl
            finally:
                await ap.close()

    imported, from_wpl = asyncio.run(run())
    ours = raw_mission_items(route)
    assert len(imported.mission_items) == len(ours) > 30
    for got, want in zip(imported.mission_items, ours):
        assert _fields(got) == _fields(want), (got, want)
        assert _floats_equal(got, want), (got, want)
    fence = _to_raw(fence_to_mavlink(route.geofence), 1)
    assert [(_fields(a), _floats_equal(a, b)) for a, b in zip(imported.geofence_items, fence)] == [
        (_fields(b), True) for b in fence
    ]
    rally = _to_raw(rally_to_mavlink(route.rally), 2)
    assert [_fields(a) for a in imported.rally_items] == [_fields(b) for b in rally]
    # Its Mission Planner importer reads our WPL as ArduPilot numbers it: home at 0, then the same items.
    home, *rest = from_wpl.mission_items
    assert (home.command, home.frame, home.x, home.y) == (
        16,
        0,
        round(route.home.lat * 1e7),
        round(route.home.lon * 1e7),
    )
    assert home.z == pytest.approx(route.home.alt)
    assert len(rest) == len(ours)
    for got, want in zip(rest, ours):
        assert _fields(got)[1:3] + _fields(got)[4:] == _fields(want)[1:3] + _fields(want)[4:], (got, want)
        assert _floats_equal(got, want), (got, want)
