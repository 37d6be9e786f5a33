"""The driver's commands and telemetry against the simulated vehicle, in-process and through the CLI."""

from __future__ import annotations

import asyncio
import dataclasses
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from mission import route_from_spec, save_route
from mission.mavlink import to_mavlink_indexed
from mission.spec import Home, MissionSpec, TakeoffItem, WaypointItem
from tests.helpers import free_udp_port, stop_process

pytestmark = pytest.mark.slow

HOME = Home(47.397742, 8.545594, 488.0)
SPEED = 8.0  # sim seconds per wall second (the sim runs slower, never faster, when the host is busy)


def _out_and_back():
    spec = MissionSpec(
        home=HOME,
        route=(
            TakeoffItem(alt=12.0),
            WaypointItem(north=80.0, east=0.0, alt=12.0, speed=5.0),
            WaypointItem(north=0.0, east=30.0, alt=12.0),
        ),
        finish="land_home",
    )
    return route_from_spec(spec)


async def _first(aiter, pred=lambda s: True, timeout=20.0):
    async def get():
        async for s in aiter:
            if pred(s):
                return s

    return await asyncio.wait_for(get(), timeout)


async def sim_sleep(sim, seconds: float) -> None:
    """Wait ``seconds`` of sim time (the sim may run slower than asked on a busy host)."""
    end = sim.time_s + seconds
    while sim.time_s < end:
        await asyncio.sleep(0.01)


def test_pause_resume_rtl_land_and_typed_telemetry():
    from mission.autopilot import (
        AttitudeSample,
        Autopilot,
        BatterySample,
        FlagSample,
        GpsSample,
        ModeSample,
        PositionSample,
        VelocitySample,
    )
    from sim import SimConfig, Simulator

    port = free_udp_port()
    cfg = SimConfig(home=HOME.geo(), speed=SPEED, api_port=port, gcs_port=None, gusts=False)
    route = _out_and_back()
    with Simulator(cfg) as sim:

        async def run():
            ap = await Autopilot.connect(f"udpin://127.0.0.1:{port}", timeout_s=20)
            try:
                await ap.wait_healthy(60)
                tel = ap.telemetry
                pos = await _first(tel.position())
                assert isinstance(pos, PositionSample) and abs(pos.lat - HOME.lat) < 1e-4
                att = await _first(tel.attitude())
                assert isinstance(att, AttitudeSample) and abs(np.linalg.norm(att.q_ned_body) - 1) < 1e-3
                assert isinstance(await _first(tel.battery()), BatterySample)
                gps = await _first(tel.gps())
                assert isinstance(gps, GpsSample) and gps.fix_type >= 3
                disarmed = await _first(tel.armed())
                assert isinstance(disarmed, FlagSample) and disarmed.value is False
                await ap.upload(route)
                await ap.arm()
                assert (await _first(tel.armed(), lambda s: s.value)).value
                await ap.start()
                # Outbound leg (MAVLink item 1 is the first waypoint): pause halfway.
                await _first(
                    ap.progress(),
                    lambda p: p.current >= 1 and p.distance_to_next_m is not None and p.distance_to_next_m < 50,
                    60,
                )
                await ap.pause()
                mode = await _first(tel.flight_mode(), lambda m: m.mode == "HOLD")
                assert isinstance(mode, ModeSample)
                await sim_sleep(sim, 4.0)  # braking
                held = sim.truth()
                await sim_sleep(sim, 3.0)
                assert np.linalg.norm(sim.truth().position_ned[:2] - held.position_ned[:2]) < 1.0  # holding
                await ap.resume()
                await _first(tel.flight_mode(), lambda m: m.mode == "MISSION")
                await sim_sleep(sim, 3.0)
                assert np.linalg.norm(sim.truth().velocity_ned[:2]) > 1.0  # moving again
                vel = await _first(tel.velocity())
                assert isinstance(vel, VelocitySample) and np.hypot(*vel.velocity_ned[:2]) > 1.0
                await ap.abort()  # brake to a hover
                await _first(tel.flight_mode(), lambda m: m.mode == "HOLD")
                await sim_sleep(sim, 4.0)
                assert np.linalg.norm(sim.truth().velocity_ned[:2]) < 0.5
                await ap.rtl()
                await _first(tel.flight_mode(), lambda m: m.mode == "RETURN_TO_LAUNCH")
                await sim_sleep(sim, 2.0)
                await ap.land()
                await _first(tel.flight_mode(), lambda m: m.mode == "LAND")
                assert (await _first(tel.in_air())).value
                await ap.wait_landed(120)
            finally:
                await ap.close()

        asyncio.run(asyncio.wait_for(run(), 400))  # generous on a loaded host
        assert not sim.truth().in_air


