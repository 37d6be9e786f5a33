"""Flying against the simulated vehicle: a planned survey and an orbit fly to completion through MAVSDK,
and the true track stays within 3 m of the planned path in calm air.

The simulator (``sim.Simulator``) speaks MAVLink on UDP loopback like
PX4 SITL; we connect with ``udpin://127.0.0.1:PORT`` exactly as a user would.
Truth is sampled from a thread, as any observer outside the sim would.
"""

from __future__ import annotations

import asyncio
import threading

import numpy as np
import pytest

from mission import route_from_spec
from mission.spec import Home, MissionSpec, OrbitItem, SurveyItem, TakeoffItem
from tests.helpers import free_udp_port, wait_for

pytestmark = pytest.mark.slow

HOME = Home(47.397742, 8.545594, 488.0)
SPEED = 8.0  # sim seconds per wall second (the sim runs slower, never faster, when the host is busy)
CROSS_TRACK_LIMIT_M = 3.0


class Flight:
    """One simulated flight of a route: truth samples tagged with the mission item in progress."""

    def __init__(self, route, wall_timeout_s: float = 400.0):  # generous: a loaded CI host slows the sim down
        self.route = route
        self.wall_timeout_s = wall_timeout_s
        self.samples: list[tuple[int, object]] = []
        self.progress = []
        self.poses = []
        self.current = -1

    def fly(self):
        from sim import SimConfig, Simulator

        port = free_udp_port()
        cfg = SimConfig(
            home=HOME.geo(),
            speed=SPEED,
            api_port=port,
            gcs_port=None,
            wind=None,
            gusts=False,
            seed=3,
        )
        with Simulator(cfg) as sim:
            self.sim = sim
            stop = threading.Event()

            def sample():
                while not stop.wait(0.01):
                    self.samples.append((self.current, sim.truth()))

            t = threading.Thread(target=sample, daemon=True)
            t.start()
            try:
                asyncio.run(asyncio.wait_for(self._mission(port), self.wall_timeout_s))
                # The autopilot's landed detector reports landed a moment before truth settles on its feet.
                wait_for(lambda: not sim.truth().in_air, 30, "the vehicle to stand on the ground (truth)")
            except (asyncio.TimeoutError, TimeoutError):
                last = self.progress[-1] if self.progress else None
                pytest.fail(
                    f"flight not finished after {self.wall_timeout_s:g} s wall ({sim.time_s:.0f} s sim); "
                    f"last progress {last}, truth {sim.truth().mode} in_air={sim.truth().in_air}"
                )
            finally:
                stop.set()
                t.join(2)
            # The sampler may have last run just before the vehicle settled (a loaded host starves it): the
            # flight's final state is the one wait_for saw, so sample it once more.
            self.samples.append((self.current, sim.truth()))
        return self

    async def _mission(self, port: int):
        from mission.autopilot import Autopilot

        ap = await Autopilot.connect(f"udpin://127.0.0.1:{port}", timeout_s=20)
        try:
            await ap.wait_healthy(60)
            await ap.upload(self.route)
            self.downloaded = await asyncio.to_thread(ap._mission.download_mission)  # the raw items, as MAVSDK has them
            poses = asyncio.create_task(self._poses(ap))
            await ap.arm()
            await ap.start()
            async for p in ap.progress():
                self.current = p.current
                self.progress.append(p)
            await ap.wait_landed(120)
            poses.cancel()
        finally:
            await ap.close()

    async def _poses(self, ap):
        async for pose in ap.telemetry.odometry():
            self.poses.append(pose)

    def cross_track(self) -> np.ndarray:
        """Distances to the planned path of every true position from the first leg after take-off to landing."""
        pts = np.array([s.position_ned for cur, s in self.samples if cur >= 1 and s.in_air])
        return self.route.distance_to_path(pts, start=1)


def _report(name, flight, d):
    print(
        f"\n{name}: {len(d)} truth samples, cross-track max {d.max():.2f} m, p95 {np.percentile(d, 95):.2f} m, mean {d.mean():.2f} m"
    )


def test_survey_flies_to_completion_within_3_m_of_the_plan():
    spec = MissionSpec(
        home=HOME,
        route=(
            TakeoffItem(alt=20.0),
            SurveyItem(
                polygon_ne=((20.0, 10.0), (20.0, 70.0), (60.0, 70.0), (60.0, 10.0)), alt=20.0, turnaround=5.0, speed=6.0
            ),
        ),
        finish="land_home",
    )
    route = route_from_spec(spec)
    flight = Flight(route).fly()
    # Everything uploaded came back from the vehicle as it was sent.
    from mission.autopilot import raw_mission_items

    sent = raw_mission_items(route)
    assert [(m.command, m.x, m.y) for m in flight.downloaded] == [(m.command, m.x, m.y) for m in sent]
    last = flight.progress[-1]
    assert last.finished and last.total == len(sent)
    assert [p.current for p in flight.progress] == sorted(p.current for p in flight.progress)
    d = flight.cross_track()
    _report("survey", flight, d)
    assert len(d) > 100
    assert d.max() <= CROSS_TRACK_LIMIT_M
    end = flight.samples[-1][1]
    assert np.hypot(*end.position_ned[:2]) < 2.0 and not end.in_air  # landed back at home


def test_orbit_flies_to_completion_within_3_m_and_telemetry_matches_truth():
    spec = MissionSpec(
        home=HOME,
        route=(TakeoffItem(alt=15.0), OrbitItem(north=40.0, east=0.0, radius=20.0, alt=15.0, laps=1.0, speed=5.0)),
        finish="land_home",
    )
    route = route_from_spec(spec)
    flight = Flight(route).fly()
    assert flight.progress[-1].finished
    d = flight.cross_track()
    _report("orbit", flight, d)
    assert d.max() <= CROSS_TRACK_LIMIT_M
    # The true track went round the centre: bearings cover a full lap.
    pts = np.array([s.position_ned for cur, s in flight.samples if cur >= 2 and s.in_air])
    r = np.hypot(pts[:, 0] - 40.0, pts[:, 1])
    ring = pts[np.abs(r - 20.0) < CROSS_TRACK_LIMIT_M]
    bearings = np.degrees(np.arctan2(ring[:, 1], ring[:, 0] - 40.0)) % 360
    assert np.histogram(bearings, bins=12, range=(0, 360))[0].min() > 0
    # Odometry telemetry: stamped on the vehicle (sim) clock, local NED at home, close to the truth.
    poses = [p for p in flight.poses if p.t_vehicle_ns is not None]
    assert len(poses) > 50
    t_truth = np.array([s.t_ns for _, s in flight.samples])
    p_truth = np.array([s.position_ned for _, s in flight.samples])
    v_truth = np.array([s.velocity_ned for _, s in flight.samples])
    errs, v_errs = [], []
    for p in poses[:: max(1, len(poses) // 200)]:
        if t_truth[0] <= p.t_vehicle_ns <= t_truth[-1]:
            ref = np.array([np.interp(p.t_vehicle_ns, t_truth, p_truth[:, k]) for k in range(3)])
            errs.append(np.linalg.norm(np.array(p.position_ned) - ref))
            v_ref = np.array([np.interp(p.t_vehicle_ns, t_truth, v_truth[:, k]) for k in range(3)])
            v_errs.append(np.linalg.norm(np.array(p.velocity_ned) - v_ref))
    assert errs and np.median(errs) < 1.5, np.median(errs)
    assert np.median(v_errs) < 0.3, np.median(v_errs)  # velocity rotated from body axes into NED
    assert all(p.t_host_ns > 0 for p in poses)
