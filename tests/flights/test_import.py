"""uavdepth import: a video with a real MAVLink tlog / a PX4 ULog, and a KITTI raw sequence, into a record."""

import os
import struct

import cv2
import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from flights.common import frames as fr  # noqa: E402
from flights.common.errors import UserError  # noqa: E402
from flights.importers import import_kitti, import_video, read_tlog, read_ulog  # noqa: E402
from flights.record import RecordReader  # noqa: E402
from flights.record.codecs import DEPTH_MAX_REL_ERROR  # noqa: E402

HOME = fr.GeoPoint(47.397742, 8.545594, 488.0)
T0_US = 1_700_000_000_000_000  # tlog times: µs since the UNIX epoch


def _truth(t_s):
    """Flying north-east at (3, 4) m/s, 20 m up, yawing slowly."""
    return np.array([3.0 * t_s, 4.0 * t_s, -20.0]), 0.1 * t_s


def write_tlog(path, seconds=4.0, rate_hz=20):
    """A real tlog: (8-byte big-endian µs time, MAVLink 2 packet) per message, packed by pymavlink."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    with open(path, "wb") as f:

        def put(t_s, msg):
            f.write(struct.pack(">Q", T0_US + int(t_s * 1e6)) + msg.pack(mav))

        put(0.0, mav.home_position_encode(int(HOME.lat * 1e7), int(HOME.lon * 1e7), int(HOME.alt * 1e3), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))  # fmt: skip
        for k in range(int(seconds * rate_hz) + 1):
            t = k / rate_hz
            p, yaw = _truth(t)
            lat, lon, alt = fr.ned_to_geodetic(*p, HOME)
            put(t, mav.heartbeat_encode(2, 12, 128 | 1, (4 << 16) | (4 << 24), 4))
            put(t, mav.global_position_int_encode(int(t * 1e3), int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)), 20000, 300, 400, 0, 0))  # fmt: skip
            put(t, mav.attitude_encode(int(t * 1e3), 0.0, 0.0, yaw, 0, 0, 0.1))
            if k == 40:
                put(t, mav.mission_item_reached_encode(2))
        put(seconds, mav.sys_status_encode(0, 0, 0, 500, 15800, -1, 81, 0, 0, 0, 0, 0, 0))


def write_video(path, n=30, fps=10.0, size=(64, 48)):
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    for i in range(n):
        out.write(np.full((size[1], size[0], 3), i * 5 % 255, np.uint8))
    out.release()


def test_video_with_tlog(tmp_path):
    write_tlog(tmp_path / "f.tlog")
    write_video(tmp_path / "f.avi", n=30, fps=10.0)
    log = read_tlog(tmp_path / "f.tlog")
    assert log.home == pytest.approx(HOME) or abs(log.home.lat - HOME.lat) < 1e-7
    assert len(log.fixes) == 81 and len(log.attitudes) == 81
    assert any(kind == "item_reached" for _, kind, _ in log.events)
    out = tmp_path / "r.mcap"
    counts = import_video(tmp_path / "f.avi", tmp_path / "f.tlog", out, time_offset_s=0.5)
    assert counts == {"frames": 30, "frames_with_pose": 30, "frames_in_gaps": 0, "frames_outside_log": 0,
                      "frames_without_attitude": 0}  # fmt: skip
    r = RecordReader(out)
    for topic in ("/camera/image", "/pose", "/gps", "/telemetry", "/mission/events", "/tf", "/camera/calibration"):
        assert r.topics[topic] > 0, topic
    frames = list(r.frames())
    for f in frames:
        t_s = (f.t_ns - T0_US * 1000) / 1e9  # on the log's clock: video t + 0.5 s
        p, yaw = _truth(t_s)
        assert np.linalg.norm(f.pose[0] - p) < 0.05  # interpolated between 20 Hz fixes (1e-7 deg quantisation)
        assert fr.euler_from_quat(f.pose[1])[2] == pytest.approx(yaw, abs=1e-3)
    assert (frames[1].t_ns - frames[0].t_ns) == pytest.approx(100_000_000, abs=1_000_000)
    assert (frames[0].t_ns - T0_US * 1000) == pytest.approx(500_000_000, abs=1_000_000)


def test_bad_logs(tmp_path):
    (tmp_path / "x.tlog").write_bytes(os.urandom(64))
    with pytest.raises(UserError, match="x.tlog"):
        read_tlog(tmp_path / "x.tlog")
    write_video(tmp_path / "f.avi", n=3)
    with pytest.raises(UserError, match="unknown log type"):
        import_video(tmp_path / "f.avi", tmp_path / "f.csv", tmp_path / "r.mcap")


def _ulog_msg(kind, payload):
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def write_ulog(path, seconds=2.0, rate_hz=10):
    """A minimal PX4 ULog (header, flag bits, formats, subscriptions, data) per the ULog file format."""
    out = b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0)
    out += _ulog_msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    out += _ulog_msg("F", b"vehicle_global_position:uint64_t timestamp;double lat;double lon;float alt;")
    out += _ulog_msg("F", b"vehicle_attitude:uint64_t timestamp;float[4] q;")
    out += _ulog_msg("A", struct.pack("<BH", 0, 0) + b"vehicle_global_position")
    out += _ulog_msg("A", struct.pack("<BH", 0, 1) + b"vehicle_attitude")
    for k in range(int(seconds * rate_hz) + 1):
        t = k / rate_hz
        p, yaw = _truth(t)
        lat, lon, alt = fr.ned_to_geodetic(*p, HOME)
        ts = 1_000_000 + int(t * 1e6)
        out += _ulog_msg("D", struct.pack("<HQddf", 0, ts, lat, lon, alt))
        q = fr.quat_from_euler(0, 0, yaw)
        out += _ulog_msg("D", struct.pack("<HQ4f", 1, ts, *q))
    path.write_bytes(out)


def test_video_with_ulog(tmp_path):
    write_ulog(tmp_path / "f.ulg")
    log = read_ulog(tmp_path / "f.ulg")
    assert len(log.fixes) == 21 and len(log.attitudes) == 21
    write_video(tmp_path / "f.avi", n=10, fps=10.0)
    counts = import_video(tmp_path / "f.avi", tmp_path / "f.ulg", tmp_path / "r.mcap", time_offset_s=1.0)
    assert counts["frames"] == 10 and counts["frames_with_pose"] == 10
    f = list(RecordReader(tmp_path / "r.mcap").frames())[3]
    p, _ = _truth((f.t_ns - 1_000_000_000) / 1e9)  # log starts at 0, first fix at 1 s, video at 1 s
    p[2] = 0.0  # no home_position logged: home is the first fix (20 m up)
    assert np.linalg.norm(f.pose[0] - p) < 0.05


def write_kitti(root, n=4):
    """A tiny KITTI raw layout: 2011_09_26/{calib_*.txt, 2011_09_26_drive_0001_sync/{image_02,oxts,velodyne_points}}."""
    date = root / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_sync"
    w, h, f = 80, 24, 40.0
    (date).mkdir(parents=True)
    (date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\n"
        f"S_rect_02: {w}.0 {h}.0\nR_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: {f} 0 {w / 2} 0 0 {f} {h / 2} 0 0 0 1 0\n"
    )
    # velodyne: x fwd, y left, z up -> camera: x right, y down, z fwd; camera 0.3 m above nothing else.
    (date / "calib_velo_to_cam.txt").write_text("R: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")
    (date / "calib_imu_to_velo.txt").write_text("R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n")
    for sub in ("image_02/data", "oxts/data", "velodyne_points/data"):
        (drive / sub).mkdir(parents=True)
    stamps = [f"2011-09-26 13:02:25.{100_000_000 * k + 5:09d}" for k in range(n)]
    for k in range(n):
        cv2.imwrite(str(drive / "image_02/data" / f"{k:010d}.png"), np.full((h, w, 3), 40 * k, np.uint8))
        lat, lon, alt = fr.ned_to_geodetic(1.0 * k, 0.0, 0.0, HOME)  # 10 m/s north
        oxts = [lat, lon, alt, 0.0, 0.0, np.pi / 2] + [10.0, 0, 0, 0, 0] + [0.0] * 19  # yaw pi/2: facing north
        (drive / "oxts/data" / f"{k:010d}.txt").write_text(" ".join(f"{v:.10f}" for v in oxts))
        pts = np.array([[10.0, 0.0, 0.0, 1.0], [20.0, 2.0, 1.0, 1.0], [-5.0, 0, 0, 1]], np.float32)  # last is behind
        pts.tofile(drive / "velodyne_points/data" / f"{k:010d}.bin")
    for sub in ("image_02", "oxts"):
        (drive / sub / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    return drive


def test_kitti_raw(tmp_path):
    drive = write_kitti(tmp_path)
    out = tmp_path / "kitti.mcap"
    counts = import_kitti(drive, out)
    assert counts == {"frames": 4, "frames_with_truth": 4}
    r = RecordReader(out)
    intr, mount = r.camera()
    assert (intr.width, intr.height, intr.fx) == (80, 24, 40.0)
    # camera looks forward: the mount is the forward optical frame
    np.testing.assert_allclose(mount.rotation_body_optical(), fr.R_BODY_OPTICAL_FORWARD, atol=1e-9)
    frames = list(r.frames())
    assert [round((f.t_ns - frames[0].t_ns) / 1e6) for f in frames] == [0, 100, 200, 300]
    np.testing.assert_allclose(frames[2].pose[0], [2.0, 0.0, 0.0], atol=1e-3)
    yaw = fr.euler_from_quat(frames[0].pose[1])[2]
    assert yaw == pytest.approx(0.0, abs=1e-9)  # OXTS yaw pi/2 (from east, CCW) is north
    d = frames[0].truth_depth
    assert np.isfinite(d).sum() == 2
    # the point 10 m straight ahead lands on the principal point (depth stored log16: within its error bound)
    assert d[12, 40] == pytest.approx(10.0, rel=DEPTH_MAX_REL_ERROR)
    assert np.nanmax(d) == pytest.approx(20.0, rel=DEPTH_MAX_REL_ERROR)


def test_not_a_kitti_folder(tmp_path):
    with pytest.raises(UserError, match="not a KITTI raw drive"):
        import_kitti(tmp_path, tmp_path / "o.mcap")


def test_tlog_positions_before_the_3d_fix_and_a_zero_home_are_not_used(tmp_path):
    """GPS_RAW_INT fix_type 1 for the first second (positions then are dropped), HOME_POSITION at 0°, 0° first."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    with open(tmp_path / "f.tlog", "wb") as f:

        def put(t_s, msg):
            f.write(struct.pack(">Q", T0_US + int(t_s * 1e6)) + msg.pack(mav))

        put(0.0, mav.home_position_encode(0, 0, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))
        for k in range(41):
            t = k / 20
            p, yaw = _truth(t)
            lat, lon, alt = (int(round(v)) for v in fr.ned_to_geodetic(*p, HOME) * [1e7, 1e7, 1e3])
            put(t, mav.gps_raw_int_encode(int(t * 1e6), 1 if t < 1.0 else 3, lat + 5000, lon, alt, 100, 100, 0, 0, 9))
            put(t, mav.global_position_int_encode(int(t * 1e3), lat, lon, alt, 20000, 0, 0, 0, 0))
            put(t, mav.attitude_encode(int(t * 1e3), 0.0, 0.0, yaw, 0, 0, 0))
            if k == 30:
                put(t, mav.home_position_encode(int(HOME.lat * 1e7), int(HOME.lon * 1e7), int(HOME.alt * 1e3), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))  # fmt: skip
    log = read_tlog(tmp_path / "f.tlog")
    assert log.stats["dropped_before_3d_fix"] == 20 and log.stats["home_position_zero"] == 1
    assert len(log.fixes) == 21 and (log.fixes[0][0] - log.start_ns) == 1_000_000_000
    assert log.home_source == "HOME_POSITION" and log.home.lat == pytest.approx(HOME.lat, abs=1e-7)
    assert log.first_3d_fix.lat == pytest.approx(fr.ned_to_geodetic(*_truth(1.0)[0], HOME)[0] + 5e-4, abs=1e-6)


