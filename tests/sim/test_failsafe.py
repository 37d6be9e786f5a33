"""Failsafes: GCS link loss, low/critical battery, geofence breach, GPS loss, a failed motor — each ends landed and disarmed.

Link loss and the fence go through MAVLink (a pymavlink ground station on
loopback, the sim paced at 10x because link loss is judged on wall-clock
heartbeats); the rest step the in-process simulator unpaced.
"""

from __future__ import annotations

import math
import os
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from flights.common.frames import euler_from_quat, ned_to_geodetic  # noqa: E402
from sim import SimConfig, Simulator  # noqa: E402
from tests.helpers import free_udp_port, wait_for

M = mavutil.mavlink


def _goto(sim: Simulator, north: float, east: float, height: float) -> None:
    lat, lon, alt = ned_to_geodetic(north, east, -height, sim.cfg.home)
    assert sim.autopilot.reposition(float(lat), float(lon), float(alt), 8.0, math.nan)[0]


def _flying(params=None, at=(20.0, 0.0, 10.0), **cfg) -> Simulator:
    """An unpaced in-process sim hovering at ``at`` (north, east, height)."""
    p = {"MIS_TAKEOFF_ALT": at[2], "RTL_RETURN_ALT": 15.0, **(params or {})}
    sim = Simulator(SimConfig(api_port=None, gcs_port=None, params=p, **cfg))
    sim.run_for(1.0)
    assert sim.autopilot.arm()[0] and sim.autopilot.takeoff()[0]
    assert sim.run_until(lambda s: s.autopilot.mode == "HOLD" and s.autopilot.in_air, 20)
    _goto(sim, *at)
    target = [at[0], at[1], -at[2]]
    assert sim.run_until(
        lambda s: (
            np.linalg.norm(s.truth().position_ned - target) < 0.5 and np.linalg.norm(s.truth().velocity_ned) < 0.2
        ),
        30,
    )
    sim.run_for(1.0)
    return sim


def _ends_landed_and_disarmed(sim: Simulator, timeout: float = 120.0) -> np.ndarray:
    assert sim.run_until(lambda s: not s.autopilot.armed, timeout), f"still armed in {sim.autopilot.mode}"
    tr = sim.truth()
    assert not tr.in_air and abs(tr.position_ned[2] + 0.24) < 0.1  # standing on its feet
    return tr.position_ned


def test_low_battery_returns_home_and_lands():
    sim = _flying()
    sim.inject_fault("battery-drop")  # to halfway between BAT_LOW_THR and BAT_CRIT_THR
    sim.run_for(0.1)
    assert sim.autopilot.mode == "RTL"
    assert any("Low battery" in t for _, t in sim.autopilot.statustext)
    final = _ends_landed_and_disarmed(sim)
    assert np.linalg.norm(final[:2]) < 1.5


def test_critical_battery_lands_where_it_is():
    sim = _flying()
    sim.inject_fault("battery-drop:0.06")
    sim.run_for(0.1)
    assert sim.autopilot.mode == "LAND"
    final = _ends_landed_and_disarmed(sim)
    assert np.linalg.norm(final[:2] - [20.0, 0.0]) < 1.5


def test_gps_loss_descends_and_lands():
    sim = _flying()
    sim.inject_fault("gps-loss")
    assert sim.run_until(lambda s: s.autopilot.mode == "LAND", 2.0)
    final = _ends_landed_and_disarmed(sim)
    assert np.linalg.norm(final[:2] - [20.0, 0.0]) < 5.0  # dead reckoning on the IMU drifts, but not far
    assert sim.autopilot.arm() == (False, "no GPS position estimate")  # it will not arm again without GPS
    assert sim.autopilot.arm(force=True) == (True, "")  # unless forced (MAV_CMD_COMPONENT_ARM_DISARM p2 = 21196)


@pytest.mark.parametrize("action, mode", [(2, "LAND"), (0, "HOLD")])
def test_one_failed_motor_stays_controllable(action, mode):
    sim = _flying(params={"COM_ACT_FAIL_ACT": action})
    sim.inject_fault("motor-failure:3")
    tilts, positions = [], []
    for i in range(8 * 25):
        sim.run_for(0.04)
        tr = sim.truth()
        r, p, _ = euler_from_quat(tr.q_ned_body)
        tilts.append(math.degrees(max(abs(r), abs(p))))
        positions.append(tr.position_ned)
        if i == 10:
            assert sim.autopilot.mode == mode
            assert any("Motor 3 failure" in t for _, t in sim.autopilot.statustext)
    assert max(tilts) < 15.0, f"tilted {max(tilts):.1f} deg"
    drift = np.linalg.norm(np.array(positions)[:, :2] - [20.0, 0.0], axis=1)
    assert drift.max() < 1.5, f"drifted {drift.max():.2f} m"
    if action == 2:
        final = _ends_landed_and_disarmed(sim)
        assert np.linalg.norm(final[:2] - [20.0, 0.0]) < 1.5


# --- over MAVLink -----------------------------------------------------------------


