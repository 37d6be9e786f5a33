"""The mission, parameter and command protocols as a plain pymavlink client (MISSION_ITEM_INT) sees them.

One in-process simulator for the module (real UDP loopback, real pymavlink
on both sides); every test speaks raw MAVLink 2 to it.
"""

from __future__ import annotations

import math
import os
import struct
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from sim import SimConfig, Simulator  # noqa: E402
from tests.helpers import free_udp_port

M = mavutil.mavlink
HOME = (47.397742, 8.545594, 488.0)


class Gcs:
    """A minimal pymavlink ground station on a udpin port."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        hb = self.conn.wait_heartbeat(timeout=10)
        assert hb is not None, "no heartbeat from the sim"
        self.heartbeat = hb
        self.mav = self.conn.mav

    def expect(self, kind: str, timeout: float = 3.0, where=lambda m: True):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=max(0.01, end - time.monotonic()))
            if msg is not None and where(msg):
                return msg
        raise AssertionError(f"no {kind} within {timeout} s")

    def command(self, cmd: int, *params: float, timeout: float = 3.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.expect("COMMAND_ACK", timeout, lambda m: m.command == cmd).result

    def upload(self, items: list[tuple], mission_type: int = 0) -> int:
        """Upload MISSION_ITEM_INT field tuples (frame, command, current, autocontinue, p1..p4, x, y, z)."""
        self.mav.mission_count_send(1, 1, len(items), mission_type)
        while True:
            msg = self.expect_any(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"))
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            self.mav.mission_item_int_send(1, 1, msg.seq, *items[msg.seq], mission_type)

    def download(self, mission_type: int = 0) -> list[tuple]:
        self.mav.mission_request_list_send(1, 1, mission_type)
        count = self.expect("MISSION_COUNT", where=lambda m: m.mission_type == mission_type).count
        out = []
        for seq in range(count):
            self.mav.mission_request_int_send(1, 1, seq, mission_type)
            it = self.expect("MISSION_ITEM_INT", where=lambda m, s=seq: m.seq == s)
            out.append((it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2, it.param3,
                        it.param4, it.x, it.y, it.z))  # fmt: skip
        self.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, mission_type)
        return out

    def expect_any(self, kinds, timeout: float = 3.0):
        msg = self.conn.recv_match(type=list(kinds), blocking=True, timeout=timeout)
        assert msg is not None, f"none of {kinds} within {timeout} s"
        return msg

    def param(self, name: str):
        self.mav.param_request_read_send(1, 1, name.encode(), -1)
        return self.expect("PARAM_VALUE", where=lambda m: m.param_id == name)


@pytest.fixture(scope="module")
def gcs():
    port = free_udp_port()
    with Simulator(SimConfig(speed=5.0, api_port=port, gcs_port=None)) as sim:
        client = Gcs(port)
        client.sim = sim
        yield client
        client.conn.close()


def _deg7(north: float, east: float) -> tuple[int, int]:
    lat = HOME[0] + north / 111_132.0
    lon = HOME[1] + east / (111_320.0 * math.cos(math.radians(HOME[0])))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def six_waypoint_mission() -> list[tuple]:
    """The MAVSDK test's mission as MISSION_ITEM_INT fields: takeoff, 6 waypoints, a speed change, a loiter, RTL."""
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    wps = [(30, 0, 12.0), (30, 40, 12.0), (-20, 40, 15.0), (-20, -10, 15.0), (10, -20, 10.0), (5, 5, 10.0)]
    items = [(rel, M.MAV_CMD_NAV_TAKEOFF, 1, 1, 0.0, 0.0, 0.0, math.nan, *_deg7(0, 0), 10.0)]
    for i, (n, e, h) in enumerate(wps):
        if i == 2:
            items.append((M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 8.0, -1.0, 0.0, 0, 0, 0.0))
        if i == 4:
            items.append((rel, M.MAV_CMD_NAV_LOITER_TIME, 0, 1, 5.0, 0.0, 0.0, math.nan, *_deg7(n, e), h))
        else:
            items.append((rel, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.5, 2.0, 0.0, math.nan, *_deg7(n, e), h))
    items.append((M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0))
    return items


def _same(a: list[tuple], b: list[tuple]) -> bool:
    """Field-for-field equality; NaN equals NaN (a NaN yaw means 'unchanged' and must survive)."""
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b):
        for x, y in zip(ra, rb):
            if isinstance(x, float) and math.isnan(x):
                if not (isinstance(y, float) and math.isnan(y)):
                    return False
            elif struct.pack("<f", x) != struct.pack("<f", y) if isinstance(x, float) else x != y:
                return False
    return True


def test_mission_round_trips_exactly(gcs):
    items = six_waypoint_mission()
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    back = gcs.download()
    # "current" marks the item the vehicle would fly next: the first one
    assert _same([(*it[:2], 1 if i == 0 else 0, *it[3:]) for i, it in enumerate(items)], back), back