def test_ulog_global_position_never_valid_falls_back_to_local_position():
    from flights.importers.logs import FlightLog, _ulog_positions

    t = np.arange(5, dtype=np.uint64) * 100_000
    data = {
        "vehicle_global_position": {
            "timestamp": t,
            "lat": np.full(5, np.nan),
            "lon": np.full(5, np.nan),
            "alt": np.full(5, np.nan),
        },
        "vehicle_local_position": {
            "timestamp": t,
            "x": np.arange(5.0),
            "y": np.zeros(5),
            "z": np.full(5, -10.0),
            "ref_lat": np.full(5, HOME.lat),
            "ref_lon": np.full(5, HOME.lon),
            "ref_alt": np.full(5, HOME.alt),
            "xy_global": np.array([0, 1, 1, 1, 1], np.int8),
            "z_global": np.array([0, 1, 1, 1, 1], np.int8),
        },
    }
    log = FlightLog("x.ulg", 0)
    _ulog_positions("x.ulg", data, log)
    assert log.stats["vehicle_global_position_invalid"] == 5 and log.stats["dropped_no_global_reference"] == 1
    assert len(log.fixes) == 4
    np.testing.assert_allclose(fr.geodetic_to_ned(*log.fixes[-1][1:], HOME), [4.0, 0.0, -10.0], atol=1e-6)
