"""``uavdepth fly``: run a mission through the autopilot with depth on every frame, recording everything.

Threads and tasks of one flight::

    camera thread   cam.read() -> pose at capture time -> record image/calibration/pose/truth -> worker.submit
    perception      PerceptionWorker: newest frame only; results -> /depth/<model>, /depth/<model>/stats
    record writer   RecordWriter's own thread (bounded queue, never blocks the others)
    asyncio loop    MAVSDK telemetry -> PoseBuffer, /tf, /gps, /telemetry, /mission/events; mission progress;
                    link watchdog; Ctrl-C

Clock: in simulation the flight clock is the sim clock — camera frames are
stamped with it and odometry carries it (``t_vehicle_ns``); samples that have
only a host arrival time are moved onto it with the running host→sim offset.
On real flights it is the host's monotonic clock (camera frames and telemetry
are both stamped on arrival).

How a flight ends (always with the record closed and the sim child stopped):
mission complete and landed; Ctrl-C (a second Ctrl-C aborts the wait); the
link lost (no odometry for ``LINK_LOST_S``); ``--timeout``; a failure while
flying.  A failsafe (the autopilot switching to RTL/LAND on its own) is
recorded as an event and the flight is followed until it lands.  On a real
vehicle an interrupted flight commands RTL before letting go.
"""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flights.common.clock import monotonic_ns
from flights.common.errors import UserError
from flights.common.frames import R_NED_ENU, rotmat_to_quat
from flights.common.net import free_port
from flights.common.paths import writable_dir
from flights.live import LiveOptions
from flights.poses import PoseBuffer
from flights.provenance import estimator_metadata, software_versions, utc_now
from flights.record import FRAME_BODY, FRAME_CAMERA, FRAME_MAP, FRAME_WORLD, TOPIC_TRUTH_POSE, RecordWriter

LINK_LOST_S = 5.0
CLEANUP_TIMEOUT_S = 10.0  # most the flight waits for MAVSDK to wind down at the end
FAILSAFE_MODES = {"RETURN_TO_LAUNCH", "LAND"}
# map (ENU) -> world (NED): the rotation taking NED vectors to ENU (its own inverse), as (w, x, y, z)
Q_ENU_NED = tuple(float(v) for v in rotmat_to_quat(R_NED_ENU))


@dataclass
class FlightOptions:
    spec: object  # flights.spec.FlightSpec
    out_dir: Path
    sim: bool = False
    connect: str | None = None
    camera: str | None = None
    models: list[str] | None = None  # None: the spec's
    live: LiveOptions | None = None  # None: no live view
    speed: float | None = None
    seed: int | None = None
    lockstep: bool = False
    timeout_s: float | None = None
    record_name: str = "record.mcap"
    force: bool = False  # replace an existing record at out_dir/record_name (that file only)


@dataclass
class FlightSummary:
    record: Path
    end_reason: str = "unknown"
    frames: int = 0
    frames_inferred: int = 0
    frames_dropped: int = 0
    record_dropped: int = 0
    poses: dict = field(default_factory=dict)  # pose status -> count
    pose_error_p95_m: float | None = None  # sim: stored pose vs truth
    errors: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------
# The simulator as a child process
# ---------------------------------------------------------------------------


def _die_with_parent() -> None:
    """In the sim child: die with ``uavdepth fly`` (even when fly is SIGKILLed), so no sim is left behind.

    SIGKILL, not SIGTERM: a sim whose flight is gone has nothing to save, and a graceful shutdown
    on a loaded machine can take long enough to look like a leak.
    """
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: fly's own cleanup still stops the child on every normal exit