def test_fence_and_rally_round_trip_and_are_kept_apart_from_the_mission(gcs):
    mission = six_waypoint_mission()
    assert gcs.upload(mission) == M.MAV_MISSION_ACCEPTED
    g = M.MAV_FRAME_GLOBAL
    square = [(-100, -100), (-100, 100), (100, 100), (100, -100)]
    fence = [(g, 5001, 0, 1, 4.0, 0.0, 0.0, 0.0, *_deg7(n, e), 0.0) for n, e in square]
    fence.append((g, 5004, 0, 1, 15.0, 0.0, 0.0, 0.0, *_deg7(50, 50), 0.0))
    rally = [(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 5100, 0, 1, 0.0, 0.0, 0.0, 0.0, *_deg7(-40, 0), 20.0)]
    assert gcs.upload(fence, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
    assert gcs.upload(rally, M.MAV_MISSION_TYPE_RALLY) == M.MAV_MISSION_ACCEPTED
    assert _same(gcs.download(M.MAV_MISSION_TYPE_FENCE), fence)
    assert _same(gcs.download(M.MAV_MISSION_TYPE_RALLY), rally)
    assert len(gcs.download(0)) == len(mission)
    # clearing the fence leaves the mission alone
    gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_FENCE)
    assert gcs.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert gcs.download(M.MAV_MISSION_TYPE_FENCE) == []
    assert len(gcs.download(0)) == len(mission)
    gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_ALL)
    assert gcs.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert gcs.download(0) == [] and gcs.download(M.MAV_MISSION_TYPE_RALLY) == []


@pytest.mark.parametrize(
    "bad_item, error",
    [
        ((6, 31337, 0, 1, 0.0, 0.0, 0.0, 0.0, 473977420, 85455940, 10.0), M.MAV_MISSION_UNSUPPORTED),
        ((1, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0, 10, 10, -10.0), M.MAV_MISSION_UNSUPPORTED_FRAME),
        (
            (6, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0, 950000000, 85455940, 10.0),
            M.MAV_MISSION_INVALID_PARAM5_X,
        ),
        (
            (6, M.MAV_CMD_NAV_WAYPOINT, 0, 1, -3.0, 0.0, 0.0, 0.0, 473977420, 85455940, 10.0),
            M.MAV_MISSION_INVALID_PARAM1,
        ),
        (
            (6, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0, 473977420, 85455940, math.nan),
            M.MAV_MISSION_INVALID_PARAM7,
        ),
    ],
)
def test_a_bad_item_is_refused_with_its_error_and_the_old_mission_survives(gcs, bad_item, error):
    good = six_waypoint_mission()
    assert gcs.upload(good) == M.MAV_MISSION_ACCEPTED
    assert gcs.upload([*good[:3], bad_item, *good[3:]]) == error
    assert len(gcs.download()) == len(good)