def test_cli_upload_download_start_against_uavdepth_sim(cli, tmp_path):
    route = _out_and_back()
    plan = tmp_path / "out.plan"
    save_route(route, plan)
    port = free_udp_port()
    gcs = free_udp_port()
    url = f"udpin://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flights",
            "sim",
            "--speed",
            str(SPEED),
            "--api-port",
            str(port),
            "--gcs-port",
            str(gcs),
            "--no-gusts",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        up = cli("mission", "upload", str(plan), "--connect", url, "--timeout", "20")
        assert up.returncode == 0, up.stderr
        assert f"uploaded {len(route.items)} items" in up.stdout
        back = tmp_path / "back.plan"
        down = cli("mission", "download", str(back), "--connect", url, "--timeout", "20")
        assert down.returncode == 0, down.stderr
        from mission import load_route

        got = load_route(back)
        assert [i.TYPE for i in got.items] == [i.TYPE for i in route.items]
        for a, b in zip(got.items, route.items):
            if hasattr(b, "lat") and b.lat is not None:
                assert abs(a.lat - b.lat) < 1e-7 and abs(a.lon - b.lon) < 1e-7
        t0 = time.monotonic()
        start = cli("mission", "start", "--connect", url, "--timeout", "60", timeout=240)
        assert start.returncode == 0, start.stderr
        assert "mission started" in start.stdout and "mission finished" in start.stdout and "landed" in start.stdout
        assert time.monotonic() - t0 > 5
        # The other verbs, each its own connection, as a user would type them.
        assert cli("mission", "upload", str(plan), "--connect", url, "--timeout", "20").returncode == 0
        for verb, words in (
            ("start", "mission started"),
            ("pause", "paused"),
            ("resume", "resumed"),
            ("rtl", "returning to launch"),
            ("land", "landing"),
        ):
            extra = ["--no-wait"] if verb == "start" else []
            out = cli("mission", verb, *extra, "--connect", url, "--timeout", "30")
            assert out.returncode == 0, (verb, out.stderr)
            assert words in out.stdout
    finally:
        stop_process(sim)


def test_no_gps_ends_in_clear_messages_not_hangs():
    from flights.common.errors import UserError
    from mission.autopilot import Autopilot
    from sim import SimConfig, Simulator

    port = free_udp_port()
    cfg = SimConfig(home=HOME.geo(), speed=SPEED, api_port=port, gcs_port=None, faults=("gps-loss@0",))
    with Simulator(cfg):

        async def run():
            ap = await Autopilot.connect(f"udpin://127.0.0.1:{port}", timeout_s=20)
            try:
                with pytest.raises(UserError) as err:
                    await ap.wait_healthy(3)
                assert str(err.value).startswith(f"udpin://127.0.0.1:{port}: vehicle not ready after 3 s: no GPS fix")
                # the autopilot's own reason, from its STATUSTEXT, not a generic hint
                with pytest.raises(UserError, match=r'arm failed: \w+ — the autopilot says: "Arming denied: no GPS'):
                    await ap.arm()
            finally:
                await ap.close()

        asyncio.run(asyncio.wait_for(run(), 120))


def test_poses_are_at_home_when_the_estimator_origin_is_elsewhere():
    """As on a real PX4 (EKF origin at the first GPS fix, home at arming): local positions are relative to an
    origin 35 m north, 20 m west of home, and the driver puts them at home — from GPS_GLOBAL_ORIGIN, or, for
    an autopilot that does not answer it, from HOME_POSITION's geodetic and local coordinates of one point."""
    from flights.common.frames import geodetic_to_ned
    from mission.autopilot import Autopilot
    from sim import SimConfig, Simulator

    port = free_udp_port()
    cfg = SimConfig(home=HOME.geo(), speed=SPEED, api_port=port, gcs_port=None, estimator_origin=(35.0, -20.0, 0.0))
    with Simulator(cfg):

        async def run():
            ap = await Autopilot.connect(f"udpin://127.0.0.1:{port}", timeout_s=20)
            try:
                await ap.wait_healthy(30)
                raw = await _first(ap.telemetry.odometry())
                assert np.hypot(raw.position_ned[0] + 35.0, raw.position_ned[1] - 20.0) < 2.0  # origin frame
                origin = await ap.estimator_origin(10)
                assert np.allclose(
                    geodetic_to_ned(origin.lat, origin.lon, origin.alt, HOME.geo()), [35, -20, 0], atol=0.02
                )
                offset = await ap.use_home_frame(HOME.geo())
                assert np.allclose(offset, [35.0, -20.0, 0.0], atol=0.02)
                at_home = await _first(ap.telemetry.odometry())
                assert np.hypot(at_home.position_ned[0], at_home.position_ned[1]) < 2.0  # on the ground at home

                # an autopilot without GPS_GLOBAL_ORIGIN: the same origin from HOME_POSITION
                async def refuse():
                    raise asyncio.TimeoutError

                ap.telemetry.gps_global_origin = refuse
                fallback = await ap.estimator_origin(10)
                assert np.allclose(
                    geodetic_to_ned(fallback.lat, fallback.lon, fallback.alt, HOME.geo()), [35, -20, 0], atol=0.05
                )
            finally:
                await ap.close()

        asyncio.run(asyncio.wait_for(run(), 120))


