"""One flight's shared state and its workers: the camera thread and the telemetry / mission tasks of ``fly``.

Threads and tasks of one flight::

    camera thread   cam.read() -> pose at capture time -> record image/calibration/pose/truth -> worker.submit
    perception      PerceptionWorker: newest frame only; results -> /depth/<model>, /depth/<model>/stats
    record writer   RecordWriter's own thread (bounded queue, never blocks the others)
    asyncio loop    MAVSDK telemetry -> PoseBuffer, /tf, /gps, /telemetry, /mission/events; mission progress;
                    link watchdog

Clock: in simulation the flight clock is the sim clock — camera frames are
stamped with it and odometry carries it (``t_vehicle_ns``); samples that have
only a host arrival time are moved onto it with the running host→sim offset.
On real flights it is the host's monotonic clock (camera frames and telemetry
are both stamped on arrival).

Poses are in the record's world frame, local NED at the mission's home
(:mod:`flights.common.frames`): :meth:`Flight.use_home_frame` asks the
autopilot where its estimator's origin is before any pose is recorded.
"""

from __future__ import annotations

import asyncio
import sys
import threading
import time
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from flights.common.clock import monotonic_ns
from flights.common.frames import R_NED_ENU, rotmat_to_quat
from flights.depth_stats import DepthStats, depth_scale
from flights.poses import PoseBuffer
from flights.record import FRAME_BODY, FRAME_CAMERA, FRAME_MAP, FRAME_WORLD, TOPIC_TRUTH_POSE, RecordWriter

if TYPE_CHECKING:
    from flights.fly import FlightOptions


class FlightEnd(Enum):
    """How a flight ended: what its exit code and the demo go by (the record keeps the reason's words too)."""

    COMPLETE = "complete"  # the mission is done and the vehicle is down
    INTERRUPTED = "interrupted"  # Ctrl-C
    TERMINATED = "terminated"  # SIGTERM
    TIMEOUT = "timeout"  # --timeout
    LINK_LOST = "link lost"
    FAILED = "failed"  # anything else that stopped it: the record, the autopilot, the camera

    @property
    def exit_code(self) -> int:
        """``uavdepth fly``'s exit code: a timeout is the user's choice, not a failure."""
        return {FlightEnd.INTERRUPTED: 130, FlightEnd.TERMINATED: 143, FlightEnd.LINK_LOST: 1,
                FlightEnd.FAILED: 1}.get(self, 0)  # fmt: skip


LINK_LOST_S = 5.0
STATUS_EVERY_S = 5.0  # the status line's period when stdout is not a terminal
ROUTE_EVERY_S = 5.0  # the planned route is logged again this often: a live viewer who joins late still sees it
ORIGIN_TIMEOUT_S = 30.0  # most the flight waits to learn where the estimator's origin is (a GPS fix)
FAILSAFE_MODES = {"RETURN_TO_LAUNCH", "LAND"}
# map (ENU) -> world (NED): the rotation taking NED vectors to ENU (its own inverse), as (w, x, y, z)
Q_ENU_NED = tuple(float(v) for v in rotmat_to_quat(R_NED_ENU))


def route_drawing(route) -> tuple[np.ndarray, list[str]]:
    """The route's path corners (NED at home) and a label for each: "home", or the item's index and kind."""
    path = route.path()
    labels = ["home" if v.index < 0 else f"{v.index} {route.items[v.index].TYPE}" for v in path]
    return np.array([v.ned for v in path], dtype=float).reshape(-1, 3), labels