def test_out_of_sequence_items_and_bad_requests_get_mission_errors(gcs):
    good = six_waypoint_mission()
    assert gcs.upload(good) == M.MAV_MISSION_ACCEPTED
    gcs.mav.mission_count_send(1, 1, 3, 0)
    assert gcs.expect("MISSION_REQUEST_INT").seq == 0
    gcs.mav.mission_item_int_send(1, 1, 2, *good[2], 0)  # skips 0 and 1
    assert gcs.expect("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    gcs.mav.mission_item_int_send(1, 1, 0, *good[0], 0)  # an item nobody asked for
    assert gcs.expect("MISSION_ACK").type == M.MAV_MISSION_DENIED
    gcs.mav.mission_request_int_send(1, 1, 999, 0)
    assert gcs.expect("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    gcs.mav.mission_count_send(1, 1, 5, 7)  # no such mission type
    assert gcs.expect("MISSION_ACK").type == M.MAV_MISSION_UNSUPPORTED
    gcs.mav.mission_count_send(1, 1, 60000, 0)
    assert gcs.expect("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
    assert len(gcs.download()) == len(good)


def test_parameters_list_read_and_set_with_px4_int_encoding(gcs):
    gcs.mav.param_request_list_send(1, 1)
    first = gcs.expect("PARAM_VALUE")
    names = {first.param_id}
    while len(names) < first.param_count:
        names.add(gcs.expect("PARAM_VALUE").param_id)
    for name in (
        "MIS_TAKEOFF_ALT",
        "MPC_XY_CRUISE",
        "RTL_RETURN_ALT",
        "NAV_DLL_ACT",
        "COM_DL_LOSS_T",
        "BAT_LOW_THR",
        "BAT_CRIT_THR",
    ):
        assert name in names
    gcs.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 12.5, M.MAV_PARAM_TYPE_REAL32)
    assert gcs.expect("PARAM_VALUE", where=lambda m: m.param_id == "MIS_TAKEOFF_ALT").param_value == 12.5
    as_float = struct.unpack("<f", struct.pack("<i", 3))[0]  # INT32 travels bytewise, as PX4 sends it
    gcs.mav.param_set_send(1, 1, b"NAV_DLL_ACT", as_float, M.MAV_PARAM_TYPE_INT32)
    v = gcs.expect("PARAM_VALUE", where=lambda m: m.param_id == "NAV_DLL_ACT")
    assert v.param_type == M.MAV_PARAM_TYPE_INT32 and struct.unpack("<i", struct.pack("<f", v.param_value))[0] == 3
    gcs.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 500.0, M.MAV_PARAM_TYPE_REAL32)  # out of range: refused
    assert gcs.expect("PARAM_VALUE", where=lambda m: m.param_id == "MPC_XY_CRUISE").param_value == 5.0
    gcs.mav.param_set_send(1, 1, b"NAV_DLL_ACT", 2.0, M.MAV_PARAM_TYPE_INT32)  # a C-cast sender works too
    v = gcs.expect("PARAM_VALUE", where=lambda m: m.param_id == "NAV_DLL_ACT")
    assert struct.unpack("<i", struct.pack("<f", v.param_value))[0] == 2
    assert gcs.sim.params["MIS_TAKEOFF_ALT"] == 12.5


def test_commands_get_acks_and_nacks(gcs):
    assert gcs.command(31337) == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.5) == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == M.MAV_RESULT_ACCEPTED  # forced arm
    assert gcs.sim.autopilot.armed
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED  # on the ground: disarms
    assert not gcs.sim.autopilot.armed
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 9) == M.MAV_RESULT_UNSUPPORTED  # AUTO.PRECLAND: not here
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3) == M.MAV_RESULT_ACCEPTED  # AUTO.LOITER
    assert gcs.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, -5.0) == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1000) == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    ver = gcs.expect("AUTOPILOT_VERSION")
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    assert abs(gcs.expect("HOME_POSITION").latitude - HOME[0] * 1e7) < 100
    # COMMAND_INT too: a reposition while standing on the ground is refused
    gcs.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, math.nan,
                             473977420, 85455940, 500.0)  # fmt: skip
    assert gcs.expect("COMMAND_ACK", where=lambda m: m.command == M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_DENIED


def test_a_mode_change_is_heartbeated_at_once_not_at_the_next_1_hz_beat(gcs):
    """Four mode changes inside a fraction of a second: each shows in its own HEARTBEAT, in order.

    MAVSDK's flight_mode comes only from heartbeats; at a high sim --speed a mode lasting a few sim seconds
    would otherwise fall between two 1 Hz beats and never be seen.
    """
    posctl, hold = 3 << 16, (4 << 16) | (3 << 24)
    modes = []  # custom_mode of every heartbeat, in arrival order
    t0 = time.monotonic()
    for main, sub in [(3, 0), (4, 3), (3, 0), (4, 3)]:  # POSCTL, HOLD, POSCTL, HOLD
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, main, sub, 0, 0, 0, 0)
        while True:
            msg = gcs.expect_any(("COMMAND_ACK", "HEARTBEAT"))
            if msg.get_type() == "HEARTBEAT":
                modes.append(msg.custom_mode)
            elif msg.command == M.MAV_CMD_DO_SET_MODE:
                assert msg.result == M.MAV_RESULT_ACCEPTED
                break
    switching_s = time.monotonic() - t0
    while (msg := gcs.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)) is not None:
        modes.append(msg.custom_mode)
        if len(modes) > 20:
            break
    changes = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    tail = changes[changes.index(posctl) :] if posctl in changes else changes
    assert tail[:4] == [posctl, hold, posctl, hold], (f"heartbeat modes {[hex(m) for m in modes]} over "
                                                       f"{switching_s:.2f} s of switching")  # fmt: skip
    assert gcs.sim.autopilot.mode == "HOLD"


def test_heartbeat_and_timestamps_are_px4_octorotor_on_the_sim_clock(gcs):
    hb = gcs.expect("HEARTBEAT")
    assert hb.type == M.MAV_TYPE_OCTOROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    gcs.mav.timesync_send(0, 12345)
    ts = gcs.expect("TIMESYNC", where=lambda m: m.ts1 == 12345)
    att = gcs.expect("ATTITUDE")
    now_ns = gcs.sim.time_ns
    assert 0 < ts.tc1 <= now_ns and 0 < att.time_boot_ms * 1_000_000 <= now_ns
    assert now_ns - att.time_boot_ms * 1_000_000 < 5e9  # recent, on the sim clock (sim runs 5x)
    odo = gcs.expect("ODOMETRY")
    assert odo.frame_id == M.MAV_FRAME_LOCAL_NED and odo.child_frame_id == M.MAV_FRAME_BODY_FRD
    assert abs(odo.time_usec * 1000 - gcs.sim.time_ns) < 5e9
