"""The real MAVSDK (>= 4, asyncio API) flies a mission against ``uavdepth sim`` over UDP loopback.

``uavdepth sim --speed 10`` runs as a subprocess, as a user would start it.
MAVSDK connects to its API port; a pymavlink listener on its GCS port
records truth from HIL_STATE_QUATERNION (which the sim fills with truth)
at 50 Hz of sim time, to check where the vehicle really went.
"""

from __future__ import annotations

import asyncio
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from flights.common.frames import GeoPoint, geodetic_to_ned  # noqa: E402
from tests.helpers import free_udp_port

ROOT = Path(__file__).resolve().parents[2]
HOME = GeoPoint(47.397742, 8.545594, 488.0)


class SimProcess:
    """``uavdepth sim`` in a subprocess, ready once it printed its ready line."""

    def __init__(self, *args: str):
        self.api, self.gcs = free_udp_port(), free_udp_port()
        cmd = [sys.executable, "-m", "flights", "sim", "--api-port", str(self.api), "--gcs-port", str(self.gcs), *args]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if "ready" not in line:
            self.proc.kill()
            raise AssertionError(f"uavdepth sim did not start: {line!r} {self.proc.stderr.read()}")
        self.ready_line = line

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                return self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                return -9
        return self.proc.returncode


class TruthListener(threading.Thread):
    """Records (wall s, sim time s, NED position, ground speed) from HIL_STATE_QUATERNION on the GCS port."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
        self.samples: list[tuple[float, float, np.ndarray, float]] = []
        self.stop_flag = threading.Event()
        self.rate_set = False

    def run(self) -> None:
        while not self.stop_flag.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            if not self.rate_set and msg.get_type() == "HEARTBEAT":
                self.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                mavutil.mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20000, 0, 0, 0, 0, 0)  # fmt: skip
                self.rate_set = True
            if msg.get_type() == "HIL_STATE_QUATERNION":
                ned = geodetic_to_ned(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, HOME)
                self.samples.append((time.monotonic(), msg.time_usec * 1e-6, ned, math.hypot(msg.vx, msg.vy) / 100))

    def close(self) -> None:
        self.stop_flag.set()
        self.join(timeout=5)
        self.conn.close()


async def connect(port: int):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    system = await mavsdk.first_autopilot(15.0)
    assert system is not None, "MAVSDK found no autopilot"
    return mavsdk, system


# waypoints (north, east, height above home, acceptance radius); the speed change and the loiter ride on them
WAYPOINTS = [
    (30, 0, 12, 2.0),
    (30, 40, 12, 2.0),
    (-20, 40, 15, 2.0),
    (-20, -10, 15, 3.0),
    (10, -20, 10, 2.0),
    (5, 5, 10, 2.0),
]
FAST_LEG = 2  # the item reached at 8 m/s (MAVSDK adds DO_CHANGE_SPEED before it)
LOITER_AT, LOITER_S = 4, 5.0


@pytest.mark.slow
def test_mavsdk_flies_a_six_waypoint_mission_then_returns_and_lands():
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    wall0 = time.monotonic()
    sim = SimProcess("--speed", "10", "--param", "RTL_RETURN_ALT=20")
    truth = TruthListener(sim.gcs)
    truth.start()
    modes_seen = set()

    async def fly():
        mavsdk, system = await connect(sim.api)
        try:
            action, mission, telemetry = ActionAsync(system), MissionAsync(system), TelemetryAsync(system)
            items = []
            for i, (n, e, h, r) in enumerate(WAYPOINTS):
                lat, lon, _ = _geodetic(n, e)
                items.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=h,
                                         speed_m_s=8.0 if i == FAST_LEG else (5.0 if i == FAST_LEG + 1 else math.nan),
                                         is_fly_through=False, acceptance_radius_m=r,
                                         loiter_time_s=LOITER_S if i == LOITER_AT else math.nan))  # fmt: skip
            await mission.upload_mission(MissionPlan(items))
            for _ in range(100):  # the estimator needs a moment after boot
                if await telemetry.health_all_ok():
                    break
                await asyncio.sleep(0.1)
            await action.arm()
            await mission.start_mission()
            deadline = time.monotonic() + 45
            while not await mission.is_mission_finished():
                modes_seen.add(await telemetry.flight_mode())
                assert time.monotonic() < deadline, "mission did not finish"
                await asyncio.sleep(0.1)
            await action.return_to_launch()
            while await telemetry.armed():
                modes_seen.add(await telemetry.flight_mode())
                assert time.monotonic() < deadline + 30, "did not land and disarm"
                await asyncio.sleep(0.1)
            assert not await telemetry.in_air()
        finally:
            mavsdk.destroy()

    try:
        asyncio.run(fly())
    finally:
        truth.close()
        rc = sim.stop()
    wall = time.monotonic() - wall0
    assert rc == 0
    assert FlightMode.MISSION in modes_seen and FlightMode.RETURN_TO_LAUNCH in modes_seen
    pos = np.array([s[2] for s in truth.samples])
    assert len(pos) > 500
    for i, (n, e, h, r) in enumerate(WAYPOINTS):
        d = np.linalg.norm(pos - [n, e, -h], axis=1)
        assert d.min() <= r, f"waypoint {i} missed: closest {d.min():.2f} m > {r} m"
    # it loitered: sim time spent inside the loiter waypoint's radius
    t_sim = np.array([s[1] for s in truth.samples])
    inside = (
        np.linalg.norm(pos - [WAYPOINTS[LOITER_AT][0], WAYPOINTS[LOITER_AT][1], -WAYPOINTS[LOITER_AT][2]], axis=1) < 2.0
    )
    assert np.sum(np.diff(t_sim)[inside[1:]]) >= LOITER_S * 0.9
    # the speed change took effect: 8 m/s on the leg to FAST_LEG
    assert max(s[3] for s in truth.samples) > 7.6
    # back home, on the ground
    assert np.linalg.norm(pos[-1][:2]) < 1.5 and abs(pos[-1][2]) < 0.5
    # sim time advanced ~10x wall time (the timestamps are the sim clock)
    w = np.array([s[0] for s in truth.samples])
    assert 3.0 < (t_sim[-1] - t_sim[0]) / (w[-1] - w[0]) < 11.0  # ~10x; a loaded machine may lag behind
    assert wall < 60.0, f"took {wall:.1f} s of wall time"


def _geodetic(n: float, e: float):
    from flights.common.frames import ned_to_geodetic

    lat, lon, alt = ned_to_geodetic(n, e, 0.0, HOME)
    return float(lat), float(lon), float(alt)


def test_mavsdk_sees_a_px4_octorotor_with_params_and_home():
    """Connection facts MAVSDK depends on: heartbeat, AUTOPILOT_VERSION, HOME_POSITION, params, COMMAND_ACK."""
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    from sim import SimConfig, Simulator

    port = free_udp_port()

    async def check():
        with Simulator(SimConfig(speed=5.0, api_port=port, gcs_port=None)):
            mavsdk, system = await connect(port)
            try:
                action, telemetry, param = ActionAsync(system), TelemetryAsync(system), ParamAsync(system)
                await action.set_takeoff_altitude(7.5)
                assert await action.get_takeoff_altitude() == pytest.approx(7.5)
                assert await param.get_param_int("NAV_DLL_ACT") == 2
                await param.set_param_int("COM_DL_LOSS_T", 12)
                assert await param.get_param_int("COM_DL_LOSS_T") == 12
                for _ in range(50):
                    if await telemetry.health_all_ok():
                        break
                    await asyncio.sleep(0.1)
                home = await telemetry.home()
                assert home.latitude_deg == pytest.approx(HOME.lat, abs=1e-5)
                await action.arm()
                assert await telemetry.armed() or await _eventually(telemetry.armed)
                await action.takeoff()
                assert await _eventually(telemetry.in_air, timeout=10)
                await action.land()
                assert await _eventually(lambda: _not(telemetry.armed), timeout=20)
            finally:
                mavsdk.destroy()

    asyncio.run(check())


async def _not(fn):
    return not await fn()


async def _eventually(fn, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if await fn():
            return True
        await asyncio.sleep(0.1)
    return False


def test_mavsdk_offboard_position_and_velocity_then_goto_and_land():
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    from flights.common.frames import euler_from_quat, ned_to_geodetic
    from sim import SimConfig, Simulator

    port = free_udp_port()

    async def fly(sim):
        mavsdk, system = await connect(port)
        try:
            action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)
            assert await _eventually(lambda: _true(not sim.autopilot.arming_check()), 30), sim.autopilot.arming_check()
            await action.arm()
            await action.takeoff()
            assert await _eventually(lambda: _true(sim.autopilot.mode == "HOLD" and sim.autopilot.in_air), 10)
            await offboard.set_position_ned(PositionNedYaw(10.0, 5.0, -8.0, 90.0))
            await offboard.start()
            assert await telemetry.flight_mode() == FlightMode.OFFBOARD or await _eventually(
                lambda: _true(sim.autopilot.mode == "OFFBOARD")
            )

            def at_target():
                tr = sim.truth()
                yaw = euler_from_quat(tr.q_ned_body)[2]
                near = np.linalg.norm(tr.position_ned - [10.0, 5.0, -8.0]) < 0.5
                return _true(near and abs(math.degrees(yaw) - 90.0) < 3.0)

            assert await _eventually(at_target, 10), sim.truth().position_ned
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 90.0))
            await asyncio.sleep(2.0)  # 10 s of sim time
            assert sim.truth().velocity_ned[1] == pytest.approx(2.0, abs=0.3)
            await offboard.stop()
            assert await _eventually(lambda: _true(sim.autopilot.mode == "HOLD"), 5)
            lat, lon, alt = ned_to_geodetic(-10.0, -10.0, -12.0, sim.cfg.home)
            await action.goto_location(float(lat), float(lon), float(alt), 0.0)

            def at_goto():
                return _true(np.linalg.norm(sim.truth().position_ned - [-10.0, -10.0, -12.0]) < 0.6)

            assert await _eventually(at_goto, 15), sim.truth().position_ned
            await action.land()
            assert await _eventually(lambda: _not(telemetry.armed), 15)
        finally:
            mavsdk.destroy()

    with Simulator(SimConfig(speed=5.0, api_port=port, gcs_port=None, params={"MIS_TAKEOFF_ALT": 5.0})) as sim:
        asyncio.run(fly(sim))


async def _true(value: bool) -> bool:
    return value
