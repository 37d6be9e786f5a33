#!/usr/bin/env python3
"""A custom behaviour in asyncio: take off, fly to a point, orbit it with depth recording, land.

What it shows:

* the project's driver, ``mission.autopilot.Autopilot`` (MAVSDK underneath): connect, wait for a healthy
  vehicle, arm, land, typed telemetry streams (``ap.telemetry.odometry()``, ``position()``, ``in_air()``);
* MAVSDK's own Action and Offboard plugins on the same connection (``ap.system``) for what a mission
  cannot do: a climb, a go-to and an orbit streamed as offboard position setpoints, the camera facing the centre;
* recording camera frames, poses and depth (RTS-Mono-XS) during the orbit with ``flights.record.RecordWriter``,
  in the same record format ``uavdepth fly`` writes (``replay``, ``compare`` and Foxglove read it).

Against the simulator (the default): a ``uavdepth sim --camera`` child on free loopback ports::

    .venv/bin/python examples/custom_behaviour.py --out out/orbit
    .venv/bin/python examples/custom_behaviour.py --quick --out out/orbit-quick   # half a lap, sim at 5x

Against a real vehicle (it arms and flies it: have a safety pilot, a clear area and a geofence set)::

    .venv/bin/python examples/custom_behaviour.py --connect udpin://127.0.0.1:14540 --camera 0 --confirm-real-vehicle

Positions are metres north/east of the vehicle's home.  Ctrl-C or any failure in the air lands the
simulated vehicle and sends a real one home (RTL).
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
import threading
from pathlib import Path

import numpy as np

from flights.camera import EndOfStream
from flights.common.errors import UserError
from flights.common.frames import GeoPoint, geodetic_to_ned, ned_to_geodetic
from flights.poses import PoseBuffer
from flights.record import TOPIC_TRUTH_POSE, RecordWriter

HOME = (47.397742, 8.545594, 488.0)  # the sim's home (PX4 SITL's default), a park in the sim's city


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="out/orbit", help="folder for record.mcap (default: %(default)s)")
    p.add_argument("--quick", action="store_true", help="half a lap, a small camera and the sim at 5x (CI)")
    p.add_argument("--connect", metavar="URL", help="a real vehicle's MAVLink URL instead of the simulator")
    p.add_argument("--camera", default=None, help="camera with --connect: device index, video file or URL")
    p.add_argument("--confirm-real-vehicle", action="store_true", help="needed with --connect: this script flies it")
    p.add_argument("--alt", type=float, default=20.0, help="flight altitude above home, m (default: %(default)s)")
    p.add_argument("--centre", default="5,10", help="orbit centre N,E metres of home (default: %(default)s)")
    p.add_argument("--radius", type=float, default=15.0, help="orbit radius, m (default: %(default)s)")
    p.add_argument("--laps", type=float, default=None, help="orbit laps (default 1; --quick 0.5)")
    p.add_argument("--orbit-speed", type=float, default=3.0, help="speed along the orbit, m/s (default: %(default)s)")
    p.add_argument("--speed", type=float, default=None, help="sim speed, x real time (default 3; --quick 5)")
    p.add_argument("--models", default="rtsmono-xs", help="depth models, comma-separated (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="replace OUT/record.mcap if it exists")
    args = p.parse_args(argv)
    try:
        args.centre_ne = tuple(float(v) for v in args.centre.split(","))
        assert len(args.centre_ne) == 2
    except (ValueError, AssertionError):
        p.error(f"--centre {args.centre!r}: give N,E metres, e.g. 5,10")
    if args.connect and not args.confirm_real_vehicle:
        p.error("--connect flies a real vehicle: add --confirm-real-vehicle once the area is clear")
    if args.connect and args.camera is None:
        p.error("--connect needs --camera (a device index, a video file or a stream URL)")
    if not (10 <= args.alt <= 60 and 3 <= args.radius <= 50 and 0.5 <= args.orbit_speed <= 8):
        p.error("keep --alt within 10..60 m, --radius within 3..50 m and --orbit-speed within 0.5..8 m/s")
    args.laps = args.laps if args.laps is not None else (0.5 if args.quick else 1.0)
    args.speed = args.speed if args.speed is not None else (5.0 if args.quick else 3.0)
    return args


# ---------------------------------------------------------------------------
# The recorder: camera frames + pose + depth into one record, on its own thread, while `on` is set
# ---------------------------------------------------------------------------


class Recorder:
    def __init__(self, path: Path, cam, estimators: dict, poses: PoseBuffer, is_sim: bool):
        from flights.provenance import estimator_metadata

        self.cam, self.estimators, self.poses = cam, estimators, poses
        self.rec = RecordWriter(path)
        self.rec.write_metadata("uavdepth", {"kind": "example/custom_behaviour", "clock": "sim" if is_sim else "host",
                                             "world_frame": "the vehicle's local NED"})  # fmt: skip
        for name, est in estimators.items():
            self.rec.write_metadata(f"model/{name}", estimator_metadata(name, est))
        self.on = threading.Event()  # record frames only while set
        self.frames = self.with_depth = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        first = True
        while not self._stop.is_set():
            try:
                frame = self.cam.read(timeout_s=0.5)  # the newest frame; read all the time so none go stale
            except EndOfStream:  # a video file ended, or the sim went away
                return
            if frame is None or not self.on.is_set():
                continue
            t = int(frame.t_capture_ns)  # the flight clock: sim time in the sim, host monotonic on a real vehicle
            if first:  # where the camera sits, so `compare` can score temporal consistency
                mount = getattr(self.cam, "mount", None)
                cam_meta = {"intrinsics": frame.intrinsics.to_dict()}
                if mount is not None:
                    cam_meta["mount"] = mount.to_dict()
                self.rec.write_metadata("camera", cam_meta)
                first = False
            self.rec.log_image(t, frame.image)
            self.rec.log_calibration(t, frame.intrinsics)
            pose = self.poses.wait_at(t, timeout_s=0.2)  # interpolated to the frame's capture time
            if pose is not None:
                self.rec.log_pose(t, pose.position_ned, pose.q_ned_body)
            if frame.truth_depth is not None:  # the sim also sends what the depth really is
                self.rec.log_truth_depth(t, frame.truth_depth)
            if frame.truth_pose is not None:
                self.rec.log_pose(t, *frame.truth_pose, topic=TOPIC_TRUTH_POSE)
            for name, est in self.estimators.items():
                res = est.infer(frame.image)  # depth in metres at camera resolution (relative for mono models)
                self.rec.log_depth(name, t, res.depth_m)
                self.rec.log_depth_stats(name, t, {"latency_ms": res.latency_ms, "relative": bool(res.relative)})
            self.frames += 1
            self.with_depth += bool(self.estimators)

    def event(self, text: str) -> None:
        t = self.poses.newest_ns
        if t is not None:
            self.rec.log_event(t, "example", text)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10)
        self.rec.write_metadata("summary", {"end_reason": "example finished", "frames": self.frames,
                                            "frames_inferred": self.with_depth})  # fmt: skip
        self.rec.close()


# ---------------------------------------------------------------------------
# The behaviour
# ---------------------------------------------------------------------------


class State:
    """The newest telemetry, kept up to date by background tasks."""

    def __init__(self):
        self.poses = PoseBuffer()
        self.position = None  # PositionSample: lat, lon, alt_amsl, alt_rel
        self.local = None  # PoseSample: position_ned in the vehicle's local frame, t_vehicle_ns
        self.in_air = False

    async def follow(self, ap, is_sim: bool) -> None:
        async def odometry():
            async for s in ap.telemetry.odometry():
                t = s.t_vehicle_ns if is_sim and s.t_vehicle_ns else s.t_host_ns  # the camera's clock
                self.poses.add(t, s.position_ned, s.q_ned_body)
                self.local = s

        async def position():
            async for s in ap.telemetry.position():
                self.position = s

        async def in_air():
            async for s in ap.telemetry.in_air():
                self.in_air = s.value

        await asyncio.gather(odometry(), position(), in_air())


async def until(condition, timeout_s: float, what: str) -> None:
    """Wait (wall time) until ``condition()`` holds."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not condition():
        if loop.time() > end:
            raise UserError(f"timed out after {timeout_s:g} s waiting for {what}")
        await asyncio.sleep(0.05)


