"""KITTI raw (a ``…_drive_NNNN_sync`` folder with ``image_02``, ``oxts``,
optional ``velodyne_points``, and the calibration files one level up) as a record.

OXTS poses (yaw from east counter-clockwise, pitch positive nose-down, FLU)
converted to NED/FRD; cam 2's intrinsics from ``P_rect_02`` and its mount
from the IMU→velodyne→camera chain; where Velodyne scans exist their points
are projected into cam 2 as sparse ``/truth/depth`` (nan elsewhere), which is
how the Eigen split gets its ground truth (the layout, calibration and
projection live in :mod:`flights.kitti`, shared with ``uavdepth eval``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flights.common import frames as fr
from flights.common.errors import UserError
from flights.common.types import Intrinsics
from flights.importers.header import write_header as _write_header
from flights.kitti import read_calib, read_camera_calib, rigid, velodyne_depth
from flights.poses import PoseBuffer
from flights.record import FRAME_BODY, FRAME_CAMERA, FRAME_WORLD, RecordWriter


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
