"""A video file placed on a flight log's clock, written as a record.

Frame *k* at video time t_v (from the container) is placed at
``log_start + time_offset + t_v`` on the log's clock; ``--time-offset`` moves
the video against the log (find it from a visible event such as take-off).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flights.common import frames as fr
from flights.common.errors import UserError
from flights.common.types import Intrinsics
from flights.importers.header import write_header as _write_header
from flights.importers.logs import read_log
from flights.poses import PoseBuffer
from flights.record import FRAME_BODY, FRAME_CAMERA, FRAME_WORLD, RecordWriter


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