async def behaviour(args, url: str, cam, estimators: dict, is_sim: bool) -> Recorder:
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw

    from mission.autopilot import Autopilot

    ap = await Autopilot.connect(url, timeout_s=30)
    state = State()
    follower = asyncio.create_task(state.follow(ap, is_sim))
    recorder = Recorder(Path(args.out) / "record.mcap", cam, estimators, state.poses, is_sim)
    action, offboard = ActionAsync(ap.system), OffboardAsync(ap.system)  # MAVSDK plugins on the same link
    wall = 60 / args.speed if is_sim else 60  # wall-clock allowance per minute of flight
    try:
        await ap.wait_healthy(60)
        home = await ap.home()

        def distance_to(lat, lon, alt_amsl) -> float:
            p = state.position
            if p is None:
                return math.inf
            return float(np.linalg.norm(geodetic_to_ned(lat, lon, alt_amsl, GeoPoint(p.lat, p.lon, p.alt_amsl))))

        # 1. Arm and climb (PX4's takeoff climbs to MIS_TAKEOFF_ALT, then holds).
        print(f"arming and climbing to {args.alt:g} m ...", flush=True)
        await action.set_takeoff_altitude(args.alt)
        await ap.arm()
        await action.takeoff()
        await until(
            lambda: state.position is not None and state.position.alt_rel > args.alt - 1.0, 2 * wall, "take-off"
        )

        # 2. Fly to the orbit's entry point, south of the centre, facing north (a DO_REPOSITION go-to).
        cn, ce = args.centre_ne
        lat, lon, alt = ned_to_geodetic(cn - args.radius, ce, -args.alt, home)
        print(f"flying to ({cn - args.radius:g} N, {ce:g} E) ...", flush=True)
        await action.goto_location(float(lat), float(lon), float(alt), 0.0)
        await until(lambda: distance_to(lat, lon, alt) < 1.0, 3 * wall, "arrival at the orbit's entry point")

        # 3. Orbit with the camera on the centre: offboard position setpoints in the vehicle's local NED frame,
        #    moved along the circle on the vehicle's own clock (so it works at any sim speed), while recording.
        here = np.array(state.local.position_ned)
        centre = here + [args.radius, 0.0, 0.0]  # the centre is `radius` north of where we are
        omega = args.orbit_speed / args.radius  # rad/s
        total = 2 * math.pi * args.laps
        print(f"orbiting ({args.laps:g} laps, r = {args.radius:g} m) with depth recording ...", flush=True)
        await offboard.set_position_ned(PositionNedYaw(*map(float, here), 0.0))
        await offboard.start()
        recorder.on.set()
        recorder.event("orbit started")
        t0 = state.local.t_vehicle_ns or state.local.t_host_ns
        angle = 0.0
        while angle < total:
            s = state.local
            angle = min(total, omega * ((s.t_vehicle_ns or s.t_host_ns) - t0) / 1e9)
            bearing = math.pi + angle  # from the centre; we start due south of it and go clockwise
            n, e = centre[0] + args.radius * math.cos(bearing), centre[1] + args.radius * math.sin(bearing)
            yaw = math.degrees(bearing + math.pi) % 360  # face the centre
            await offboard.set_position_ned(PositionNedYaw(float(n), float(e), float(centre[2]), yaw))
            await asyncio.sleep(0.05)
        recorder.event("orbit done")
        recorder.on.clear()
        await offboard.stop()  # back to HOLD

        # 4. Land where we are, and wait for touchdown.
        print("landing ...", flush=True)
        await ap.land()
        await ap.wait_landed(3 * wall)
        return recorder
    except BaseException:  # Ctrl-C or a failure: if it is up there, bring it down, then report the error
        if state.in_air:
            try:
                await asyncio.wait_for(ap.land() if is_sim else ap.rtl(), 10)
                print("landing (sim) / returning home (real vehicle) after an error", file=sys.stderr)
            except Exception as exc:
                print(f"could not command a landing: {exc}", file=sys.stderr)
        raise
    finally:
        recorder.close()
        follower.cancel()
        await asyncio.gather(follower, return_exceptions=True)
        await ap.close()


