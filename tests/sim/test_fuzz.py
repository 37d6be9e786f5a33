"""Fuzz: random bytes, corrupted frames and commands with bad parameters while the octocopter hovers.

It must hold its position within 1 m (truth), keep heartbeating at 1 Hz of
wall time, stay armed in HOLD, and still answer a good command afterwards.
The traffic is drawn from a seeded ``random.Random`` so a failure replays.
"""

from __future__ import annotations

import math
import os
import random
import socket
import threading
import time

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from sim import SimConfig, Simulator  # noqa: E402
from tests.helpers import free_udp_port, wait_for

M = mavutil.mavlink
# commands that legitimately change the flight: the fuzzer sends these only with invalid parameters
FLIGHT_COMMANDS = {
    16,
    17,
    19,
    20,
    21,
    22,
    84,
    85,
    176,
    177,
    178,
    179,
    183,
    185,
    192,
    193,
    194,
    252,
    300,
    400,
    410,
    2600,
}
WEIRD = [math.nan, math.inf, -math.inf, 1e38, -1e38, -1.0, 0.0, 3.5, 1e9]


def _bad_flight_command(rng: random.Random, mav) -> bytes:
    """A flight-changing command whose parameters make it invalid (so it must be refused)."""
    cmd = rng.choice(
        [
            (M.MAV_CMD_COMPONENT_ARM_DISARM, [rng.choice([0.5, 2.0, math.nan, -1.0]), 0, 0, 0, 0, 0, 0]),
            (
                M.MAV_CMD_DO_SET_MODE,
                [rng.choice([0, 2, 64]), rng.choice([99, 1e9, math.nan]), rng.choice([77, math.nan]), 0, 0, 0, 0],
            ),
            (
                M.MAV_CMD_DO_REPOSITION,
                [-1, 1, 0, math.nan, rng.choice([200.0, -91.0, math.inf]), rng.choice([500.0, -181.0]), 500.0],
            ),
            (M.MAV_CMD_DO_CHANGE_SPEED, [1, rng.choice([-3.0, 0.0, 1e6, math.nan, math.inf]), -1, 0, 0, 0, 0]),
            (M.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, math.nan, math.nan, math.nan, rng.choice([math.inf, -math.inf, -1e6])]),
            (M.MAV_CMD_MISSION_START, [rng.choice([5000.0, -7.0, 1e9]), 0, 0, 0, 0, 0, 0]),
        ]
    )
    return M.MAVLink_command_long_message(1, 1, cmd[0], 0, *cmd[1]).pack(mav)


def _random_datagram(rng: random.Random, mav) -> bytes:
    kind = rng.randrange(10)
    if kind == 0:  # plain noise
        return rng.randbytes(rng.randrange(0, 300))
    if kind == 1:  # a MAVLink 2 frame start, then garbage
        return b"\xfd" + rng.randbytes(rng.randrange(1, 280))
    if kind == 2:  # a valid frame with one byte flipped (bad CRC or header)
        raw = bytearray(M.MAVLink_param_request_list_message(1, 1).pack(mav))
        raw[rng.randrange(len(raw))] ^= 1 << rng.randrange(8)
        return bytes(raw)
    if kind == 3:  # an unknown or non-flight command with weird parameters
        cmd = rng.randrange(0, 65536)
        while cmd in FLIGHT_COMMANDS:
            cmd = rng.randrange(0, 65536)
        return M.MAVLink_command_long_message(
            1, rng.choice([0, 1]), cmd, 0, *[rng.choice(WEIRD) for _ in range(7)]
        ).pack(mav)
    if kind == 4:
        return _bad_flight_command(rng, mav)
    if kind == 5:  # mission traffic out of the blue
        if rng.random() < 0.5:
            return M.MAVLink_mission_count_message(1, 1, rng.randrange(0, 65536), rng.randrange(0, 256)).pack(mav)
        return M.MAVLink_mission_item_int_message(
            1, 1, rng.randrange(0, 65536), rng.randrange(0, 256), rng.randrange(0, 65536), 0, 1,
            *[rng.choice(WEIRD) for _ in range(4)], rng.randrange(-(2**31), 2**31), rng.randrange(-(2**31), 2**31),
            rng.choice(WEIRD), rng.randrange(0, 256),
        ).pack(mav)  # fmt: skip
    if kind == 6:  # parameters that do not exist or values that are not valid
        name = rng.choice(
            [b"NOPE_" + bytes(str(rng.randrange(999)), "ascii"), b"MPC_XY_CRUISE", b"GF_MAX_HOR_DIST", b"\xff\xfe"]
        )
        value = (
            rng.choice([math.nan, math.inf, -1e30, -5.0])
            if name in (b"MPC_XY_CRUISE", b"GF_MAX_HOR_DIST")
            else rng.choice(WEIRD)
        )
        return M.MAVLink_param_set_message(1, 1, name, value, rng.randrange(0, 12)).pack(mav)
    if kind == 7:  # offboard setpoints full of NaN and inf (not in OFFBOARD mode: must not move it)
        return M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, rng.choice([1, 7, 8, 99]), rng.randrange(0, 65536), *[rng.choice(WEIRD) for _ in range(11)]
        ).pack(mav)
    if kind == 8:  # requests for messages and intervals that do not exist
        return M.MAVLink_command_long_message(
            1, 1, rng.choice([M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_SET_MESSAGE_INTERVAL]), 0,
            rng.choice([rng.randrange(0, 2**24), math.nan, -1.0]), rng.choice(WEIRD), 0, 0, 0, 0, 0,
        ).pack(mav)  # fmt: skip
    # a truncated valid frame
    raw = M.MAVLink_mission_request_int_message(1, 1, rng.randrange(65536), 0).pack(mav)
    return raw[: rng.randrange(1, len(raw))]