class Gcs:
    """A pymavlink ground station that sends GCS heartbeats at 1 Hz until told to stop."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        assert self.conn.wait_heartbeat(timeout=10) is not None
        self.beating = threading.Event()
        self.beating.set()
        self.closed = threading.Event()
        self.lock = threading.Lock()
        threading.Thread(target=self._beat, daemon=True).start()

    def _beat(self) -> None:
        while not self.closed.is_set():
            if self.beating.is_set():
                with self.lock:
                    self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
            self.closed.wait(1.0)

    def drain(self) -> None:
        """Throw away queued telemetry: at 10x the sim streams ~1200 messages a second, and a full socket
        buffer would drop the reply we are about to wait for."""
        for _ in range(100000):
            if self.conn.recv_msg() is None:
                break

    def command(self, cmd: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(3):  # UDP: retry like any GCS
            self.drain()
            with self.lock:
                self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                msg = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
                if msg is not None and msg.command == cmd:
                    return msg.result
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    def upload(self, items: list[tuple], mission_type: int) -> int:
        self.drain()
        with self.lock:
            self.conn.mav.mission_count_send(1, 1, len(items), mission_type)
        while True:
            msg = self.conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=3)
            assert msg is not None
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            with self.lock:
                self.conn.mav.mission_item_int_send(1, 1, msg.seq, *items[msg.seq], mission_type)

    def close(self) -> None:
        self.closed.set()
        self.conn.close()


def _paced_flight(params: dict):
    port = free_udp_port()
    sim = Simulator(SimConfig(speed=10.0, api_port=port, gcs_port=None, params={"RTL_RETURN_ALT": 15.0, **params}))
    sim.start()
    gcs = None
    try:  # the callers clean up what this returns; clean up here what a failure leaves behind
        gcs = Gcs(port)
        for _ in range(50):
            if not sim.autopilot.arming_check():
                break
            time.sleep(0.1)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        takeoff = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert takeoff == M.MAV_RESULT_ACCEPTED
    except BaseException:
        if gcs is not None:
            gcs.close()
        sim.stop()
        raise
    return sim, gcs


def _reposition_north(sim, gcs, north: float) -> None:
    """DO_REPOSITION to ``north`` m north of home at the takeoff height (8 m)."""
    lat, lon, _ = ned_to_geodetic(north, 0.0, 0.0, sim.cfg.home)
    result = gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, float(lat), float(lon), sim.cfg.home.alt + 8)
    assert result == M.MAV_RESULT_ACCEPTED


def _assert_lands_at_home(sim, timeout_s: float) -> None:
    wait_for(lambda: not sim.truth().armed, timeout_s, "disarmed at home")
    tr = sim.truth()
    assert not tr.in_air and np.linalg.norm(tr.position_ned[:2]) < 1.5


@pytest.mark.parametrize("how", ["heartbeats stop", "link-loss fault"])
def test_gcs_link_loss_returns_home_within_com_dl_loss_t(how):
    sim, gcs = _paced_flight({"MIS_TAKEOFF_ALT": 8.0, "COM_DL_LOSS_T": 5})
    try:
        wait_for(lambda: sim.autopilot.mode == "HOLD" and sim.autopilot.in_air, 10, "HOLD in the air")
        _reposition_north(sim, gcs, 25.0)
        wait_for(lambda: np.linalg.norm(sim.truth().position_ned[:2] - [25, 0]) < 1.0, 10, "the vehicle 25 m north")
        t_lost = time.monotonic()
        if how == "heartbeats stop":
            gcs.beating.clear()
        else:
            sim.inject_fault("link-loss")
        wait_for(lambda: sim.autopilot.mode == "RTL", 8, "RTL after the link loss")
        waited = time.monotonic() - t_lost
        assert 4.0 < waited < 6.5, f"RTL after {waited:.1f} s (COM_DL_LOSS_T = 5 s)"
        _assert_lands_at_home(sim, 20)
    finally:
        gcs.close()
        sim.stop()


def test_leaving_an_uploaded_geofence_returns_home():
    sim, gcs = _paced_flight({"MIS_TAKEOFF_ALT": 8.0})
    try:
        home = sim.cfg.home
        square = [(-40, -40), (-40, 40), (40, 40), (40, -40)]
        items = []
        for n, e in square:
            lat, lon, _ = ned_to_geodetic(n, e, 0.0, home)
            items.append((M.MAV_FRAME_GLOBAL, 5001, 0, 1, 4.0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 0.0))
        assert gcs.upload(items, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
        wait_for(lambda: sim.autopilot.mode == "HOLD" and sim.autopilot.in_air, 10, "HOLD in the air")
        _reposition_north(sim, gcs, 70.0)
        wait_for(lambda: sim.autopilot.mode == "RTL", 15, "RTL at the fence")
        north_at_breach = sim.truth().position_ned[0]
        assert 39.0 < north_at_breach < 46.0, f"breach noticed at {north_at_breach:.1f} m north"
        _assert_lands_at_home(sim, 25)
    finally:
        gcs.close()
        sim.stop()