class SimProcess:
    """``uavdepth sim --camera`` in a child process on free loopback ports; stopped on exit."""

    def __init__(self, spec, speed=None, seed=None, lockstep=False, ready_timeout_s: float = 120.0):
        self.api_port, self.gcs_port = free_port(), free_port()
        self.camera_port = free_port(socket.SOCK_STREAM)
        sim = spec.vehicle.sim
        cam = spec.camera
        args = [
            sys.executable, "-m", "flights", "sim",
            "--speed", str(speed if speed is not None else (sim.speed if sim else 1.0)),
            "--seed", str(seed if seed is not None else (sim.seed if sim else 0)),
            "--api-port", str(self.api_port), "--gcs-port", str(self.gcs_port),
            "--home", f"{spec.mission.home.lat},{spec.mission.home.lon},{spec.mission.home.alt}",
            "--camera", "--camera-port", str(self.camera_port),
            "--world", str(sim.world_seed if sim else 7),
            "--camera-size", f"{cam.width}x{cam.height}", "--camera-hfov", str(cam.hfov_deg),
            "--camera-rate", str(cam.rate_hz), "--camera-pitch", str(cam.mount.pitch_deg),
        ]  # fmt: skip
        if lockstep or (sim and sim.lockstep):
            args.append("--lockstep")
        if sim and sim.wind:
            args += ["--wind", sim.wind]
        if sim and not sim.gusts:
            args.append("--no-gusts")
        for fault in sim.faults if sim else ():
            args += ["--fault", fault]
        if sim and sim.flavour != "px4":
            args += ["--flavour", sim.flavour]
        self.args = args
        self._stderr_path = Path(os.environ.get("TMPDIR", "/tmp")) / f"uavdepth-sim-{os.getpid()}-{self.api_port}.log"
        self._stderr = open(self._stderr_path, "w+")
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=self._stderr, text=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"}, preexec_fn=_die_with_parent)  # fmt: skip
        self.ready_line = self._wait_ready(ready_timeout_s)

    @property
    def mavlink_url(self) -> str:
        return f"udpin://127.0.0.1:{self.api_port}"

    @property
    def camera_url(self) -> str:
        return f"tcp://127.0.0.1:{self.camera_port}"

    def _wait_ready(self, timeout_s: float) -> str:
        lines: list[str] = []
        done = threading.Event()

        def reader():
            for line in self.proc.stdout:
                lines.append(line.rstrip())
                if "ready" in line.lower():
                    done.set()
                    break
            done.set()

        threading.Thread(target=reader, daemon=True).start()
        if not done.wait(timeout_s) or self.proc.poll() is not None or not lines or "ready" not in lines[-1].lower():
            self.stop()
            tail = self.stderr_tail()
            raise UserError(f"the simulator did not start ({' '.join(self.args[2:6])} …): {tail or 'no output'}")
        # Keep draining stdout so the child never blocks on a full pipe.
        threading.Thread(target=lambda: [None for _ in self.proc.stdout], daemon=True).start()
        return lines[-1]

    def stderr_tail(self, n: int = 3) -> str:
        try:
            self._stderr.flush()
            text = self._stderr_path.read_text()
        except OSError:
            return ""
        return " | ".join(text.strip().splitlines()[-n:])

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)  # in case it was stopped (a frozen sim is a lost link)
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(5)
        self._stderr.close()
        self._stderr_path.unlink(missing_ok=True)


# ---------------------------------------------------------------------------
# The flight
# ---------------------------------------------------------------------------


class Flight:
    """One flight's shared state: record, pose buffer, perception worker, counters."""

    def __init__(self, opts: FlightOptions, estimators: dict, rec: RecordWriter, is_sim: bool):
        from flights.perception_worker import PerceptionWorker

        self.opts, self.spec, self.rec, self.is_sim = opts, opts.spec, rec, is_sim
        self.record_failed = False
        self.poses = PoseBuffer()
        self.stop = threading.Event()
        self.end_reason: str | None = None
        self.frames = 0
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
        self.mount = self.spec.camera.mount.mount()
        self.worker = PerceptionWorker(estimators, self._on_result) if estimators else None

    def end(self, reason: str) -> None:
        if self.end_reason is None:
            self.end_reason = reason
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
                self.rec.log_image(t, frame.image)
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
                    self.rec.log_truth_depth(t, frame.truth_depth)
                if frame.truth_pose is not None:
                    p_true, q_true = frame.truth_pose
                    self.rec.log_pose(t, p_true, q_true, topic=TOPIC_TRUTH_POSE)
                    if pose is not None:
                        self.pose_errors.append(float(np.linalg.norm(np.asarray(pose.position_ned) - p_true)))
                self.frames += 1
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
        for name, res in inf.results.items():
            self.rec.log_depth(name, t, res.depth_m)
            self.rec.log_depth_stats(name, t, {
                "latency_ms": res.latency_ms, "relative": bool(res.relative), "age_ms": inf.age_ms,
                "frames_in": c.frames_in, "frames_inferred": c.frames_inferred, "frames_dropped": c.frames_dropped,
                "scale": self._scale(res, inf.frame),
            })  # fmt: skip

    def _scale(self, res, frame) -> float | None:
        """Metric scale of a relative model's depth from a flat ground below (height above home), or 1 if metric.

        Recorded, not applied: /depth/<model> holds what the model said; multiply by ``scale`` for metres.
        """
        if not res.relative:
            return 1.0
        pose = frame.meta.get("pose")
        if pose is None or -pose.position_ned[2] < 2.0:
            return None
        from flights.common import frames as fr
        from perception.metrics import ground_plane_scale

        d = res.depth_m
        K = frame.intrinsics.scaled(d.shape[1], d.shape[0]).K
        R = fr.quat_to_rotmat(pose.q_ned_body) @ self.mount.rotation_body_optical()
        s = ground_plane_scale(d, K, R, float(-pose.position_ned[2]))
        return float(s) if np.isfinite(s) else None

    # -- telemetry tasks ---------------------------------------------------------

    def _t(self, sample) -> int:
        tv = getattr(sample, "t_vehicle_ns", None)
        if self.is_sim and tv is not None:
            return int(tv)
        return int(sample.t_host_ns) + self.host_to_flight_ns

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
        while not self.stop.is_set():
            if self.clock_known:
                self.rec.log_telemetry(self.flight_now(), dict(self.state))
            await asyncio.sleep(0.5)

    async def watchdog(self) -> None:
        while not self.stop.is_set():
            if self.rec.failed:  # a full disk: flying on without a record is flying blind for the user
                self.record_failed = True
                self.end(f"failed: the record cannot be written ({self.rec.failure_reason()})")
                return
            if time.monotonic() - self.last_odometry_wall > LINK_LOST_S:
                self.end(f"link lost (no odometry for {LINK_LOST_S:g} s)")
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
            self.end(next(iter(done)).result())
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)


