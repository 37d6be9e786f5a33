"""`uavdepth sim --flavour ardupilot`: the vehicle as ArduCopter shows on the wire, met by pymavlink and by our driver.

pymavlink speaks to it as a Mission Planner script would (SET_MODE with Copter mode numbers, mission item 0 =
home, ArduPilot parameter names); the driver flies a mission through MAVSDK exactly as it flies PX4.
"""

from __future__ import annotations

import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from mission import route_from_spec, save_route  # noqa: E402
from mission.spec import Home, MissionSpec, TakeoffItem, WaypointItem  # noqa: E402
from sim import SimConfig, Simulator  # noqa: E402
from tests.helpers import free_udp_port  # noqa: E402

M = mavutil.mavlink
HOME = Home(47.397742, 8.545594, 488.0)
COPTER = {name: number for number, name in mavutil.mode_mapping_acm.items()}


def _ardupilot_sim(**cfg) -> tuple[Simulator, int]:
    port = free_udp_port()
    sim = Simulator(SimConfig(home=HOME.geo(), speed=8.0, api_port=port, gcs_port=None, gusts=False,
                              flavour="ardupilot", **cfg))  # fmt: skip
    return sim, port


def _gcs(port: int):
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    assert m.wait_heartbeat(timeout=10) is not None
    return m


def _drain(m) -> None:
    """Drop the telemetry queued in the socket unread (at 8x it piles up faster than pymavlink parses it)."""
    m.port.setblocking(False)
    try:
        while True:
            m.port.recv(65535)
    except (BlockingIOError, InterruptedError):
        pass
    finally:
        m.port.setblocking(True)


def _command(m, command: int, *params: float, timeout: float = 5.0):
    _drain(m)
    p = list(params) + [0.0] * (7 - len(params))
    m.mav.command_long_send(1, 1, command, 0, *p)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == command:
            return ack.result
    raise AssertionError(f"no COMMAND_ACK for {command}")


def _heartbeat(m):
    _drain(m)
    while True:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb is not None
        if hb.get_srcSystem() == 1:
            return hb


def _wait_mode(m, name: str, timeout: float = 20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if _heartbeat(m).custom_mode == COPTER[name]:
            return
    raise AssertionError(f"never in {name}")


def test_pymavlink_mission_round_trip_with_item_0_home_and_parameters_by_ardupilot_names():
    sim, port = _ardupilot_sim()
    with sim:
        m = _gcs(port)
        try:
            hb = _heartbeat(m)
            assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == COPTER["LOITER"]
            # upload: item 0 is home (Mission Planner writes the planned home there); items 1..n are flown
            lat, lon = int(HOME.lat * 1e7), int(HOME.lon * 1e7)
            items = [
                (M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0.0, lat, lon, 488.0),
                (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_TAKEOFF, 0.0, 0, 0, 10.0),
                (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0.0, lat + 2000, lon, 10.0),
                (M.MAV_FRAME_MISSION, M.MAV_CMD_DO_JUMP, 1.0, 0, 0, 0.0),  # jump to item 1 (counts home)
            ]
            m.mav.mission_count_send(1, 1, len(items), 0)
            for _ in items:
                req = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST"], blocking=True, timeout=5)
                frame, cmd, p1, x, y, z = items[req.seq]
                m.mav.mission_item_int_send(1, 1, req.seq, frame, cmd, 0, 1, p1, 0, 0, 0, x, y, z, 0)
            ack = m.recv_match(type="MISSION_ACK", blocking=True, timeout=5)
            assert ack.type == M.MAV_MISSION_ACCEPTED
            flown = sim.autopilot.missions[0]
            assert [i.command for i in flown] == [M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_DO_JUMP]
            assert flown[2].param1 == 0  # its target in the autopilot's own numbering
            # download: item 0 is the vehicle's home, the rest as uploaded
            m.mav.mission_request_list_send(1, 1, 0)
            count = m.recv_match(type="MISSION_COUNT", blocking=True, timeout=5)
            assert count.count == 4
            got = []
            for seq in range(count.count):
                m.mav.mission_request_int_send(1, 1, seq, 0)
                got.append(m.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=5))
            home = got[0]
            assert (home.seq, home.frame, home.command) == (0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT)
            assert abs(home.x - lat) < 50 and abs(home.y - lon) < 50 and abs(home.z - 488.0) < 1.0
            assert [(g.seq, g.command) for g in got[1:]] == [(1, 22), (2, 16), (3, 177)] and got[3].param1 == 1.0
            # parameters by ArduPilot's names and units
            m.mav.param_set_send(1, 1, b"RTL_ALT", 2500.0, M.MAV_PARAM_TYPE_REAL32)  # cm
            assert m.recv_match(type="PARAM_VALUE", blocking=True, timeout=5).param_value == 2500.0
            assert sim.autopilot.params["RTL_RETURN_ALT"] == 25.0
            m.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", 5.0, M.MAV_PARAM_TYPE_INT8)  # land
            assert m.recv_match(type="PARAM_VALUE", blocking=True, timeout=5).param_value == 5.0
            assert sim.autopilot.params["NAV_DLL_ACT"] == 3
            m.mav.param_request_read_send(1, 1, b"NAV_DLL_ACT", -1)  # PX4's name: not an ArduPilot parameter
            assert m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.5) is None
        finally:
            m.close()