def test_fence_and_rally_points_go_up_and_come_back(caplog):
    from mission.autopilot import Autopilot
    from mission.spec import FenceCircle, FencePolygon, Geofence, RallyPoint
    from sim import SimConfig, Simulator

    d = 0.003
    fence = Geofence(
        polygons=(
            FencePolygon(
                (
                    (HOME.lat - d, HOME.lon - d),
                    (HOME.lat - d, HOME.lon + d),
                    (HOME.lat + d, HOME.lon + d),
                    (HOME.lat + d, HOME.lon - d),
                )
            ),
        ),
        circles=(FenceCircle(HOME.lat + 0.001, HOME.lon, 15.0, inclusion=False),),
    )
    spec = MissionSpec(
        home=HOME,
        route=(TakeoffItem(alt=10.0), WaypointItem(north=30.0, east=30.0, alt=10.0)),
        geofence=fence,
        rally=(RallyPoint(north=-30.0, east=10.0, alt=15.0),),
        finish="rtl",
    )
    route = route_from_spec(spec)
    port = free_udp_port()
    cfg = SimConfig(home=HOME.geo(), speed=SPEED, api_port=port, gcs_port=None)
    with Simulator(cfg):

        async def run():
            ap = await Autopilot.connect(f"udpin://127.0.0.1:{port}", timeout_s=20)
            try:
                await ap.home()
                await ap.upload(route)
                got = await ap.download()
                assert "planned for a home" not in caplog.text
                far = route_from_spec(dataclasses.replace(spec, home=Home(HOME.lat + 0.01, HOME.lon, HOME.alt)))
                await ap.upload(far)
                assert "the route was planned for a home 11" in caplog.text  # ~1.1 km north
                return got
            finally:
                await ap.close()

        got = asyncio.run(asyncio.wait_for(run(), 120))
    assert [i.TYPE for i in got.items] == [i.TYPE for i in route.items]
    (poly,) = got.geofence.polygons
    assert poly.inclusion and np.allclose(poly.points, fence.polygons[0].points, atol=1e-7)
    (circle,) = got.geofence.circles
    assert not circle.inclusion and circle.radius == 15.0 and abs(circle.lat - fence.circles[0].lat) < 1e-7
    (rally,) = got.rally
    assert abs(rally.lat - route.rally[0].lat) < 1e-7 and rally.alt == 15.0