async def _fly_async(flight: Flight, url: str, route, cam) -> None:
    from mission.autopilot import Autopilot

    loop = asyncio.get_running_loop()
    interrupted = asyncio.Event()

    def on_signal(reason: str):
        if interrupted.is_set():
            raise KeyboardInterrupt
        interrupted.set()
        flight.end(reason)

    # SIGTERM (systemd, docker, kill) ends the flight exactly like Ctrl-C: RTL for a real vehicle in the air,
    # the record closed with its index.  asyncio puts SIG_DFL back on removal, so the CLI's handler is kept.
    sigterm_before = signal.getsignal(signal.SIGTERM)
    for sig, reason in ((signal.SIGINT, "interrupted (Ctrl-C)"), (signal.SIGTERM, "terminated (SIGTERM)")):
        try:
            loop.add_signal_handler(sig, on_signal, reason)
        except (NotImplementedError, RuntimeError):
            pass
    cam_thread = threading.Thread(target=flight.camera_loop, args=(cam,), name="camera", daemon=True)
    cam_thread.start()
    try:
        ap = await Autopilot.connect(url, flight.spec.vehicle.connect_timeout)
    except BaseException as exc:
        flight.end(f"failed: {exc}")
        cam_thread.join(5)
        raise
    flight.event("link", f"connected to {url}")
    tasks = [
        asyncio.create_task(flight.follow_odometry(ap)),
        asyncio.create_task(flight.follow_position(ap)),
        asyncio.create_task(flight.follow_battery(ap)),
        asyncio.create_task(flight.follow_flags(ap)),
        asyncio.create_task(flight.telemetry_ticker()),
        asyncio.create_task(flight.watchdog()),
    ]
    mission = asyncio.create_task(flight.fly_mission(ap, route))
    stop_wait = asyncio.create_task(asyncio.to_thread(flight.stop.wait))
    deadline = flight.opts.timeout_s
    try:
        done, _ = await asyncio.wait({mission, stop_wait}, timeout=deadline, return_when=asyncio.FIRST_COMPLETED)
        if not done:
            flight.end(f"--timeout {deadline:g} s")
        elif mission in done and mission.exception() is not None:
            exc = mission.exception()
            flight.end(f"failed: {exc}")
            if not isinstance(exc, UserError):
                raise exc
    finally:
        flight.stop.set()
        if not mission.done():
            mission.cancel()
        if interrupted.is_set() and not flight.is_sim and flight.state.get("in_air"):
            try:  # a real vehicle is never left to itself: bring it home
                await asyncio.wait_for(ap.rtl(), 10)
                flight.event("mission", "RTL commanded after Ctrl-C")
            except Exception as exc:
                flight.event("mission", f"RTL after Ctrl-C failed: {exc}")
        if flight.record_failed and flight.state.get("in_air"):
            # The record is gone, the vehicle is not: tell it what the spec says (the autopilot flies it from here).
            action = flight.spec.record.on_failure
            try:
                await asyncio.wait_for(ap.rtl() if action == "rtl" else ap.pause(), 10)
                print(f"record failed: {action.upper()} commanded (record.on_failure)", file=sys.stderr, flush=True)
            except Exception as exc:
                print(f"record failed: commanding {action.upper()} failed too: {exc}", file=sys.stderr, flush=True)
        for t in tasks:
            t.cancel()
        # Bounded: with the vehicle gone mid-transfer (a lost link during upload or arming), MAVSDK can
        # sit in its own retries for a long while; the flight must still end and close its record.
        try:
            await asyncio.wait_for(asyncio.gather(*tasks, mission, return_exceptions=True), CLEANUP_TIMEOUT_S)
            await asyncio.wait_for(ap.close(), CLEANUP_TIMEOUT_S)
        except asyncio.TimeoutError:
            flight.event("link", f"MAVSDK did not let go within {CLEANUP_TIMEOUT_S:g} s; leaving it behind")
        stop_wait.cancel()
        cam_thread.join(5)
        try:
            loop.remove_signal_handler(signal.SIGINT)
            loop.remove_signal_handler(signal.SIGTERM)
            signal.signal(signal.SIGTERM, sigterm_before if sigterm_before is not None else signal.SIG_DFL)
        except (NotImplementedError, RuntimeError, ValueError):
            pass


