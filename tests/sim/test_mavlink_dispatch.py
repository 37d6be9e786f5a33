"""The MAVLink dispatcher and its handlers, without JSBSim or sockets: decoded pymavlink messages in, replies out.

The vehicle is the point-mass autopilot of :mod:`tests.sim.autopilot_fakes`; the endpoint has no links of
its own: each test hands the dispatcher a :class:`Link` over a transport that only records the bytes.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from sim.mavlink import (  # noqa: E402
    API_RATES,
    BatterySnapshot,
    EstimateSnapshot,
    MavlinkEndpoint,
    Snapshot,
    TruthSnapshot,
    validate_item,
)
from sim.mavlink.dispatch import Dispatcher  # noqa: E402
from sim.mavlink.link import Link  # noqa: E402
from tests.sim.autopilot_fakes import HOME, PointMass  # noqa: E402

GCS_SYS, GCS_COMP = 255, 190


class RecordingTransport:
    """A transport that keeps what is sent and never receives anything."""

    def __init__(self):
        self.data: list[bytes] = []

    def send(self, data: bytes) -> bool:
        self.data.append(data)
        return True

    def receive(self) -> list[bytes]:
        return []

    def filenos(self) -> list[int]:
        return []

    def close(self) -> None:
        pass


class FakeSource:
    """What the simulator gives the endpoint: the sim clock and a telemetry snapshot."""

    def __init__(self, throttle: float = 0.5):
        self.time_ns = 1_000_000_000
        self.throttle = throttle

    @property
    def time_s(self) -> float:
        return self.time_ns / 1e9

    def telemetry_snapshot(self) -> Snapshot:
        est = EstimateSnapshot(
            p=(1.0, 2.0, -3.0), v=(0.5, 0.0, -0.25), q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0),
            euler=(0.1, -0.2, math.pi / 2), velocity_body=(0.0, -0.5, -0.25), pose_variance=(0.1,) * 6,
            velocity_variance=(0.01,) * 3, initialised=True, gps_valid=True,
        )  # fmt: skip
        truth = TruthSnapshot((HOME.lat, HOME.lon, HOME.alt + 3.0), (0.5, 0.0, -0.25), (1.0, 0.0, 0.0, 0.0),
                              (0.0, 0.0, 0.0), (0.0, 0.0, -9.80665))  # fmt: skip
        battery = BatterySnapshot(24.0, 10.0, 0.8, 6, 57600.0, 3200.0)
        return Snapshot(self.time_ns, est, truth, battery, None, self.throttle)


@pytest.fixture
def vehicle():
    """(endpoint, link, point mass): an endpoint on the point-mass autopilot, a link that records."""
    pm = PointMass()
    ep = MavlinkEndpoint(pm.ap, FakeSource(), "127.0.0.1", None, None)
    lk = Link("api", RecordingTransport(), API_RATES)
    yield ep, lk, pm
    ep.close()


_GCS = M.MAVLink(None, srcSystem=GCS_SYS, srcComponent=GCS_COMP)


def incoming(msg):
    """``msg`` as the endpoint receives it: packed by a ground station and decoded again."""
    parser = M.MAVLink(None)
    return parser.decode(bytearray(msg.pack(_GCS)))


def send(ep, lk, msg) -> list:
    """Hand ``msg`` to the dispatcher; the messages sent back on the link."""
    lk.transport.data.clear()
    ep.dispatcher.handle(ep, lk, incoming(msg))
    parser = M.MAVLink(None)
    return [parser.decode(bytearray(d)) for d in lk.transport.data]


def command(cmd: int, *params: float, target_system: int = 1, target_component: int = 1):
    p = list(params) + [0.0] * (7 - len(params))
    return M.MAVLink_command_long_message(target_system, target_component, cmd, 0, *p)


def only_ack(replies, cmd: int) -> int:
    assert [r.get_type() for r in replies] == ["COMMAND_ACK"]
    ack = replies[0]
    assert ack.command == cmd and (ack.target_system, ack.target_component) == (GCS_SYS, GCS_COMP)
    return ack.result


def test_an_unknown_command_is_acked_unsupported(vehicle):
    ep, lk, _ = vehicle
    assert only_ack(send(ep, lk, command(M.MAV_CMD_DO_WINCH)), M.MAV_CMD_DO_WINCH) == M.MAV_RESULT_UNSUPPORTED


def test_arm_and_disarm_go_to_the_autopilot(vehicle):
    ep, lk, pm = vehicle
    arm = M.MAV_CMD_COMPONENT_ARM_DISARM
    assert only_ack(send(ep, lk, command(arm, 1)), arm) == M.MAV_RESULT_ACCEPTED
    assert pm.status.armed
    assert only_ack(send(ep, lk, command(arm, 7)), arm) == M.MAV_RESULT_DENIED  # neither 0 nor 1
    assert only_ack(send(ep, lk, command(arm, 0)), arm) == M.MAV_RESULT_ACCEPTED
    assert not pm.status.armed


def test_messages_for_another_system_or_component_are_dropped(vehicle):
    ep, lk, pm = vehicle
    arm = M.MAV_CMD_COMPONENT_ARM_DISARM
    assert send(ep, lk, command(arm, 1, target_system=2)) == []
    assert send(ep, lk, command(arm, 1, target_component=5)) == []
    assert not pm.status.armed
    assert only_ack(send(ep, lk, command(arm, 1, target_system=0, target_component=0)), arm) == 0  # broadcast


def test_command_int_reaches_the_same_handler(vehicle):
    ep, lk, pm = vehicle
    msg = M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0)
    assert only_ack(send(ep, lk, msg), M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    assert pm.status.armed


def test_request_message_acks_then_sends_it(vehicle):
    ep, lk, _ = vehicle
    req = M.MAV_CMD_REQUEST_MESSAGE
    replies = send(ep, lk, command(req, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert [r.get_type() for r in replies] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert replies[0].result == M.MAV_RESULT_ACCEPTED
    assert replies[1].capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert only_ack(send(ep, lk, command(req, M.MAVLINK_MSG_ID_SERIAL_CONTROL)), req) == M.MAV_RESULT_UNSUPPORTED


def test_message_intervals_are_set_and_read_per_link(vehicle):
    ep, lk, _ = vehicle
    att = M.MAVLINK_MSG_ID_ATTITUDE
    set_, get = M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL
    assert only_ack(send(ep, lk, command(set_, att, 200_000)), set_) == M.MAV_RESULT_ACCEPTED
    assert lk.intervals[att] == pytest.approx(0.2)
    replies = send(ep, lk, command(get, att))
    assert [r.get_type() for r in replies] == ["MESSAGE_INTERVAL", "COMMAND_ACK"]
    assert abs(replies[0].interval_us - 200_000) <= 1  # int() of the float interval: 199999 today
    assert only_ack(send(ep, lk, command(set_, att, -1)), set_) == M.MAV_RESULT_ACCEPTED
    assert lk.intervals[att] == 0.0
    assert only_ack(send(ep, lk, command(set_, att, 0)), set_) == M.MAV_RESULT_ACCEPTED
    assert lk.intervals[att] == pytest.approx(1 / API_RATES[att])
    assert only_ack(send(ep, lk, command(set_, att, -5)), set_) == M.MAV_RESULT_DENIED
    assert only_ack(send(ep, lk, command(set_, 99_999, 1000)), set_) == M.MAV_RESULT_UNSUPPORTED


def _waypoint(seq: int, **fields):
    lat, lon = int(round(HOME.lat * 1e7)), int(round(HOME.lon * 1e7))
    item = dict(frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=M.MAV_CMD_NAV_WAYPOINT, p1=0.0, p2=0.0,
                x=lat + 1000, y=lon, z=10.0, mission_type=M.MAV_MISSION_TYPE_MISSION) | fields  # fmt: skip
    return M.MAVLink_mission_item_int_message(
        1, 1, seq, item["frame"], item["command"], 0, 1, item["p1"], item["p2"], 0.0, math.nan,
        item["x"], item["y"], item["z"], item["mission_type"],
    )  # fmt: skip


def test_a_mission_upload_requests_each_item_and_acks(vehicle):
    ep, lk, pm = vehicle
    replies = send(ep, lk, M.MAVLink_mission_count_message(1, 1, 2, M.MAV_MISSION_TYPE_MISSION))
    assert [(r.get_type(), r.seq) for r in replies] == [("MISSION_REQUEST_INT", 0)]
    assert [(r.get_type(), r.seq) for r in send(ep, lk, _waypoint(0))] == [("MISSION_REQUEST_INT", 1)]
    assert [(r.get_type(), r.seq) for r in send(ep, lk, _waypoint(0))] == [("MISSION_REQUEST_INT", 1)]  # a duplicate
    (ack,) = send(ep, lk, _waypoint(1, z=20.0))
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_ACCEPTED
    assert [it.z for it in pm.ap.missions[0]] == [10.0, 20.0]
    assert lk.upload is None


def test_a_bad_item_ends_the_upload_with_its_error(vehicle):
    ep, lk, pm = vehicle
    send(ep, lk, M.MAVLink_mission_count_message(1, 1, 1, M.MAV_MISSION_TYPE_MISSION))
    (ack,) = send(ep, lk, _waypoint(0, p2=-1.0))  # a negative acceptance radius
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_INVALID_PARAM2
    assert lk.upload is None and pm.ap.missions[0] == []
    (ack,) = send(ep, lk, _waypoint(0))  # no upload in progress
    assert ack.type == M.MAV_MISSION_DENIED


def test_validate_item_checks_fence_shapes():
    from sim.autopilot import MissionItem

    lat, lon = int(round(HOME.lat * 1e7)), int(round(HOME.lon * 1e7))
    polygon = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    circle = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def fence(cmd, p1, frame=rel):
        return MissionItem(0, frame, cmd, 0, 1, p1, 0.0, 0.0, 0.0, lat, lon, 0.0, M.MAV_MISSION_TYPE_FENCE)

    assert validate_item(fence(polygon, 4)) == M.MAV_MISSION_ACCEPTED
    assert validate_item(fence(polygon, 2)) == M.MAV_MISSION_INVALID_PARAM1  # fewer than 3 vertices
    assert validate_item(fence(circle, 0.0)) == M.MAV_MISSION_INVALID_PARAM1  # no radius
    assert validate_item(fence(circle, 50.0, frame=M.MAV_FRAME_MISSION)) == M.MAV_MISSION_UNSUPPORTED_FRAME
    assert validate_item(fence(M.MAV_CMD_NAV_WAYPOINT, 0.0)) == M.MAV_MISSION_UNSUPPORTED


def test_param_set_takes_bytewise_and_c_cast_ints(vehicle):
    import struct

    ep, lk, pm = vehicle
    bytewise = struct.unpack("<f", struct.pack("<i", 3))[0]
    (reply,) = send(ep, lk, M.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", bytewise, M.MAV_PARAM_TYPE_INT32))
    assert reply.get_type() == "PARAM_VALUE" and pm.ap.params["NAV_DLL_ACT"] == 3
    assert struct.unpack("<i", struct.pack("<f", reply.param_value))[0] == 3
    send(ep, lk, M.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", 2.0, M.MAV_PARAM_TYPE_INT32))  # a C cast
    assert pm.ap.params["NAV_DLL_ACT"] == 2
    assert send(ep, lk, M.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)) == []


def test_telemetry_comes_from_the_snapshot(vehicle):
    ep, _, _ = vehicle
    att = ep.message(M.MAVLINK_MSG_ID_ATTITUDE)
    assert (att.time_boot_ms, att.roll, att.pitch, att.yaw) == (1000, 0.1, -0.2, math.pi / 2)
    hud = ep.message(M.MAVLINK_MSG_ID_VFR_HUD)
    assert (hud.throttle, hud.heading) == (50, 90)
    ep.source.throttle = 1.7  # more than the rotors can: shown as 100 %
    ep.source.time_ns += 4_000_000  # a new tick: a new snapshot
    assert ep.message(M.MAVLINK_MSG_ID_VFR_HUD).throttle == 100
    gps = ep.message(M.MAVLINK_MSG_ID_GPS_RAW_INT)
    assert (gps.fix_type, gps.satellites_visible) == (M.GPS_FIX_TYPE_NO_FIX, 0)
    assert ep.message(M.MAVLINK_MSG_ID_SERIAL_CONTROL) is None


def test_a_dispatcher_routes_by_type_and_by_mav_cmd():
    seen = []
    d = Dispatcher(
        messages={"PING": lambda ep, lk, msg: seen.append(("ping", msg.seq))},
        commands={M.MAV_CMD_DO_SET_SERVO: lambda ep, lk, c: seen.append(("servo", c.params[0])) or 0},
    )
    lk = Link("api", RecordingTransport(), {})
    d.handle(None, lk, incoming(M.MAVLink_ping_message(0, 7, 1, 1)))
    d.handle(None, lk, incoming(command(M.MAV_CMD_DO_SET_SERVO, 3)))
    d.handle(None, lk, incoming(M.MAVLink_system_time_message(0, 0)))  # no handler: ignored
    assert seen == [("ping", 7), ("servo", 3.0)]
    assert len(lk.transport.data) == 1  # the servo command's ACK