def test_guided_takeoff_above_home_and_ardupilots_own_words_on_a_refusal():
    sim, port = _ardupilot_sim()
    with sim:
        m = _gcs(port)
        try:
            deadline = time.monotonic() + 30
            while sim.autopilot.arming_check() and time.monotonic() < deadline:
                time.sleep(0.1)
            assert _command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            # in LOITER, NAV_TAKEOFF is refused, as ArduCopter takes off in GUIDED only
            assert _command(m, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6.0) == M.MAV_RESULT_DENIED
            m.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER["GUIDED"])  # pymavlink's set_mode
            _wait_mode(m, "GUIDED")
            assert _command(m, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6.0) == M.MAV_RESULT_ACCEPTED
            t = sim.time_s
            while sim.time_s < t + 12:
                time.sleep(0.05)
            height = -sim.truth().position_ned[2]
            assert 5.0 < height < 7.0, height  # 6 m above home, not 6 m AMSL
            assert _heartbeat(m).custom_mode == COPTER["GUIDED"]  # holding there, still GUIDED
            # GUIDED follows a position target at once, as ArduCopter does (PX4 wants a stream before OFFBOARD)
            mask = 0b110111111000  # position only
            for _ in range(3):
                m.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 8.0, 0.0, -6.0,
                                                         0, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip
            t = sim.time_s
            while sim.time_s < t + 10:
                time.sleep(0.05)
            assert sim.truth().position_ned[0] > 6.0 and _heartbeat(m).custom_mode == COPTER["GUIDED"]
            assert _command(m, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER["LAND"]) == 0
            deadline = time.monotonic() + 60
            while sim.autopilot.armed and time.monotonic() < deadline:
                time.sleep(0.1)
            assert not sim.autopilot.armed
            sim.inject_fault("motor-failure:2")
            while "motor-failure" not in sim.active_faults:
                time.sleep(0.02)
            texts = []
            assert _command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_DENIED
            while (st := m.recv_match(type="STATUSTEXT", blocking=True, timeout=2)) is not None:
                texts.append(st.text)
            assert "PreArm: motor failure" in texts, texts  # ArduCopter's words for PX4's "Arming denied: ..."
        finally:
            m.close()


@pytest.mark.slow
def test_the_driver_flies_an_ardupilot_mission_upload_fly_rtl_landed_and_disarmed(cli, tmp_path):
    """The same `uavdepth mission` commands as for PX4: the driver adds home as item 0 and starts AUTO with
    MISSION_START (ArduCopter armed on the ground in AUTO waits for one)."""
    route = route_from_spec(
        MissionSpec(
            home=HOME, route=(TakeoffItem(alt=10.0), WaypointItem(north=30.0, east=10.0, alt=10.0)), finish="rtl"
        )  # fmt: skip
    )
    plan = tmp_path / "m.plan"
    save_route(route, plan)
    sim, port = _ardupilot_sim()
    url = f"udpin://127.0.0.1:{port}"
    with sim:
        up = cli("mission", "upload", str(plan), "--connect", url, "--timeout", "20")
        assert up.returncode == 0, up.stderr
        assert [i.command for i in sim.autopilot.missions[0]][0] == M.MAV_CMD_NAV_TAKEOFF  # home is not flown
        back = tmp_path / "back.plan"
        assert cli("mission", "download", str(back), "--connect", url, "--timeout", "20").returncode == 0
        from mission import load_route

        assert [i.TYPE for i in load_route(back).items] == [i.TYPE for i in route.items]  # item 0 dropped again
        start = cli("mission", "start", "--connect", url, "--timeout", "60", timeout=300)
        assert start.returncode == 0, start.stdout + start.stderr
        lines = start.stdout.splitlines()
        assert "mode MISSION" in lines and "mode RETURN_TO_LAUNCH" in lines, start.stdout
        assert "autopilot: Land complete" in lines, start.stdout  # ArduCopter's words
        assert lines[-1] == "landed and disarmed"
        tr = sim.truth()
        assert not tr.in_air and not tr.armed and abs(tr.position_ned[0]) < 2.0 and abs(tr.position_ned[1]) < 2.0