def test_random_and_malformed_traffic_does_not_move_or_stall_the_hovering_vehicle():
    port = free_udp_port()
    cfg = SimConfig(speed=2.0, api_port=port, gcs_port=None, params={"MIS_TAKEOFF_ALT": 8.0})
    with Simulator(cfg) as sim:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        assert conn.wait_heartbeat(timeout=10) is not None
        wait_for(lambda: not sim.autopilot.arming_check(), 30, "the vehicle to pass its arming checks")
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        end = time.monotonic() + 20
        while not (sim.autopilot.in_air and sim.autopilot.mode == "HOLD") and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(2.0)  # settle (4 s of sim time)
        assert sim.autopilot.mode == "HOLD"
        hold = sim.truth().position_ned
        track = []
        sim.add_step_listener(lambda tr: track.append(tr.position_ned), 25.0)

        heartbeats = []
        stop = threading.Event()

        def listen():
            while not stop.is_set():
                msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
                if msg is not None:
                    heartbeats.append(time.monotonic())

        listener = threading.Thread(target=listen, daemon=True)
        listener.start()
        rng = random.Random(1234)
        out = M.MAVLink(None, srcSystem=255, srcComponent=190)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sim_addr = ("127.0.0.1", sim.endpoint.local_ports["api"])
        # a fixed amount of traffic, not a fixed time: a loaded 2-core CI machine builds the datagrams ~3x slower
        # (4,420 in 6 s there), and the test is about what 6,000 of them do, not how fast we can make them
        t0 = time.monotonic()
        sent = 0
        while sent < 6000 and time.monotonic() - t0 < 30.0:
            for _ in range(20):
                sock.sendto(_random_datagram(rng, out), sim_addr)
                sent += 1
            time.sleep(0.01)
        fuzz_s = time.monotonic() - t0
        sock.close()
        stop.set()
        listener.join(timeout=2)
        # still answering: a good command gets its ACK.  Drain the thousands of NACKs the fuzz earned first,
        # or the kernel drops the ACK on a full receive buffer
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            conn.recv_match(blocking=True, timeout=0.1)
        ack, end = None, time.monotonic() + 8
        while ack is None and time.monotonic() < end:  # UDP: retry like any GCS would
            conn.mav.command_long_send(1, 1, M.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0)
            retry = time.monotonic() + 1.0
            while ack is None and time.monotonic() < retry:
                msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
                if msg is not None and msg.command == M.MAV_CMD_GET_HOME_POSITION:
                    ack = msg
        conn.close()

        assert sent == 6000, f"only {sent} datagrams built and sent in 30 s"
        assert sim.endpoint.received > 1000  # it really parsed and handled traffic
        dev = np.linalg.norm(np.array(track) - hold, axis=1)
        assert dev.max() < 1.0, f"moved {dev.max():.2f} m"
        beats = [t for t in heartbeats if t0 <= t <= t0 + fuzz_s]
        assert len(beats) >= int(fuzz_s) - 1, f"{len(beats)} heartbeats in {fuzz_s:.1f} s"
        assert np.diff(heartbeats).max() < 2.0
        assert sim.autopilot.armed and sim.autopilot.in_air and sim.autopilot.mode == "HOLD"
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, (
            sim._thread.is_alive(),
            sim._error,
            sim.endpoint.errors,
            sim.endpoint.received,
        )
