"""``uavdepth fly``: run a mission through the autopilot with depth on every frame, recording everything.

This module starts and ends a flight: it opens the record, the camera, the
depth models and (with ``--sim``) the simulator child (:mod:`flights.sim_process`),
runs the flight's workers (:mod:`flights.flight`) and writes the summary.

How a flight ends (always with the record closed and the sim child stopped):
mission complete and landed; Ctrl-C or SIGTERM (a second one aborts the wait);
the link lost (no odometry for ``flights.flight.LINK_LOST_S``); ``--timeout``; the record
failing (a full disk); a failure while flying.  A failsafe (the autopilot
switching to RTL/LAND on its own) is recorded as an event and the flight is
followed until it lands.  On a real vehicle an interrupted flight commands RTL
before letting go.
"""

from __future__ import annotations

import asyncio
import shutil
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flights.common.clock import monotonic_ns
from flights.common.errors import UserError
from flights.common.paths import writable_dir
from flights.flight import Flight, FlightEnd
from flights.live import DEFAULT_LIVE_RATES, LiveOptions
from flights.provenance import estimator_metadata, software_versions, utc_now
from flights.record import RecordWriter
from flights.sim_process import SimProcess

CLEANUP_TIMEOUT_S = 10.0  # most the flight waits for MAVSDK to wind down at the end
# While a flight runs, the interpreter hands the GIL between threads at least this often (Python's default:
# 5 ms).  The depth worker's thread needs it back the moment an inference ends, while the MAVSDK loop, the
# camera and the recorder run Python; at 5 ms that wait added up to half an 8 ms inference.
GIL_SWITCH_INTERVAL_S = 0.0005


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
    tags: dict = field(default_factory=dict)  # --tag KEY=VALUE: the record's `tags` metadata (batch: sweep, node)


@dataclass
class FlightSummary:
    record: Path
    end_reason: str = "unknown"  # in words, as the record's summary says it
    end: FlightEnd = FlightEnd.FAILED
    frames: int = 0
    frames_inferred: int = 0
    frames_dropped: int = 0
    record_dropped: int = 0
    poses: dict = field(default_factory=dict)  # pose status -> count
    pose_error_p95_m: float | None = None  # sim: stored pose vs truth
    errors: dict = field(default_factory=dict)
    sim_speed: float | None = None  # sim: × real time it ran at, first frame to last (lockstep: may be below --speed)
    sim_speed_asked: float | None = None  # sim: --speed, or the spec's


