"""A video file placed on a flight log's clock, written as a record.

Frame *k* at video time t_v (from the container) is placed at
``log_start + time_offset + t_v`` on the log's clock; ``--time-offset`` moves
the video against the log (find it from a visible event such as take-off).

A frame's pose is interpolated between the log's positions (and attitudes)
that bracket it, never across more than :data:`MAX_POSE_GAP_S`; each frame is
counted as posed, in a gap, outside the log's positions, or without attitude,
and the counts go into the record's ``import`` metadata.  Under
:data:`WARN_POSED_FRACTION` posed frames the import warns; under
:data:`MIN_POSED_FRACTION` (a time offset that poses no frame included) it
is refused, and nothing is left at ``--out``: the record is written beside
it (``<out>.importing``) and renamed only when the import succeeds.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from flights.common import frames as fr
from flights.common.errors import UserError
from flights.common.types import Intrinsics
from flights.importers.header import write_header as _write_header
from flights.importers.logs import read_log
from flights.poses import PoseBuffer
from flights.record import FRAME_BODY, FRAME_CAMERA, FRAME_WORLD, RecordWriter

MAX_POSE_GAP_S = 1.5
"""Positions further apart than this are not interpolated between: a frame in
such a gap has no pose (counted as ``frames_in_gaps``).  Telemetry radios
stream GLOBAL_POSITION_INT at 2–4 Hz and drop one or two now and then
(0.8–1.2 s intervals in dronekit's flight.tlog); longer is a lost link or a
reboot (18.8 s there), across which a straight line is a guess."""

MIN_POSED_FRACTION = 0.10
"""An import whose frames get poses below this fraction is refused (UserError, exit 2)."""

WARN_POSED_FRACTION = 0.5
"""Below this fraction (and above :data:`MIN_POSED_FRACTION`) the import warns."""


def _classify(log, positions: PoseBuffer, attitudes: PoseBuffer, t: int) -> tuple[str, object, object]:
    """(``posed`` | ``outside_log`` | ``in_gap`` | ``without_attitude``, position, attitude) of a frame at ``t``."""
    if t < log.fixes[0][0] or t > log.fixes[-1][0]:
        return "outside_log", None, None
    p = positions.at(t)
    if p is None:
        return "in_gaps", None, None
    a = attitudes.at(t)
    if a is None:
        return "without_attitude", p, None
    return "posed", p, a


def _coverage_problem(log, counts: dict, frame_span_ns: list[int], time_offset_s: float) -> tuple[str, bool] | None:
    """(message, fatal) when too few frames got a pose; None when enough did."""
    n, posed = counts["frames"], counts["frames_with_pose"]
    if n == 0 or posed >= WARN_POSED_FRACTION * n:
        return None
    lo, hi = log.span_s()
    v0, v1 = ((t - log.start_ns) / 1e9 for t in frame_span_ns)
    where = f"the video spans {v0:.1f}–{v1:.1f} s on the log's clock, the log's positions {lo:.1f}–{hi:.1f} s"
    if posed == 0 and counts["frames_in_gaps"] == 0:
        return (f"--time-offset {time_offset_s:g} s leaves no frame with a pose: {where} (seconds after the log's "
                f"start); choose an offset that puts the video inside the log", True)  # fmt: skip
    detail = (f"{counts['frames_in_gaps']} in gaps of more than {MAX_POSE_GAP_S:g} s between positions, "
              f"{counts['frames_outside_log']} outside the log's positions, "
              f"{counts['frames_without_attitude']} without attitude; {where}")  # fmt: skip
    share = f"{posed} of {n} frames ({100 * posed / n:.0f} %) get a pose"
    if posed < MIN_POSED_FRACTION * n:
        return f"only {share}, below the {100 * MIN_POSED_FRACTION:.0f} % floor: {detail}; check --time-offset", True
    return f"only {share}: {detail}", False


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

    out = Path(out)
    if out.exists():
        raise UserError(f"{out}: already exists; choose another --out or remove it")
    log = read_log(log_path) if log_path else None
    cam = OpenCVCamera(str(video), intrinsics, realtime=False)
    mount = mount or fr.CameraMount()
    intr = cam.intrinsics
    positions = PoseBuffer(horizon_s=1e9, max_gap_s=MAX_POSE_GAP_S)
    attitudes = PoseBuffer(horizon_s=1e9, max_gap_s=MAX_POSE_GAP_S)
    home = None
    if log is not None:
        home = log.home
        ned = fr.geodetic_to_ned(*np.array([f[1:] for f in log.fixes]).T, home)
        for (t, *_), p in zip(log.fixes, ned):
            positions.add(t, p, [1, 0, 0, 0])
        for t, q in log.attitudes:
            attitudes.add(t, [0, 0, 0], q)
    t_base = (log.start_ns if log else 0) + int(round(time_offset_s * 1e9))
    counts = {"frames": 0, "frames_with_pose": 0}
    if log is not None:
        counts.update(frames_in_gaps=0, frames_outside_log=0, frames_without_attitude=0)
    frame_span = [0, 0]
    problem = None
    # Written beside --out and renamed at the end: a refused import leaves nothing that looks like a record.
    partial = out.with_name(out.name + ".importing")
    w = RecordWriter(partial, overwrite=True, block_when_full=True)
    try:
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
                frame_span = [t, t] if counts["frames"] == 0 else [frame_span[0], t]
                w.log_image(t, frame.image)
                w.log_calibration(t, intr)
                counts["frames"] += 1
                if log is not None:
                    kind, p, a = _classify(log, positions, attitudes, t)
                    if kind == "posed":
                        w.log_pose(t, p.position_ned, a.q_ned_body)
                    counts["frames_with_pose" if kind == "posed" else f"frames_{kind}"] += 1
        except EndOfStream:
            pass
        finally:
            cam.close()
        if counts["frames"] == 0:
            raise UserError(f"{video}: no frames could be read from the video")
        if log is not None:
            problem = _coverage_problem(log, counts, frame_span, time_offset_s)
            if problem is not None and problem[1]:
                raise UserError(f"{video} + {log_path}: {problem[0]}")
            w.write_metadata("import", {
                **counts, "max_pose_gap_s": MAX_POSE_GAP_S,
                "home": [home.lat, home.lon, home.alt], "home_source": log.home_source,
                "first_3d_fix": None if log.first_3d_fix is None else [log.first_3d_fix.lat, log.first_3d_fix.lon, log.first_3d_fix.alt],
                "log_positions_s": list(log.span_s()),
                "video_s": [(t - log.start_ns) / 1e9 for t in frame_span],
                "log_position_samples": log.stats,
                "warning": None if problem is None else problem[0],
            })  # fmt: skip
        w.close()
        os.replace(partial, out)
    finally:
        try:
            w.close()  # a second close is a no-op; after a failure, what it says is secondary
        except Exception:
            pass
        partial.unlink(missing_ok=True)
    if problem is not None:
        print(f"warning: {video} + {log_path}: {problem[0]}", file=sys.stderr)
    return counts
