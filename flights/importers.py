"""``uavdepth import``: records from flights made with other tools.

* **Video + MAVLink telemetry log (.tlog)** — a QGroundControl/MAVProxy tlog
  is a sequence of (8-byte big-endian µs UNIX time, MAVLink packet); read with
  pymavlink.  Poses come from GLOBAL_POSITION_INT (→ local NED at home, home =
  HOME_POSITION if logged, else the first fix) and ATTITUDE; HEARTBEAT gives
  mode/armed, SYS_STATUS/BATTERY_STATUS the battery, MISSION_ITEM_REACHED and
  STATUSTEXT the events.  The flight clock is the log's.
* **Video + PX4 ULog (.ulg)** — read with pyulog: ``vehicle_global_position``,
  ``vehicle_attitude`` (q), ``vehicle_status``, ``battery_status``; the clock
  is the ULog's (µs since boot).
* **KITTI raw** (a ``…_drive_NNNN_sync`` folder with ``image_02``, ``oxts``,
  optional ``velodyne_points``, and the calibration files one level up):
  OXTS poses (yaw from east counter-clockwise, pitch positive nose-down,
  FLU) converted to NED/FRD; cam 2's intrinsics from ``P_rect_02`` and its
  mount from the IMU→velodyne→camera chain; where Velodyne scans exist their
  points are projected into cam 2 as sparse ``/truth/depth`` (nan elsewhere),
  which is how the Eigen split gets its ground truth (the layout, calibration
  and projection live in :mod:`flights.kitti`, shared with ``uavdepth eval``).

For a video, frame *k* at video time t_v (from the container) is placed at
``log_start + time_offset + t_v`` on the log's clock; ``--time-offset`` moves
the video against the log (find it from a visible event such as take-off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flights.common import frames as fr
from flights.common.errors import UserError
from flights.common.types import Intrinsics
from flights.kitti import read_calib, read_camera_calib, rigid, velodyne_depth
from flights.poses import PoseBuffer
from flights.provenance import software_versions, utc_now
from flights.record import FRAME_BODY, FRAME_CAMERA, FRAME_WORLD, RecordWriter


@dataclass
class FlightLog:
    """Telemetry from another tool's log, on that log's clock (ns)."""

    source: str
    start_ns: int
    home: fr.GeoPoint | None = None
    fixes: list[tuple[int, float, float, float]] = field(default_factory=list)  # t, lat, lon, alt AMSL
    attitudes: list[tuple[int, np.ndarray]] = field(default_factory=list)  # t, q NED<-body
    telemetry: list[tuple[int, dict]] = field(default_factory=list)
    events: list[tuple[int, str, str]] = field(default_factory=list)  # t, kind, text


# ---------------------------------------------------------------------------
# Telemetry logs
# ---------------------------------------------------------------------------


def read_tlog(path: str | Path) -> FlightLog:
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    path = Path(path)
    if not path.is_file():
        raise UserError(f"--log {path}: no such file")
    try:
        conn = mavutil.mavlink_connection(str(path), dialect="common", notimestamps=False)
    except Exception as exc:
        raise UserError(f"--log {path}: cannot read it as a MAVLink tlog ({exc})") from None
    log: FlightLog | None = None
    last_mode = last_armed = None
    n = 0
    while True:
        try:
            msg = conn.recv_match(blocking=False)
        except Exception as exc:  # a torn tail: keep what was read
            if log is not None:
                log.events.append((log.fixes[-1][0] if log.fixes else log.start_ns, "import", f"log ends damaged: {exc}"))  # fmt: skip
            break
        if msg is None:
            break
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            continue
        n += 1
        t = int(round(msg._timestamp * 1e9))
        if log is None:
            log = FlightLog(str(path), t)
        if mtype == "GLOBAL_POSITION_INT":
            log.fixes.append((t, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3))
            log.telemetry.append((t, {"ground_speed_m_s": math.hypot(msg.vx, msg.vy) / 100.0,
                                      "climb_rate_m_s": -msg.vz / 100.0,
                                      "velocity_ned_m_s": [msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0]}))  # fmt: skip
        elif mtype == "ATTITUDE":
            log.attitudes.append((t, fr.quat_from_euler(msg.roll, msg.pitch, msg.yaw)))
        elif mtype == "HOME_POSITION" and log.home is None:
            log.home = fr.GeoPoint(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
        elif mtype == "HEARTBEAT" and msg.get_srcComponent() == 1:
            mode = mavutil.mode_string_v10(msg)
            armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if mode != last_mode:
                log.events.append((t, "mode", f"mode {mode}"))
            if armed != last_armed:
                log.events.append((t, "armed" if armed else "disarmed", "armed" if armed else "disarmed"))
            last_mode, last_armed = mode, armed
            log.telemetry.append((t, {"flight_mode": mode, "armed": armed}))
        elif mtype == "SYS_STATUS":
            log.telemetry.append((t, {"battery_voltage_v": msg.voltage_battery / 1000.0,
                                      "battery_remaining": msg.battery_remaining / 100.0 if msg.battery_remaining >= 0 else None}))  # fmt: skip
        elif mtype == "MISSION_ITEM_REACHED":
            log.events.append((t, "item_reached", f"mission item {msg.seq} reached"))
        elif mtype == "STATUSTEXT":
            log.events.append((t, "status", str(msg.text)))
    if log is None or not log.fixes:
        raise UserError(f"--log {path}: no GLOBAL_POSITION_INT messages in {n} read; is it a MAVLink telemetry log?")
    return log


def read_ulog(path: str | Path) -> FlightLog:
    from pyulog import ULog

    path = Path(path)
    if not path.is_file():
        raise UserError(f"--log {path}: no such file")
    try:
        ulog = ULog(str(path), ["vehicle_global_position", "vehicle_attitude", "vehicle_status", "battery_status", "home_position"])  # fmt: skip
    except Exception as exc:
        raise UserError(f"--log {path}: cannot read it as a PX4 ULog ({exc})") from None
    data = {d.name: d.data for d in ulog.data_list}
    if "vehicle_global_position" not in data:
        raise UserError(f"--log {path}: no vehicle_global_position topic; was it logged with the default profile?")
    log = FlightLog(str(path), int(ulog.start_timestamp) * 1000)
    g = data["vehicle_global_position"]
    for t, lat, lon, alt in zip(g["timestamp"], g["lat"], g["lon"], g["alt"]):
        log.fixes.append((int(t) * 1000, float(lat), float(lon), float(alt)))
    if "vehicle_attitude" in data:
        a = data["vehicle_attitude"]
        for k, t in enumerate(a["timestamp"]):
            log.attitudes.append((int(t) * 1000, np.array([a[f"q[{i}]"][k] for i in range(4)], dtype=float)))
    if "home_position" in data:
        h = data["home_position"]
        log.home = fr.GeoPoint(float(h["lat"][0]), float(h["lon"][0]), float(h["alt"][0]))
    if "vehicle_status" in data:
        s = data["vehicle_status"]
        last = None
        for k, t in enumerate(s["timestamp"]):
            nav, arming = int(s["nav_state"][k]), int(s["arming_state"][k])
            armed = arming == 2  # ARMING_STATE_ARMED
            log.telemetry.append((int(t) * 1000, {"flight_mode": f"nav_state {nav}", "armed": armed}))
            if (nav, armed) != last:
                log.events.append((int(t) * 1000, "mode", f"nav_state {nav}, {'armed' if armed else 'disarmed'}"))
                last = (nav, armed)
    if "battery_status" in data:
        b = data["battery_status"]
        for k, t in enumerate(b["timestamp"]):
            log.telemetry.append((int(t) * 1000, {"battery_voltage_v": float(b["voltage_v"][k]), "battery_remaining": float(b["remaining"][k])}))  # fmt: skip
    return log


def read_log(path: str | Path) -> FlightLog:
    suffix = Path(path).suffix.lower()
    if suffix == ".ulg":
        return read_ulog(path)
    if suffix in (".tlog", ".mavlink", ".bin_tlog"):
        return read_tlog(path)
    raise UserError(f"--log {path}: unknown log type {suffix!r}; give a MAVLink .tlog or a PX4 .ulg")


# ---------------------------------------------------------------------------
# Video + log
# ---------------------------------------------------------------------------


def _write_header(w: RecordWriter, kind: str, source: str, intr: Intrinsics, mount: fr.CameraMount, extra=None):
    w.write_metadata("uavdepth", {"kind": kind, "source": source, "created": utc_now(), "clock": "log", **(extra or {})})  # fmt: skip
    w.write_metadata("software", software_versions())
    w.write_metadata("camera", {
        "intrinsics": intr.to_dict(),
        "mount": mount.to_dict(),
    })  # fmt: skip


def import_video(
    video: str | Path,
    log_path: str | Path | None,
    out: str | Path,
    *,
    intrinsics: Intrinsics | None = None,
    mount: fr.CameraMount | None = None,
    time_offset_s: float = 0.0,
    every: int = 1,
    max_frames: int | None = None,
) -> dict:
    """A record from a video file and (optionally) its flight log; returns counts."""
    from flights.camera import EndOfStream, OpenCVCamera

    log = read_log(log_path) if log_path else None
    cam = OpenCVCamera(str(video), intrinsics, realtime=False)
    mount = mount or fr.CameraMount()
    intr = cam.intrinsics
    positions = PoseBuffer(horizon_s=1e9)
    attitudes = PoseBuffer(horizon_s=1e9)
    home = None
    if log is not None:
        home = log.home or fr.GeoPoint(*log.fixes[0][1:])
        ned = fr.geodetic_to_ned(*np.array([f[1:] for f in log.fixes]).T, home)
        for (t, *_), p in zip(log.fixes, ned):
            positions.add(t, p, [1, 0, 0, 0])
        for t, q in log.attitudes:
            attitudes.add(t, [0, 0, 0], q)
    t_base = (log.start_ns if log else 0) + int(round(time_offset_s * 1e9))
    counts = {"frames": 0, "frames_with_pose": 0}
    with RecordWriter(out, block_when_full=True) as w:
        _write_header(w, "import-video", str(video), intr, mount,
                      {"log": str(log_path) if log_path else None, "time_offset_s": time_offset_s,
                       "home": None if home is None else [home.lat, home.lon, home.alt]})  # fmt: skip
        if log is not None:
            for t, values in log.telemetry:
                w.log_telemetry(t, values)
            for t, kind, text in log.events:
                w.log_event(t, kind, text)
            for t, lat, lon, alt in log.fixes:
                w.log_gps(t, lat, lon, alt)
            for t, q in log.attitudes:
                p = positions.at(t, max_extrapolate_ns=200_000_000)
                if p is not None:
                    w.log_tf(t, FRAME_WORLD, FRAME_BODY, p.position_ned, q)
        w.log_tf(t_base, FRAME_BODY, FRAME_CAMERA, mount.position, mount.quat_body_optical())
        k = 0
        try:
            while max_frames is None or counts["frames"] < max_frames:
                frame = cam.read()
                k += 1
                if (k - 1) % every:
                    continue
                t = t_base + frame.t_capture_ns
                w.log_image(t, frame.image)
                w.log_calibration(t, intr)
                counts["frames"] += 1
                if log is not None:
                    p, a = positions.at(t), attitudes.at(t)
                    if p is not None and a is not None:
                        w.log_pose(t, p.position_ned, a.q_ned_body)
                        counts["frames_with_pose"] += 1
        except EndOfStream:
            pass
        finally:
            cam.close()
    if counts["frames"] == 0:
        raise UserError(f"{video}: no frames could be read from the video")
    return counts


# ---------------------------------------------------------------------------
# KITTI raw
# ---------------------------------------------------------------------------


def _kitti_times(path: Path) -> list[int]:
    from datetime import datetime, timezone

    times = []
    for line in path.read_text().split("\n"):
        line = line.strip()
        if not line:
            continue
        date, frac = line.split(".") if "." in line else (line, "0")
        dt = datetime.strptime(date, "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc)
        times.append(int(dt.timestamp()) * 1_000_000_000 + int(frac.ljust(9, "0")[:9]))
    return times


R_FRD_FLU = np.diag([1.0, -1.0, -1.0])  # KITTI's IMU frame is x forward, y left, z up


def kitti_attitude(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """OXTS angles (yaw from east counter-clockwise, pitch positive nose-down) -> q NED<-body FRD."""
    return fr.quat_from_euler(roll, -pitch, math.pi / 2 - yaw)


def import_kitti(drive: str | Path, out: str | Path, *, every: int = 1, max_frames: int | None = None) -> dict:
    import cv2

    drive = Path(drive)
    img_dir, oxts_dir = drive / "image_02" / "data", drive / "oxts" / "data"
    if not img_dir.is_dir() or not oxts_dir.is_dir():
        raise UserError(f"{drive}: not a KITTI raw drive folder (needs image_02/data and oxts/data)")
    images = sorted(img_dir.glob("*.png"))
    if not images:
        raise UserError(f"{img_dir}: no PNG frames")
    calib = read_camera_calib(drive.parent, cam=2)
    imu_cal = read_calib(drive.parent / "calib_imu_to_velo.txt")
    P2, R_rect, T_cam0_velo = calib.P, calib.R_rect, calib.T_cam0_velo
    if calib.size is None:
        h, w = cv2.imread(str(images[0])).shape[:2]
    else:
        w, h = calib.size
    intr = Intrinsics(w, h, P2[0, 0], P2[1, 1], P2[0, 2], P2[1, 2])
    T_velo_imu = rigid(imu_cal["R"], imu_cal["T"])
    # Rectified cam 2 is rectified cam 0 shifted by P2's baseline term.
    T_cam2_cam0 = np.eye(4)
    T_cam2_cam0[0, 3] = P2[0, 3] / P2[0, 0]
    T_cam2_imu = T_cam2_cam0 @ R_rect @ T_cam0_velo @ T_velo_imu  # IMU (FLU) -> rectified cam 2 optical
    T_imu_cam2 = np.linalg.inv(T_cam2_imu)
    R_body_optical = R_FRD_FLU @ T_imu_cam2[:3, :3]
    lever = R_FRD_FLU @ T_imu_cam2[:3, 3]
    roll, pitch, yaw = fr.euler_from_quat(fr.rotmat_to_quat(R_body_optical @ fr.R_BODY_OPTICAL_FORWARD.T))
    mount = fr.CameraMount(tuple(float(v) for v in lever), pitch, yaw, roll)

    img_times = _kitti_times(drive / "image_02" / "timestamps.txt")
    oxts_times = _kitti_times(drive / "oxts" / "timestamps.txt")
    oxts = [np.array([float(v) for v in f.read_text().split()]) for f in sorted(oxts_dir.glob("*.txt"))]
    if len(oxts) != len(oxts_times) or len(images) != len(img_times):
        raise UserError(f"{drive}: timestamps.txt and data/ disagree in count")
    home = fr.GeoPoint(oxts[0][0], oxts[0][1], oxts[0][2])
    poses = PoseBuffer(horizon_s=1e9)
    velo_dir = drive / "velodyne_points" / "data"
    P_velo = calib.P_velo  # velodyne -> cam 2 pixels
    counts = {"frames": 0, "frames_with_truth": 0}
    with RecordWriter(out, block_when_full=True) as rec:
        _write_header(rec, "import-kitti", str(drive), intr, mount, {"home": [home.lat, home.lon, home.alt]})
        for t, o in zip(oxts_times, oxts):
            p = fr.geodetic_to_ned(o[0], o[1], o[2], home)
            q = kitti_attitude(o[3], o[4], o[5])
            poses.add(t, p, q)
            rec.log_gps(t, o[0], o[1], o[2])
            rec.log_tf(t, FRAME_WORLD, FRAME_BODY, p, q)
            rec.log_telemetry(t, {"ground_speed_m_s": float(math.hypot(o[6], o[7])), "velocity_ned_m_s": [o[6], o[7], -o[10]]})  # fmt: skip
        rec.log_tf(img_times[0], FRAME_BODY, FRAME_CAMERA, mount.position, mount.quat_body_optical())
        for k, (img_path, t) in enumerate(zip(images, img_times)):
            if k % every:
                continue
            if max_frames is not None and counts["frames"] >= max_frames:
                break
            bgr = cv2.imread(str(img_path))
            if bgr is None:
                raise UserError(f"{img_path}: not a readable image")
            rec.log_image(t, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
            rec.log_calibration(t, intr)
            pose = poses.at(t, max_extrapolate_ns=100_000_000)
            if pose is not None:
                rec.log_pose(t, pose.position_ned, pose.q_ned_body)
            scan = velo_dir / (img_path.stem + ".bin")
            if scan.is_file():
                rec.log_truth_depth(t, velodyne_depth(scan, P_velo, w, h))
                counts["frames_with_truth"] += 1
            counts["frames"] += 1
    return counts


# ---------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------


def import_from_args(args) -> int:
    src = Path(args.source)
    if args.every < 1:
        raise UserError(f"--every {args.every}: must be at least 1")
    if not src.exists():
        raise UserError(f"{src}: no such file or folder")
    if src.is_dir():
        if args.log:
            raise UserError("--log is for a video; a KITTI drive folder carries its own OXTS poses")
        counts = import_kitti(src, args.out, every=args.every, max_frames=args.max_frames)
    else:
        from flights.spec import load_demo_spec, load_spec

        spec = load_spec(args.spec) if args.spec else load_demo_spec()
        counts = import_video(
            src, args.log, args.out, intrinsics=spec.camera.camera_intrinsics(), mount=spec.camera.mount.mount(),
            time_offset_s=args.time_offset, every=args.every, max_frames=args.max_frames,
        )  # fmt: skip
    print(f"imported {counts['frames']} frames -> {args.out} ({', '.join(f'{k}={v}' for k, v in counts.items())})")
    return 0