async def _fly_async(flight: Flight, url: str, route, cam) -> None:
    from mission.autopilot import Autopilot

    loop = asyncio.get_running_loop()
    interrupted = asyncio.Event()

    def on_signal(kind: FlightEnd, reason: str):
        if interrupted.is_set():
            raise KeyboardInterrupt
        interrupted.set()
        flight.end(kind, reason)

    # SIGTERM (systemd, docker, kill) ends the flight exactly like Ctrl-C: RTL for a real vehicle in the air,
    # the record closed with its index.  asyncio puts SIG_DFL back on removal, so the CLI's handler is kept.
    sigterm_before = signal.getsignal(signal.SIGTERM)
    for sig, kind, reason in ((signal.SIGINT, FlightEnd.INTERRUPTED, "interrupted (Ctrl-C)"),
                              (signal.SIGTERM, FlightEnd.TERMINATED, "terminated (SIGTERM)")):  # fmt: skip
        try:
            loop.add_signal_handler(sig, on_signal, kind, reason)
        except (NotImplementedError, RuntimeError):
            pass
    cam_thread = threading.Thread(target=flight.camera_loop, args=(cam,), name="camera", daemon=True)
    cam_thread.start()
    try:
        ap = await Autopilot.connect(url, flight.spec.vehicle.connect_timeout)
    except BaseException as exc:
        flight.end(FlightEnd.FAILED, f"failed: {exc}")
        cam_thread.join(5)
        raise
    flight.event("link", f"connected to {url}")
    await flight.use_home_frame(ap)
    tasks = [
        asyncio.create_task(flight.follow_odometry(ap)),
        asyncio.create_task(flight.follow_position(ap)),
        asyncio.create_task(flight.follow_battery(ap)),
        asyncio.create_task(flight.follow_flags(ap)),
        asyncio.create_task(flight.telemetry_ticker()),
        asyncio.create_task(flight.watchdog()),
        asyncio.create_task(flight.status_line()),
    ]
    mission = asyncio.create_task(flight.fly_mission(ap, route))
    stop_wait = asyncio.create_task(asyncio.to_thread(flight.stop.wait))
    deadline = flight.opts.timeout_s
    try:
        done, _ = await asyncio.wait({mission, stop_wait}, timeout=deadline, return_when=asyncio.FIRST_COMPLETED)
        if not done:
            flight.end(FlightEnd.TIMEOUT, f"--timeout {deadline:g} s")
        elif mission in done and mission.exception() is not None:
            exc = mission.exception()
            flight.end(FlightEnd.FAILED, f"failed: {exc}")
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
        # lockstep: sim time waits for the renderer, the stream and the depth worker, so every frame gets depth
        lockstep = sim is not None and sim.lockstep
        source = opts.camera or spec.camera.source
        c = spec.camera
        cam = open_camera(source, c.camera_intrinsics(), sim_url=sim.camera_url if sim else None,
                          size=(c.width, c.height), fps=c.rate_hz, fourcc=c.fourcc, lockstep=lockstep)  # fmt: skip
        if opts.force:
            path.unlink(missing_ok=True)  # --force: the old record goes only once a new one is about to be written
        rec = RecordWriter(path, live=opts.live, image_encoding=spec.record.image_encoding,
                           jpeg_quality=spec.record.jpeg_quality, channels=spec.record.channels,
                           compression=spec.record.compression, depth_codec=spec.record.depth_codec,
                           depth_preview_hz=spec.record.depth_preview_hz)  # fmt: skip
        if opts.live:
            print(f"live: Foxglove → ws://{opts.live.host}:{rec.live_port}", flush=True)
        # Log times are wall-clock epoch ns: the flight clock (sim time, or the host's monotonic clock) moved
        # by one constant, so Foxglove shows the flight's date and the record's times keep the flight's spacing.
        rec.time_offset_ns = sim.started_epoch_ns if sim else time.time_ns() - monotonic_ns()
        rec.write_metadata("uavdepth", {"kind": "fly", "created": utc_now(), "clock": "sim" if is_sim else "host",
                                        "log_time_offset_ns": rec.time_offset_ns,
                                        "world_frame": "local NED at home", "connect": url,
                                        "home": [spec.mission.home.lat, spec.mission.home.lon, spec.mission.home.alt]})  # fmt: skip
        rec.write_metadata("spec", {"source": spec.source, "yaml": spec.text})
        rec.write_metadata("software", software_versions())
        if opts.tags:
            rec.write_metadata("tags", opts.tags)
        for name, est in estimators.items():
            rec.write_metadata(f"model/{name}", estimator_metadata(name, est))
        flight = Flight(opts, estimators, rec, is_sim, lockstep)
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(switch_interval, GIL_SWITCH_INTERVAL_S))
        try:
            asyncio.run(_fly_async(flight, url, route, cam))
        finally:
            sys.setswitchinterval(switch_interval)
            if not flight.clock_known:  # no odometry ever came: keep the events, on the host clock
                flight._clock_now_known()
            counts = flight.worker.close(drain=True) if flight.worker else None
            summary.end_reason = flight.end_reason or "ended"
            summary.end = flight.end_kind or FlightEnd.COMPLETE
            summary.frames = flight.frames
            if counts is not None:
                summary.frames_inferred, summary.frames_dropped = counts.frames_inferred, counts.frames_dropped
                summary.errors = dict(flight.worker.errors)
            summary.poses = dict(flight.pose_status)
            if sim is not None:
                summary.sim_speed, summary.sim_speed_asked = flight.clock_rate(), sim.speed
            if flight.pose_errors:
                summary.pose_error_p95_m = float(np.percentile(flight.pose_errors, 95))
            rec.write_metadata("summary", {
                "end_reason": summary.end_reason, "end": summary.end.value, "frames": summary.frames,
                "frames_inferred": summary.frames_inferred, "frames_dropped": summary.frames_dropped,
                "record_queue_dropped": rec.dropped, "poses": summary.poses,
                "pose_error_p95_m": summary.pose_error_p95_m, "model_errors": summary.errors,
                "sim_speed": summary.sim_speed,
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


# A frame's share of a record (JPEG q90, the sim's truth, log16z depth, 2 Hz depth previews, poses), measured:
# bench/record.py's 640x192 frames 74 KB with one model's 320x96 map (0.60 byte per camera pixel, the map 0.10);
# the demo's 480x270 flight 0.58 (RTS-Mono-XS's map 0.09), its replay with Lite-Mono added 0.65. Rounded up:
# a model's map is stored at its network's size, so a model run at the camera's size costs ~4x its share.
RECORD_BYTES_PER_PIXEL = 0.55
RECORD_BYTES_PER_PIXEL_PER_MODEL = 0.15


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
    rates = []
    for item in args.live_rate or ():
        topic, sep, hz = item.partition("=")
        try:
            rate = float(hz)
        except ValueError:
            rate = -1.0
        if not sep or not topic or not 0 <= rate <= 1000:
            raise UserError(
                f"--live-rate {item!r}: expected TOPIC=HZ with HZ 0..1000 (0: every message), e.g. /camera/image=2"
            )
        rates.append((topic, rate))
    scale, quality = args.live_scale, args.live_jpeg_quality
    if not 0.1 <= scale <= 1.0:
        raise UserError(f"--live-scale {scale}: must be 0.1..1 (a fraction of the camera's width and height)")
    if quality is not None and not 1 <= quality <= 100:
        raise UserError(f"--live-jpeg-quality {quality}: must be 1..100")
    return LiveOptions(args.live_host, args.live_port, tuple(args.live_origin or ()), args.live_max_clients,
                       tuple(rates) + DEFAULT_LIVE_RATES, image_scale=scale, jpeg_quality=quality)  # fmt: skip


def parse_tags(items) -> dict:
    """``--tag KEY=VALUE`` options as a mapping; a malformed one is a UserError."""
    tags = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"--tag {item}: write KEY=VALUE")
        tags[key.strip()] = value
    return tags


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
        seed=args.seed, lockstep=args.lockstep, timeout_s=args.timeout, force=args.force, tags=parse_tags(args.tag),
    )  # fmt: skip
    s = fly(opts)
    print(f"flight ended: {s.end_reason}")
    print(f"record: {s.record}  ({s.frames} frames, {s.frames_inferred} with depth, {s.frames_dropped} dropped)")
    if s.pose_error_p95_m is not None:
        print(f"pose vs truth: p95 {s.pose_error_p95_m:.3f} m")
    if s.sim_speed is not None:
        print(f"sim speed: {s.sim_speed:.2f}x real time (asked {s.sim_speed_asked:g}x)")
    return s.end.exit_code
