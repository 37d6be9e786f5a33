"""uavdepth import on real, public flight logs (tests/fixtures/logs, see its README): home, gaps, coverage.

Each video is synthetic (MJPG, a few tiny frames) and placed on the log's clock with --time-offset; the
numbers asserted are what these logs hold (measured once with pymavlink/pyulog, noted beside each).
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from flights.cli import main
from flights.common import frames as fr
from flights.common.errors import UserError
from flights.importers import import_video, read_tlog, read_ulog
from flights.importers.logs import _ULOG_TOPICS, FlightLog, _ulog_positions
from flights.importers.video import MAX_POSE_GAP_S, MIN_POSED_FRACTION
from flights.record import RecordReader

LOGS = Path(__file__).resolve().parents[1] / "fixtures" / "logs"
DRONEKIT = LOGS / "dronekit_flight_first300s.tlog"
PX4_GLOBAL = LOGS / "sample_px4_events.ulg"  # vehicle_global_position + a valid home_position
PX4_LOCAL_ONLY = LOGS / "sample_logging_tagged_and_default_params.ulg"  # no vehicle_global_position
PX4_NO_GPS = LOGS / "sample_appended_multiple.ulg"  # local position never has a global reference

# dronekit's flight.tlog (ArduCopter, Canberra): GPS_RAW_INT's first 3D fix, at 66.1 s after the log starts
FIRST_3D_FIX = fr.GeoPoint(-35.3623315, 149.1657479, 600.74)


def write_video(path, seconds, fps, size=(32, 24)):
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    for i in range(int(round(seconds * fps))):
        out.write(np.full((size[1], size[0], 3), i * 7 % 255, np.uint8))
    out.release()
    return path


def horizontal_m(a: fr.GeoPoint, b: fr.GeoPoint) -> float:
    return float(np.hypot(*fr.geodetic_to_ned(a.lat, a.lon, a.alt, b)[:2]))


def poses(path):
    r = RecordReader(path)
    return r, [f.pose[0] for f in r.frames() if f.pose is not None]


# ---------------------------------------------------------------------------
# .tlog: dronekit's flight_replay log, first 300 s
# ---------------------------------------------------------------------------


def test_dronekit_tlog_home_is_the_first_real_fix_not_the_zeros_before_it():
    log = read_tlog(DRONEKIT)
    # 149 GLOBAL_POSITION_INT at lat = lon = 0 before the fix (the old importer took its home from the first: 0°, 0°)
    assert log.stats["position_messages"] == 765
    assert log.stats["dropped_zero_lat_lon"] == 149
    # 266 more report ArduPilot's altitude above its boot point (1.2 m "AMSL") until its origin is set at
    # 150.4 s, and again for 6 s after the reboot at 235.8 s
    assert log.stats["dropped_altitude_unreferenced"] == 266
    assert len(log.fixes) == 350
    assert log.first_3d_fix == pytest.approx(FIRST_3D_FIX)
    assert log.home_source == "first GLOBAL_POSITION_INT after a 3D GPS fix"
    assert horizontal_m(log.home, FIRST_3D_FIX) < 3.0  # measured 1.93 m
    assert log.home.lat == pytest.approx(-35.3623267, abs=1e-7) and log.home.lon == pytest.approx(149.1657275, abs=1e-7)
    assert log.home.alt == pytest.approx(589.75, abs=0.01)  # the estimator's; the GPS said 600.74 m
    assert log.span_s() == pytest.approx((150.354, 299.909), abs=1e-3)
    ned = fr.geodetic_to_ned(*np.array([f[1:] for f in log.fixes]).T, log.home)
    assert np.abs(ned).max() < 3.0  # on the ground, not armed, for these 300 s (measured 1.5 m at most)


def test_dronekit_video_across_the_reboot_gap_warns_and_counts(tmp_path, capsys):
    # 40 s at 2 fps from 220 s: the positions stop at 235.64 s (the autopilot reboots) and resume, with a
    # referenced altitude, at 260.65 s; the 25 s between is one gap, far over MAX_POSE_GAP_S.
    video = write_video(tmp_path / "v.avi", seconds=40, fps=2)
    out = tmp_path / "r.mcap"
    counts = import_video(video, DRONEKIT, out, time_offset_s=220.0)
    assert counts == {"frames": 80, "frames_with_pose": 32, "frames_in_gaps": 48, "frames_outside_log": 0,
                      "frames_without_attitude": 0}  # fmt: skip
    err = capsys.readouterr().err
    assert "warning:" in err and "only 32 of 80 frames (40 %) get a pose" in err
    assert f"48 in gaps of more than {MAX_POSE_GAP_S:g} s" in err
    r, ps = poses(out)
    assert len(ps) == 32
    assert max(np.linalg.norm(p) for p in ps) < 3.0  # metres from home, not 11,000 km
    meta = r.metadata["import"]
    assert json.loads(meta["frames_in_gaps"]) == 48 and json.loads(meta["frames_with_pose"]) == 32
    assert json.loads(meta["max_pose_gap_s"]) == MAX_POSE_GAP_S
    assert json.loads(meta["home"])[:2] == pytest.approx([-35.3623267, 149.1657275], abs=1e-7)
    assert meta["warning"].startswith("only 32 of 80 frames")  # a string is stored as it is
    assert not (tmp_path / "r.mcap.importing").exists()


def test_dronekit_too_few_poses_is_refused_through_the_cli(tmp_path, capsys):
    # 20 s from 235 s: two frames before the reboot, 38 in the gap -> 5 %, under the 10 % floor
    video = write_video(tmp_path / "v.avi", seconds=20, fps=2)
    out = tmp_path / "r.mcap"
    code = main(["import", str(video), "--log", str(DRONEKIT), "--out", str(out), "--time-offset", "235"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "only 2 of 40 frames (5 %) get a pose, below the 10 % floor" in err
    assert "38 in gaps of more than 1.5 s" in err and "check --time-offset" in err
    assert MIN_POSED_FRACTION == 0.10
    assert not out.exists() and not (tmp_path / "r.mcap.importing").exists()


def test_dronekit_time_offset_past_the_log_is_an_error(tmp_path):
    video = write_video(tmp_path / "v.avi", seconds=2, fps=2)
    with pytest.raises(UserError) as err:
        import_video(video, DRONEKIT, tmp_path / "r.mcap", time_offset_s=5000)
    msg = str(err.value)
    assert "--time-offset 5000 s leaves no frame with a pose" in msg
    assert "the video spans 5000.0–5001.5 s on the log's clock, the log's positions 150.4–299.9 s" in msg
    assert not (tmp_path / "r.mcap").exists()


def test_tlog_where_the_gps_never_fixes_is_refused(tmp_path):
    # the log's first 60 s: only the zeros a GPS sends before its fix
    import struct

    raw = DRONEKIT.read_bytes()
    t0 = struct.unpack(">Q", raw[:8])[0]
    cut, i = bytearray(), 0
    while i < len(raw):
        t = struct.unpack(">Q", raw[i : i + 8])[0]
        n = 8 + (6 + raw[i + 9] + 2 if raw[i + 8] == 0xFE else 10 + raw[i + 9] + 2 + (13 if raw[i + 10] & 1 else 0))
        if t - t0 > 60e6:
            break
        cut += raw[i : i + n]
        i += n
    (tmp_path / "nofix.tlog").write_bytes(bytes(cut))
    with pytest.raises(UserError, match=r"none of its \d+ GLOBAL_POSITION_INT messages is a position \(\d+ zero lat lon\)"):  # fmt: skip
        read_tlog(tmp_path / "nofix.tlog")


# ---------------------------------------------------------------------------
# ULog: pyulog's test logs (PX4 SITL at Zürich, 47.3977 N 8.5456 E)
# ---------------------------------------------------------------------------


def test_px4_global_position_and_home(tmp_path, capsys):
    log = read_ulog(PX4_GLOBAL)
    assert log.stats["position_source"] == "vehicle_global_position" and len(log.fixes) == 109
    assert log.home_source == "home_position"
    assert (log.home.lat, log.home.lon) == pytest.approx((47.3977418, 8.545594), abs=1e-7)
    assert log.span_s() == pytest.approx((9.708, 31.108), abs=1e-3)
    video = write_video(tmp_path / "v.avi", seconds=20, fps=2)
    code = main(["import", str(video), "--log", str(PX4_GLOBAL), "--out", str(tmp_path / "r.mcap"), "--time-offset", "10"])  # fmt: skip
    out = capsys.readouterr()
    assert code == 0 and "warning" not in out.err
    assert "imported 40 frames" in out.out and "frames_with_pose=40, frames_in_gaps=0" in out.out
    _, ps = poses(tmp_path / "r.mcap")
    assert max(np.linalg.norm(p) for p in ps) < 3.0  # a hop of 2.1 m up at most


def test_px4_local_position_agrees_with_global_position():
    """The same log read through vehicle_local_position + its reference lands within 0.5 m of vehicle_global_position."""
    from pyulog import ULog

    ulog = ULog(str(PX4_GLOBAL), _ULOG_TOPICS)
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    glob = FlightLog("g", 0)
    _ulog_positions(PX4_GLOBAL, data, glob)
    del data["vehicle_global_position"]
    loc = FlightLog("l", 0)
    _ulog_positions(PX4_GLOBAL, data, loc)
    assert loc.stats["position_source"].startswith("vehicle_local_position") and len(loc.fixes) == 215
    lt = np.array([f[0] for f in loc.fixes])
    home = fr.GeoPoint(*glob.fixes[0][1:])
    worst = 0.0
    for t, *geo in glob.fixes:
        k = int(np.argmin(np.abs(lt - t)))
        if abs(lt[k] - t) < 5_000_000:  # published together (within 5 ms)
            d = fr.geodetic_to_ned(*geo, home) - fr.geodetic_to_ned(*loc.fixes[k][1:], home)
            worst = max(worst, float(np.linalg.norm(d)))
    assert worst < 0.5


def test_px4_without_global_position_uses_local_position_and_its_reference(tmp_path):
    log = read_ulog(PX4_LOCAL_ONLY)
    # 1138 of 1268 samples before the estimator had a global reference; its home_position is lat = lon = 0
    assert log.stats["dropped_no_global_reference"] == 1138 and len(log.fixes) == 130
    assert log.stats["home_position_invalid"] == 1
    assert log.home_source == "first vehicle_local_position sample"
    assert (log.home.lat, log.home.lon) == pytest.approx((47.3977419, 8.5455937), abs=1e-6)  # its ref_lat/ref_lon
    assert log.home.alt == pytest.approx(488.0, abs=0.1)
    assert log.span_s() == pytest.approx((9.732, 10.764), abs=1e-3)
    video = write_video(tmp_path / "v.avi", seconds=1, fps=10)
    counts = import_video(video, PX4_LOCAL_ONLY, tmp_path / "r.mcap", time_offset_s=9.75)
    assert counts["frames"] == 10 and counts["frames_with_pose"] == 10
    _, ps = poses(tmp_path / "r.mcap")
    assert max(np.linalg.norm(p) for p in ps) < 0.05  # sitting still on the ground


def test_px4_time_offset_that_misses_the_log_is_an_error(tmp_path):
    video = write_video(tmp_path / "v.avi", seconds=1, fps=10)
    with pytest.raises(UserError) as err:
        import_video(video, PX4_LOCAL_ONLY, tmp_path / "r.mcap", time_offset_s=0.0)
    msg = str(err.value)
    assert "--time-offset 0 s leaves no frame with a pose" in msg
    assert "the video spans 0.0–0.9 s on the log's clock, the log's positions 9.7–10.8 s" in msg
    assert not (tmp_path / "r.mcap").exists()


def test_px4_log_without_any_global_reference_is_refused():
    with pytest.raises(UserError, match="none of the 95 vehicle_local_position samples has a global reference"):
        read_ulog(PX4_NO_GPS)