def fly(opts: FlightOptions) -> FlightSummary:
    """Fly ``opts.spec``; the record is closed whatever happens."""
    from flights.camera import open_camera
    from flights.replay import load_estimators
    from mission import route_from_spec

    spec = opts.spec
    models = list(spec.perception.models) if opts.models is None else opts.models
    out_dir = writable_dir(opts.out_dir, "--out")  # before the sim starts, not at the first frame
    path = out_dir / opts.record_name
    if path.exists() and not opts.force:
        raise UserError(f"{path}: already exists ({_describe_existing(path)}); choose another --out, or --force "
                        f"to replace that record")  # fmt: skip
    route = route_from_spec(spec.mission)
    warn_if_disk_short(out_dir, spec, route, len(models), opts.timeout_s)
    p = spec.perception
    estimators = load_estimators(models, p.input_size, p.backend, p.threads, p.precision) if models else {}
    is_sim = opts.sim
    sim = None
    cam = None
    rec = None
    summary = FlightSummary(path)
    try:
        if is_sim:
            sim = SimProcess(spec, opts.speed, opts.seed, opts.lockstep)
            url = sim.mavlink_url
        else:
            url = opts.connect or spec.vehicle.connect
        source = opts.camera or spec.camera.source
        c = spec.camera
        cam = open_camera(source, c.camera_intrinsics(), sim_url=sim.camera_url if sim else None,
                          size=(c.width, c.height), fps=c.rate_hz, fourcc=c.fourcc)  # fmt: skip
        if opts.force:
            path.unlink(missing_ok=True)  # --force: the old record goes only once a new one is about to be written
        rec = RecordWriter(path, live=opts.live, image_encoding=spec.record.image_encoding,
                           jpeg_quality=spec.record.jpeg_quality, channels=spec.record.channels,
                           compression=spec.record.compression, depth_codec=spec.record.depth_codec)  # fmt: skip
        if opts.live:
            print(f"live: Foxglove → ws://{opts.live.host}:{rec.live_port}", flush=True)
        rec.write_metadata("uavdepth", {"kind": "fly", "created": utc_now(), "clock": "sim" if is_sim else "host",
                                        "world_frame": "local NED at home", "connect": url,
                                        "home": [spec.mission.home.lat, spec.mission.home.lon, spec.mission.home.alt]})  # fmt: skip
        rec.write_metadata("spec", {"source": spec.source, "yaml": spec.text})
        rec.write_metadata("software", software_versions())
        for name, est in estimators.items():
            rec.write_metadata(f"model/{name}", estimator_metadata(name, est))
        flight = Flight(opts, estimators, rec, is_sim)
        try:
            asyncio.run(_fly_async(flight, url, route, cam))
        finally:
            if not flight.clock_known:  # no odometry ever came: keep the events, on the host clock
                flight._clock_now_known()
            counts = flight.worker.close(drain=True) if flight.worker else None
            summary.end_reason = flight.end_reason or "ended"
            summary.frames = flight.frames
            if counts is not None:
                summary.frames_inferred, summary.frames_dropped = counts.frames_inferred, counts.frames_dropped
                summary.errors = dict(flight.worker.errors)
            summary.poses = dict(flight.pose_status)
            if flight.pose_errors:
                summary.pose_error_p95_m = float(np.percentile(flight.pose_errors, 95))
            rec.write_metadata("summary", {
                "end_reason": summary.end_reason, "frames": summary.frames,
                "frames_inferred": summary.frames_inferred, "frames_dropped": summary.frames_dropped,
                "record_queue_dropped": rec.dropped, "poses": summary.poses,
                "pose_error_p95_m": summary.pose_error_p95_m, "model_errors": summary.errors,
            })  # fmt: skip
    finally:
        try:
            if cam is not None:
                cam.close()
            if rec is not None:
                summary.record_dropped = rec.dropped
                rec.close()  # raises the one message of a record that could not be written
        finally:
            if sim is not None:
                sim.stop()  # whatever the record did: the sim never outlives the flight
    return summary