def test_mission_start_follows_to_the_last_waypoint_or_to_landed_and_disarmed_printing_without_a_tty(cli, tmp_path):
    """`mission start` as a pilot expects: it returns when a mission that ends in the air holds at its last waypoint
    (on the point, not metres short), and when one that ends in an RTL has landed and disarmed (it used to wait
    for ever); progress, modes and the autopilot's messages are lines, since stdout is no terminal here."""
    from sim import SimConfig, Simulator

    port = free_udp_port()
    url = f"udpin://127.0.0.1:{port}"
    out = route_from_spec(
        MissionSpec(home=HOME, route=(TakeoffItem(alt=10.0), WaypointItem(north=25.0, east=0.0, alt=10.0)))
    )
    back = route_from_spec(MissionSpec(home=HOME, route=(WaypointItem(north=25.0, east=20.0, alt=10.0),), finish="rtl"))
    save_route(out, tmp_path / "out.plan")
    save_route(back, tmp_path / "back.plan")
    cfg = SimConfig(home=HOME.geo(), speed=SPEED, api_port=port, gcs_port=None, gusts=False)
    with Simulator(cfg) as sim:
        assert cli("mission", "upload", str(tmp_path / "out.plan"), "--connect", url, "--timeout", "20").returncode == 0
        start = cli("mission", "start", "--connect", url, "--timeout", "60", timeout=240)
        assert start.returncode == 0, start.stderr
        lines = start.stdout.splitlines()
        n = len(to_mavlink_indexed(out.items, out.home))
        assert lines[:2] == ["mission started", f"item 1/{n}"] and f"item {n}/{n} reached" in lines, start.stdout
        assert lines[-1] == "mission finished; holding at its last waypoint"
        t = sim.time_s
        while sim.time_s < t + 6.0:  # settle
            time.sleep(0.05)
        tr = sim.truth()
        assert tr.in_air and np.linalg.norm(tr.position_ned[:2] - [25.0, 0.0]) < 0.6, tr.position_ned  # on the point

        assert (
            cli("mission", "upload", str(tmp_path / "back.plan"), "--connect", url, "--timeout", "20").returncode == 0
        )
        start = cli("mission", "start", "--connect", url, "--timeout", "60", timeout=300)
        assert start.returncode == 0, start.stderr
        lines = start.stdout.splitlines()
        assert "mode RETURN_TO_LAUNCH" in lines and "autopilot: Landing detected" in lines, start.stdout
        assert lines[-1] == "landed and disarmed"
        tr = sim.truth()
        assert not tr.in_air and not tr.armed and np.linalg.norm(tr.position_ned[:2]) < 2.0


def test_mission_start_relays_the_autopilots_refusal(cli, tmp_path):
    from sim import SimConfig, Simulator

    port = free_udp_port()
    url = f"udpin://127.0.0.1:{port}"
    save_route(_out_and_back(), tmp_path / "m.plan")
    cfg = SimConfig(home=HOME.geo(), speed=SPEED, api_port=port, gcs_port=None, faults=("motor-failure:3@0",))
    with Simulator(cfg) as sim:
        assert cli("mission", "upload", str(tmp_path / "m.plan"), "--connect", url, "--timeout", "20").returncode == 0
        start = cli("mission", "start", "--connect", url, "--timeout", "60", timeout=120)
        assert start.returncode == 2
        assert start.stderr.strip() == (
            f'uavdepth mission: error: {url}: arm failed: COMMAND_DENIED — the autopilot says: "Arming denied: motor failure"'
        )
        assert not sim.truth().armed


def test_resume_after_a_pause_during_the_final_rtl_goes_on_home_not_to_item_0():
    from mission.autopilot import Autopilot
    from sim import SimConfig, Simulator

    port = free_udp_port()
    cfg = SimConfig(home=HOME.geo(), speed=SPEED, api_port=port, gcs_port=None, gusts=False)
    route = route_from_spec(
        MissionSpec(
            home=HOME, route=(TakeoffItem(alt=10.0), WaypointItem(north=60.0, east=0.0, alt=10.0)), finish="rtl"
        )
    )
    with Simulator(cfg) as sim:

        async def run():
            ap = await Autopilot.connect(f"udpin://127.0.0.1:{port}", timeout_s=20)
            try:
                tel = ap.telemetry
                await ap.wait_healthy(60)
                await ap.upload(route)
                await ap.arm()
                await ap.start()
                await _first(tel.flight_mode(), lambda m: m.mode == "RETURN_TO_LAUNCH", 120)
                while sim.truth().position_ned[0] > 40.0:  # on the way home
                    await asyncio.sleep(0.05)
                await ap.pause()
                await _first(tel.flight_mode(), lambda m: m.mode == "HOLD")
                await sim_sleep(sim, 3.0)
                paused_north = sim.truth().position_ned[0]
                await ap.resume()
                await _first(tel.flight_mode(), lambda m: m.mode == "RETURN_TO_LAUNCH", 20)
                furthest = paused_north
                while sim.truth().in_air or sim.time_s < 5:
                    furthest = max(furthest, sim.truth().position_ned[0])
                    await asyncio.sleep(0.05)
                return paused_north, furthest
            finally:
                await ap.close()

        paused_north, furthest = asyncio.run(asyncio.wait_for(run(), 400))
        tr = sim.truth()
    assert furthest < paused_north + 3.0  # never back out to the mission's waypoint at 60 m north
    assert not tr.in_air and np.linalg.norm(tr.position_ned[:2]) < 2.0  # landed at home