def main(argv=None) -> int:
    from flights.camera import open_camera
    from flights.replay import load_estimators
    from flights.sim_process import SimProcess
    from flights.spec import CameraSpec, FlightSpec, SimOptions, VehicleSpec
    from mission import Home, MissionSpec

    args = parse_args(argv)
    out = Path(args.out)
    if (out / "record.mcap").exists() and not args.force:
        raise UserError(f"{out / 'record.mcap'} exists: choose another --out, or --force to replace it")
    out.mkdir(parents=True, exist_ok=True)
    (out / "record.mcap").unlink(missing_ok=True)
    estimators = load_estimators([m for m in args.models.split(",") if m.strip()]) if args.models != "none" else {}
    sim = None
    try:
        if args.connect:
            url, cam = args.connect, open_camera(args.camera)
        else:  # `uavdepth sim --camera` on free loopback ports, stopped at the end (SimProcess takes a flight spec)
            spec = FlightSpec(
                mission=MissionSpec(home=Home(*HOME)),
                vehicle=VehicleSpec(sim=SimOptions(speed=args.speed, seed=1, world_seed=7)),
                camera=CameraSpec(width=320 if args.quick else 480, height=180 if args.quick else 270, rate_hz=5.0),
            )
            sim = SimProcess(spec)
            url, cam = sim.mavlink_url, open_camera("sim", sim_url=sim.camera_url)
        try:
            recorder = asyncio.run(behaviour(args, url, cam, estimators, is_sim=sim is not None))
        finally:
            cam.close()
    finally:
        if sim is not None:
            sim.stop()
    print(f"record: {out / 'record.mcap'}")
    print(f"  frames: {recorder.frames}  frames with depth: {recorder.with_depth}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except UserError as err:  # a mistake the user can fix: one line, no traceback (as the CLI does)
        print(f"error: {err}", file=sys.stderr)
        sys.exit(err.exit_code)
    except KeyboardInterrupt:
        sys.exit(130)
