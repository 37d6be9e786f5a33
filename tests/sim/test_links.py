"""The sim's serial and TCP links, through the clients a companion computer uses: MAVSDK (via the driver) and pymavlink.

The serial line is a real pseudo-terminal, opened by each client as it would open /dev/ttyACM0; the TCP link is
a real loopback server.  A client at another baud rate than the line's gets bytes that never parse, as on a cable.
"""

from __future__ import annotations

import asyncio
import os
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from flights.common.errors import UserError  # noqa: E402
from mission import route_from_spec  # noqa: E402
from mission.autopilot import Autopilot  # noqa: E402
from mission.links import pymavlink_args  # noqa: E402
from mission.spec import Home, MissionSpec, TakeoffItem, WaypointItem  # noqa: E402
from sim import SimConfig, Simulator  # noqa: E402
from sim.mavlink.transports import SerialTransport  # noqa: E402

M = mavutil.mavlink
HOME = Home(47.397742, 8.545594, 488.0)


def _sim(**cfg) -> Simulator:
    return Simulator(SimConfig(home=HOME.geo(), speed=4.0, api_port=None, gcs_port=None, gusts=False, **cfg))


def test_mavsdk_over_the_sims_serial_line_uploads_and_reads_back_a_mission():
    route = route_from_spec(
        MissionSpec(home=HOME, route=(TakeoffItem(alt=10.0), WaypointItem(north=20.0, east=5.0, alt=10.0)))
    )
    with _sim(serial="pty", baud=921600) as sim:
        line = sim.endpoint.link("serial")
        url = f"serial://{line.path}:921600"

        async def run():
            ap = await Autopilot.connect(url, timeout_s=10)
            try:
                await ap.wait_healthy(60)
                await ap.upload(route)
                return await ap.download()
            finally:
                await ap.close()

        got = asyncio.run(asyncio.wait_for(run(), 120))
    assert [i.TYPE for i in got.items] == [i.TYPE for i in route.items]


def test_pymavlink_over_the_sims_serial_line_arms_and_reads_telemetry():
    with _sim(serial="pty", baud=115200) as sim:
        device, kwargs = pymavlink_args(f"serial://{sim.endpoint.link('serial').path}:115200")
        m = mavutil.mavlink_connection(device, **kwargs, source_system=255)
        try:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
            assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_OCTOROTOR
            pos = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=10)
            assert pos is not None and abs(pos.lat / 1e7 - HOME.lat) < 1e-3
            ok = False
            for _ in range(30):  # the estimate needs a few seconds of GPS before arming is allowed
                m.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
                if ack is not None and ack.command == M.MAV_CMD_COMPONENT_ARM_DISARM and ack.result == 0:
                    ok = True
                    break
                time.sleep(0.3)
            assert ok and sim.autopilot.armed
        finally:
            m.close()


def test_a_client_at_the_wrong_baud_rate_gets_one_message_naming_it():
    with _sim(serial="pty", baud=921600) as sim:
        path = sim.endpoint.link("serial").path
        with pytest.raises(UserError, match=r"none of them MAVLink — a wrong baud rate\?"):
            asyncio.run(Autopilot.connect(f"serial://{path}:57600", timeout_s=3))
        m = mavutil.mavlink_connection(path, baud=57600)
        try:
            assert m.recv_match(type="HEARTBEAT", blocking=True, timeout=2.5) is None  # pymavlink hears nothing either
        finally:
            m.close()
        # the sim kept sending while both clients listened at 57600: every byte of it went out garbled.  (Not
        # dropped_bytes: neither client sends before it hears a heartbeat, so nothing arrives to drop, and a full
        # pty buffer after they close is a race with the end of the test — CI lost it once.)
        assert sim.endpoint.link("serial").garbled_bytes > 0


def test_mavsdk_over_the_sims_tcp_server_and_a_second_client_is_turned_away():
    with _sim(tcp_port=0) as sim:
        tcp = sim.endpoint.link("tcp")

        async def run():
            ap = await Autopilot.connect(f"tcpout://127.0.0.1:{tcp.local_port}", timeout_s=10)
            try:
                await ap.wait_healthy(60)
                other = socket.create_connection(("127.0.0.1", tcp.local_port), timeout=5)
                other.settimeout(5)
                try:
                    assert other.recv(100) == b""  # closed at once: one ground station owns the stream
                finally:
                    other.close()
            finally:
                await ap.close()

        asyncio.run(asyncio.wait_for(run(), 120))
        assert tcp.refused == 1


def test_a_serial_line_carries_no_more_than_its_baud_rate():
    line = SerialTransport("pty", baud=57600)
    reader = os.open(line.path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        t0 = time.monotonic()
        passed = sum(100 for _ in range(400) if line.send(b"\x00" * 100))  # 40 KB offered at once
        elapsed = time.monotonic() - t0
        # 5,760 bytes/s, and at most 0.1 s of it saved up: the rest is lost, as from a full UART buffer
        assert passed <= 5760 * elapsed + 576 and line.dropped_bytes >= 40_000 - passed
    finally:
        os.close(reader)
        line.close()


def test_a_serial_device_that_is_not_there_is_one_message():
    with pytest.raises(UserError, match=r"cannot open serial /dev/ttyNOPE0: No such file or directory"):
        _sim(serial="/dev/ttyNOPE0")