# A frame's share of a record (JPEG q90 + one model's log16 depth + the sim's truth + poses), measured on
# bench/record.py's rendered 640x192 frames: 137 KB, i.e. ~1.1 byte per camera pixel; a model adds ~0.6.
RECORD_BYTES_PER_PIXEL = 0.6
RECORD_BYTES_PER_PIXEL_PER_MODEL = 0.6


def expected_record_bytes(spec, route, n_models: int, timeout_s: float | None) -> tuple[int, float]:
    """(bytes, seconds): what a flight of ``route`` will write, from its estimated duration (or ``timeout_s``)."""
    duration = route.duration_s() + 60.0  # arming, take-off checks and landing beyond the route's estimate
    if timeout_s:
        duration = min(duration, timeout_s)
    frames = duration * spec.camera.rate_hz / spec.record.every_n
    per_frame = spec.camera.width * spec.camera.height * (RECORD_BYTES_PER_PIXEL
                                                          + RECORD_BYTES_PER_PIXEL_PER_MODEL * max(1, n_models))  # fmt: skip
    return int(frames * per_frame), duration


def warn_if_disk_short(out_dir: Path, spec, route, n_models: int, timeout_s: float | None) -> None:
    """A warning (not a refusal: the estimate is rough) when the disk may fill before the flight ends."""
    import shutil

    need, duration = expected_record_bytes(spec, route, n_models, timeout_s)
    free = shutil.disk_usage(out_dir).free
    if free < 1.5 * need:
        print(f"warning: {free / 2**20:.0f} MB free on the disk of {out_dir}; a {duration / 60:.0f}-minute flight "
              f"may write ~{need / 2**20:.0f} MB (if it fills up, the flight ends and the vehicle is told to "
              f"{spec.record.on_failure.upper()})", file=sys.stderr, flush=True)  # fmt: skip


def _describe_existing(path: Path) -> str:
    """What the record in the way holds, so the user can tell a failed stub from a flight worth keeping."""
    from flights.record import RecordReader

    try:
        r = RecordReader(path)
    except UserError:
        return "not a readable record"
    reason = r.meta_json("summary", "end_reason")
    return f"a flight with {r.frame_count} frames" + (f" that ended '{reason}'" if reason else ", unfinished")


def _live_options(args) -> LiveOptions | None:
    if not args.live:
        return None
    if not 1 <= args.live_max_clients <= 256:
        raise UserError(f"--live-max-clients {args.live_max_clients}: must be 1..256")
    return LiveOptions(args.live_host, args.live_port, tuple(args.live_origin or ()), args.live_max_clients)


def fly_from_args(args) -> int:
    from flights.replay import parse_models
    from flights.spec import demo_spec_path, load_spec

    spec = load_spec(args.spec or demo_spec_path())
    models = None
    if args.models is not None:
        models = [] if args.models.strip().lower() == "none" else parse_models(args.models)
    sim = args.sim or (args.connect is None and spec.vehicle.sim is not None and not args.connect)
    opts = FlightOptions(
        spec=spec, out_dir=Path(args.out or spec.record.out), sim=bool(sim), connect=args.connect,
        camera=args.camera, models=models, live=_live_options(args), speed=args.speed,
        seed=args.seed, lockstep=args.lockstep, timeout_s=args.timeout, force=args.force,
    )  # fmt: skip
    s = fly(opts)
    print(f"flight ended: {s.end_reason}")
    print(f"record: {s.record}  ({s.frames} frames, {s.frames_inferred} with depth, {s.frames_dropped} dropped)")
    if s.pose_error_p95_m is not None:
        print(f"pose vs truth: p95 {s.pose_error_p95_m:.3f} m")
    if s.end_reason.startswith("interrupted"):
        return 130
    if s.end_reason.startswith("terminated"):
        return 143
    return 0 if not s.end_reason.startswith(("failed", "link lost")) else 1