class Flight:
    """One flight's shared state: record, pose buffer, perception worker, counters."""

    def __init__(self, opts: FlightOptions, estimators: dict, rec: RecordWriter, is_sim: bool, lockstep: bool = False):
        from flights.perception_worker import PerceptionWorker

        self.opts, self.spec, self.rec, self.is_sim = opts, opts.spec, rec, is_sim
        self.record_failed = False
        self.poses = PoseBuffer()
        self.stop = threading.Event()
        self.end_reason: str | None = None
        self.end_kind: FlightEnd | None = None
        self.frames = 0
        self.first_frame_clock: tuple[int, float] | None = None  # (capture ns, wall s)
        self.last_frame_clock: tuple[int, float] | None = None
        self.pose_status: dict[str, int] = {}
        self.pose_errors: list[float] = []
        self.host_to_flight_ns = 0  # sim: t_sim - t_host, from odometry
        self.clock_known = not is_sim  # in sim, known from the first odometry sample
        self._early_events: list[tuple[int, str, str, dict]] = []
        self._event_lock = threading.Lock()
        self.last_odometry_wall = time.monotonic()
        self.mode: str | None = None
        self.commanded_mode = True
        self.state: dict = {}
        self.route_drawing: tuple[np.ndarray, list[str]] | None = None  # (path corners NED, labels) once uploaded
        self.mount = self.spec.camera.mount.mount()
        self.worker = PerceptionWorker(estimators, self._on_result, block=lockstep) if estimators else None

    def clock_rate(self) -> float | None:
        """Flight-clock seconds per wall second from the first frame to the latest: in sim, the speed it ran at."""
        if self.first_frame_clock is None or self.last_frame_clock[1] <= self.first_frame_clock[1]:
            return None
        (t0, w0), (t1, w1) = self.first_frame_clock, self.last_frame_clock
        return (t1 - t0) / 1e9 / (w1 - w0)

    def end(self, kind: FlightEnd, reason: str) -> None:
        """End the flight (the first call wins): ``kind`` for what follows, ``reason`` in words for the record."""
        if self.end_reason is None:
            self.end_kind, self.end_reason = kind, reason
            self.event("end", f"flight ended: {reason}")
        self.stop.set()

    def event(self, kind: str, text: str, t_host_ns: int | None = None, **extra) -> None:
        """A /mission/events entry at host time ``t_host_ns`` (now), moved onto the flight clock.

        In sim, events before the first odometry sample (which gives the host→sim
        offset) wait in a list and are written once the offset is known.
        """
        t_host = monotonic_ns() if t_host_ns is None else int(t_host_ns)
        with self._event_lock:
            if not self.clock_known:
                self._early_events.append((t_host, kind, text, extra))
                return
        self.rec.log_event(t_host + self.host_to_flight_ns, kind, text, **extra)

    def _clock_now_known(self) -> None:
        with self._event_lock:
            self.clock_known = True
            early, self._early_events = self._early_events, []
        for t_host, kind, text, extra in early:
            self.rec.log_event(t_host + self.host_to_flight_ns, kind, text, **extra)

    def flight_now(self) -> int:
        return monotonic_ns() + self.host_to_flight_ns

    # -- camera thread ---------------------------------------------------------

    def camera_loop(self, cam) -> None:
        from flights.camera import EndOfStream

        every = self.spec.record.every_n
        seen = 0
        last_static_tf = -(10**18)
        first = True
        try:
            while not self.stop.is_set():
                try:
                    frame = cam.read(timeout_s=0.5)
                except EndOfStream as exc:
                    self.event("camera", f"camera stream ended ({exc})")
                    return
                if frame is None:
                    continue
                seen += 1
                if (seen - 1) % every:
                    continue
                t = int(frame.t_capture_ns)
                if first:
                    self._camera_metadata(frame, cam)
                    first = False
                newest = self.poses.newest_ns
                if newest is not None and t - newest < 1_000_000_000:
                    pose = self.poses.wait_at(t, timeout_s=0.5)  # telemetry flows: the bracketing sample is ms away
                else:  # no telemetry (yet, or the link is gone): never hold frames up waiting for it
                    pose = self.poses.at(t, max_extrapolate_ns=0)
                # With a depth worker, the frame's image and truth are encoded here, before it gets the frame,
                # not on the writer's thread beside its inference: on two cores the encode (~1 ms JPEG, ~3.5 ms
                # truth at 640x192) slowed the inference it overlapped by a third (bench/record.py's flight).
                encode_here = self.worker is not None
                self.rec.log_image(t, frame.image, encode_here)
                self.rec.log_calibration(t, frame.intrinsics)
                if pose is not None:
                    self.rec.log_pose(t, pose.position_ned, pose.q_ned_body)
                    self.pose_status[pose.status] = self.pose_status.get(pose.status, 0) + 1
                    frame.meta["pose"] = pose  # for the depth scale on the worker
                else:
                    self.pose_status["none"] = self.pose_status.get("none", 0) + 1
                if t - last_static_tf >= 1_000_000_000:  # the static frames again each second, for players that seek
                    self.rec.log_tf(t, FRAME_BODY, FRAME_CAMERA, self.mount.position, self.mount.quat_body_optical())
                    self.rec.log_tf(t, FRAME_MAP, FRAME_WORLD, (0.0, 0.0, 0.0), Q_ENU_NED)
                    last_static_tf = t
                if frame.truth_depth is not None:
                    self.rec.log_truth_depth(t, frame.truth_depth, encode_here)
                if frame.truth_pose is not None:
                    p_true, q_true = frame.truth_pose
                    self.rec.log_pose(t, p_true, q_true, topic=TOPIC_TRUTH_POSE)
                    if pose is not None:
                        self.pose_errors.append(float(np.linalg.norm(np.asarray(pose.position_ned) - p_true)))
                self.frames += 1
                self.last_frame_clock = (t, time.monotonic())
                self.first_frame_clock = self.first_frame_clock or self.last_frame_clock
                if self.worker is not None:
                    self.worker.submit(frame)
        except Exception as exc:  # the flight goes on being recorded; say why frames stopped
            self.event("camera", f"camera failed: {type(exc).__name__}: {exc}")

    def _camera_metadata(self, frame, cam) -> None:
        if getattr(cam, "mount", None) is not None:
            self.mount = cam.mount  # the sim stream says where its camera sits
        i, m = frame.intrinsics, self.mount
        self.rec.write_metadata("camera", {
            "source": getattr(cam, "source", "?"),
            "intrinsics": i.to_dict(),
            "mount": m.to_dict(),
        })  # fmt: skip
        self.rec.log_tf(int(frame.t_capture_ns), FRAME_BODY, FRAME_CAMERA, m.position, m.quat_body_optical())

    def _on_result(self, inf) -> None:
        t = int(inf.frame.t_capture_ns)
        c = inf.counts
        pose = inf.frame.meta.get("pose")
        pose = None if pose is None else (pose.position_ned, pose.q_ned_body)
        for name, res in inf.results.items():
            self.rec.log_depth(name, t, res.native_m)
            DepthStats(
                latency_ms=res.latency_ms, relative=bool(res.relative), age_ms=inf.age_ms,
                frames_in=c.frames_in, frames_inferred=c.frames_inferred, frames_dropped=c.frames_dropped,
                scale=depth_scale(res.native_m, res.relative, inf.frame.intrinsics, pose, self.mount),
            ).write(self.rec, name, t)  # fmt: skip

    # -- telemetry tasks ---------------------------------------------------------

    def _t(self, sample) -> int:
        tv = getattr(sample, "t_vehicle_ns", None)
        if self.is_sim and tv is not None:
            return int(tv)
        return int(sample.t_host_ns) + self.host_to_flight_ns

    async def use_home_frame(self, ap) -> None:
        """Poses from here on in the record's world frame: local NED at the mission's home (DESIGN.md)."""
        home = self.spec.mission.home
        origin = await ap.use_home_frame(home, ORIGIN_TIMEOUT_S)
        if origin is None:
            self.event("link", f"the autopilot did not say where its estimator origin is within {ORIGIN_TIMEOUT_S:g} s; "
                       "poses are in its local frame, not at home")  # fmt: skip
        self.rec.write_metadata("world_frame", {
            "frame": "local NED at home", "home": [home.lat, home.lon, home.alt],
            "estimator_origin_ned_m": None if origin is None else [float(v) for v in origin],
        })  # fmt: skip

    async def follow_odometry(self, ap) -> None:
        async for s in ap.telemetry.odometry():
            if self.is_sim and s.t_vehicle_ns is not None:
                self.host_to_flight_ns = int(s.t_vehicle_ns) - int(s.t_host_ns)
                if not self.clock_known:
                    self._clock_now_known()
            t = self._t(s)
            self.last_odometry_wall = time.monotonic()
            self.poses.add(t, s.position_ned, s.q_ned_body)
            self.rec.log_tf(t, FRAME_WORLD, FRAME_BODY, s.position_ned, s.q_ned_body)
            v = s.velocity_ned
            self.state.update(velocity_ned_m_s=list(v), ground_speed_m_s=float(np.hypot(v[0], v[1])),
                              climb_rate_m_s=float(-v[2]), height_m=float(-s.position_ned[2]))  # fmt: skip

    async def follow_position(self, ap) -> None:
        async for s in ap.telemetry.position():
            if self.clock_known:
                self.rec.log_gps(self._t(s), s.lat, s.lon, s.alt_amsl)

    async def follow_battery(self, ap) -> None:
        async for s in ap.telemetry.battery():
            self.state.update(battery_voltage_v=s.voltage_v, battery_remaining=s.remaining)

    async def follow_flags(self, ap) -> None:
        async def armed():
            async for s in ap.telemetry.armed():
                if self.state.get("armed") != s.value:
                    word = "armed" if s.value else "disarmed"
                    self.event(word, word, s.t_host_ns)
                self.state["armed"] = s.value

        async def in_air():
            async for s in ap.telemetry.in_air():
                if self.state.get("in_air") != s.value:
                    self.event("in_air" if s.value else "landed", "in air" if s.value else "landed", s.t_host_ns)
                self.state["in_air"] = s.value

        async def mode():
            async for s in ap.telemetry.flight_mode():
                if s.mode != self.mode:
                    failsafe = s.mode in FAILSAFE_MODES and not self.commanded_mode
                    kind = "failsafe" if failsafe else "mode"
                    self.event(kind, f"{'failsafe: ' if failsafe else ''}mode {s.mode}", s.t_host_ns)
                    self.mode = s.mode
                self.state["flight_mode"] = s.mode

        await asyncio.gather(armed(), in_air(), mode())

    async def telemetry_ticker(self) -> None:
        """/telemetry twice a second; the planned route (/mission/route) once uploaded, then every ROUTE_EVERY_S."""
        route_due = 0.0
        while not self.stop.is_set():
            if self.clock_known:
                self.rec.log_telemetry(self.flight_now(), dict(self.state))
                if self.route_drawing is not None and time.monotonic() >= route_due:
                    self.rec.log_route(self.flight_now(), *self.route_drawing)
                    route_due = time.monotonic() + ROUTE_EVERY_S
            await asyncio.sleep(0.5)

    async def status_line(self, out=None) -> None:
        """A live status line: mode, height, frames, depth FPS, drops, elapsed time.

        On a terminal it is rewritten in place each second; otherwise (a log, a service's journal) it is
        printed as a ``status:`` line every :data:`STATUS_EVERY_S`.
        """
        out = out or sys.stdout
        tty = out.isatty()
        period = 1.0 if tty else STATUS_EVERY_S
        t0 = last_t = time.monotonic()
        last_inferred = 0
        try:
            while not self.stop.is_set():
                await asyncio.sleep(period)
                now = time.monotonic()
                c = self.worker.counts if self.worker is not None else None
                inferred = c.frames_inferred if c else 0
                fps = (inferred - last_inferred) / max(now - last_t, 1e-9)
                last_t, last_inferred = now, inferred
                height = self.state.get("height_m")
                elapsed = int(now - t0)
                line = (f"{self.mode or 'no link'} | height {'–' if height is None else f'{height:5.1f} m'} | "
                        f"frames {self.frames} | depth {fps:4.1f} FPS | dropped {c.frames_dropped if c else 0} | "
                        f"{elapsed // 60:d}:{elapsed % 60:02d}")  # fmt: skip
                if tty:
                    out.write("\r" + line.ljust(90))
                    out.flush()
                else:
                    print(f"status: {line}", file=out, flush=True)
        finally:
            if tty:
                out.write("\n")
                out.flush()

    async def watchdog(self) -> None:
        while not self.stop.is_set():
            if self.rec.failed:  # a full disk: flying on without a record is flying blind for the user
                self.record_failed = True
                self.end(FlightEnd.FAILED, f"failed: the record cannot be written ({self.rec.failure_reason()})")
                return
            if time.monotonic() - self.last_odometry_wall > LINK_LOST_S:
                self.end(FlightEnd.LINK_LOST, f"link lost (no odometry for {LINK_LOST_S:g} s)")
                return
            await asyncio.sleep(0.25)

    async def fly_mission(self, ap, route) -> None:
        """Upload, arm, start; the flight ends when the mission is done and the vehicle is down.

        "Down" is also enough on its own: a vehicle that landed and disarmed after flying has ended
        its flight whatever the mission progress says (an RTL failsafe, a progress stream that
        never reports the last item).
        """
        from mission.spec import LandItem, RtlItem

        await ap.wait_healthy(60)
        await ap.upload(route)
        self.event("mission", f"uploaded {len(route.items)} route items")
        self.route_drawing = route_drawing(route)
        await ap.arm()
        await ap.start()
        self.event("mission", "mission started")
        self.commanded_mode = False  # from here on, an RTL/LAND the route did not ask for is a failsafe

        async def follow_progress():
            current = current_route_index = None
            async for p in ap.progress():
                if p.current != current and current is not None:
                    # the item left behind is the one reached: its own route index, not the next one's
                    self.event("item_reached", f"mission item {current} reached", seq=current,
                               route_index=current_route_index)  # fmt: skip
                current, current_route_index = p.current, p.route_index
                self.state.update(mission_item=p.current, mission_items=p.total)  # progress, for /telemetry
                item = route.items[p.route_index] if p.route_index is not None and p.route_index < len(route.items) else None  # fmt: skip
                # The route's own RTL/land item switches mode: that is not a failsafe.
                self.commanded_mode = isinstance(item, (RtlItem, LandItem))
            self.commanded_mode = True
            self.event("mission", "mission complete")
            await ap.wait_landed(600)
            return "mission complete, landed"

        async def follow_landing():
            flew = False
            while True:
                if self.state.get("in_air"):
                    flew = True
                elif flew and self.state.get("in_air") is False and self.state.get("armed") is False:
                    return "landed and disarmed"
                await asyncio.sleep(0.2)

        tasks = [asyncio.create_task(follow_progress()), asyncio.create_task(follow_landing())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            self.end(FlightEnd.COMPLETE, next(iter(done)).result())
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
