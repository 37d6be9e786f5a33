"""Camera calibration: ``uavdepth calibrate VIDEO|FOLDER --board 9x6 --square 0.025``, and reading calibration files.

Calibration is OpenCV's checkerboard method (``findChessboardCorners`` + ``cornerSubPix`` on every
``--every``-th frame, then ``calibrateCamera`` on at most ``--max-views`` views spread over the source), with
its RMS reprojection error reported.  It writes an OpenCV ``FileStorage`` YAML (``camera_matrix``,
``distortion_coefficients``, ``image_width``/``height``: what OpenCV's own calibration sample writes) or,
with ``--format ros``, a ROS ``camera_info`` YAML (what ``camera_calibration`` writes).  A flight spec
takes either as ``camera.calibration: FILE``: :func:`read_calibration` tells them apart and scales the
intrinsics to the camera's size.

``--board`` counts *inner* corners, as OpenCV does: a board of 10 x 7 squares is 9x6.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from flights.common.errors import UserError
from flights.common.sizes import parse_wxh
from flights.common.types import Intrinsics

MIN_VIEWS = 5  # fewer views than this do not constrain the distortion terms
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class Calibration:
    intrinsics: Intrinsics  # with distortion (k1, k2, p1, p2, k3)
    rms_px: float  # RMS reprojection error over every corner of every view used
    views_used: int
    frames_seen: int
    frames_with_board: int


def parse_board(text: str) -> tuple[int, int]:
    try:
        cols, rows = parse_wxh(text, "--board")
    except UserError:
        cols = rows = 0
    if cols < 2 or rows < 2:
        raise UserError(f"--board {text!r}: expected inner corners COLSxROWS, e.g. 9x6 for a 10 x 7-square board")
    return cols, rows


def _frames(source: Path, every: int):
    """(index, grey image) of every ``every``-th frame of a video file or an image folder."""
    import cv2

    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise UserError(f"{source}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
        for i, f in enumerate(files[::every]):
            img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise UserError(f"{f}: not an image OpenCV can read")
            yield i * every, img
        return
    if not source.exists():
        raise UserError(f"{source}: no such video file or folder")
    cap = cv2.VideoCapture(str(source))
    if not cap.isOpened():
        raise UserError(f"{source}: not a video OpenCV can open (or a folder of images)")
    try:
        i = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            if i % every == 0:
                yield i, cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            i += 1
    finally:
        cap.release()


def calibrate(source: str | Path, board: tuple[int, int], square_m: float, every: int = 1, max_views: int = 40,
              free_k3: bool = False) -> Calibration:  # fmt: skip
    """Find the board in the frames of ``source`` and calibrate (see the module docstring)."""
    import cv2

    if not (math.isfinite(square_m) and square_m > 0):
        raise UserError(f"--square {square_m}: the side of one square in metres, e.g. 0.025")
    cols, rows = board
    obj = np.zeros((cols * rows, 3), np.float32)
    obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    views, size, seen = [], None, 0
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    for _, grey in _frames(Path(source), every):
        seen += 1
        if size is None:
            size = grey.shape[::-1]
        elif grey.shape[::-1] != size:
            raise UserError(f"{source}: frames of different sizes ({size[0]}x{size[1]}, then "
                            f"{grey.shape[1]}x{grey.shape[0]}): calibrate one camera mode at a time")  # fmt: skip
        found, corners = cv2.findChessboardCorners(
            grey, (cols, rows), cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if found:
            views.append(cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria))
    if len(views) < MIN_VIEWS:
        raise UserError(
            f"{source}: the {cols}x{rows} board was found in {len(views)} of {seen} frames, fewer than the "
            f"{MIN_VIEWS} views calibration needs — check --board counts inner corners (a board of 10 x 7 squares "
            "is 9x6), that the whole board is in view, and move it through the image between frames"
        )
    picked = [views[int(i)] for i in np.linspace(0, len(views) - 1, min(max_views, len(views)))]
    # k3 stays 0 unless asked for: with the views a hand-held board gives, it trades off against k1/k2 and the
    # principal point (OpenCV's advice for lenses that are not fisheyes)
    flags = 0 if free_k3 else cv2.CALIB_FIX_K3
    rms, K, dist, _, _ = cv2.calibrateCamera([obj] * len(picked), picked, size, None, None, flags=flags)
    d = tuple(float(v) for v in np.ravel(dist)[:5]) + (0.0,) * max(0, 5 - np.size(dist))
    intr = Intrinsics(size[0], size[1], float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), d)
    return Calibration(intr, float(rms), len(picked), seen, len(views))


def write_calibration(cal: Calibration, path: str | Path, fmt: str = "opencv", camera_name: str = "camera") -> Path:
    """Write ``cal`` as an OpenCV FileStorage YAML or a ROS camera_info YAML."""
    import cv2

    path = Path(path)
    i = cal.intrinsics
    K = i.K.astype(np.float64)
    D = np.array(i.distortion, np.float64).reshape(1, -1)
    if fmt == "ros":
        P = np.hstack([K, np.zeros((3, 1))])
        doc = {
            "image_width": i.width, "image_height": i.height, "camera_name": camera_name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": K.ravel().tolist()},
            "distortion_model": "plumb_bob",
            "distortion_coefficients": {"rows": 1, "cols": D.size, "data": D.ravel().tolist()},
            "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
            "projection_matrix": {"rows": 3, "cols": 4, "data": P.ravel().tolist()},
            "reprojection_error_px": cal.rms_px,
        }  # fmt: skip
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        return path
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise UserError(f"{path}: cannot write the calibration here")
    fs.write("image_width", i.width)
    fs.write("image_height", i.height)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", D)
    fs.write("avg_reprojection_error", cal.rms_px)
    fs.write("views", cal.views_used)
    fs.release()
    return path


def read_calibration(path: str | Path, width: int | None = None, height: int | None = None) -> Intrinsics:
    """Intrinsics (with distortion) from an OpenCV FileStorage YAML or a ROS camera_info YAML.

    With ``width``/``height``, scaled to that image size (a camera run at half the calibrated resolution has
    half the focal length in pixels); an aspect ratio that differs is refused, since that is a crop.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"camera.calibration {path}: no such file")
    text = path.read_text(errors="replace")
    try:
        if text.startswith("%YAML"):  # OpenCV FileStorage
            K, D, w, h = _read_opencv(path)
        else:
            K, D, w, h = _read_ros(yaml.safe_load(text))
    except (KeyError, TypeError, ValueError, yaml.YAMLError) as exc:
        raise UserError(f"camera.calibration {path}: not an OpenCV or ROS camera_info calibration ({exc})") from None
    if not (np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0 and w > 0 and h > 0):
        raise UserError(f"camera.calibration {path}: its camera matrix or image size is not usable")
    d = tuple(float(v) for v in D[:5]) + (0.0,) * max(0, 5 - len(D))
    intr = Intrinsics(int(w), int(h), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), d)
    if width is None or height is None or (width, height) == (intr.width, intr.height):
        return intr
    if abs(width / height - intr.width / intr.height) > 0.01:
        raise UserError(f"camera.calibration {path}: calibrated at {intr.width}x{intr.height}, the camera runs at "
                        f"{width}x{height} — another aspect ratio is a crop; calibrate at this size")  # fmt: skip
    sx, sy = width / intr.width, height / intr.height
    # pixel centres at integer coordinates: a scale maps x -> (x + 0.5) * s - 0.5
    return Intrinsics(
        width, height, intr.fx * sx, intr.fy * sy, (intr.cx + 0.5) * sx - 0.5, (intr.cy + 0.5) * sy - 0.5, d
    )


def _read_opencv(path: Path):
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        K = fs.getNode("camera_matrix").mat()
        D = fs.getNode("distortion_coefficients").mat()
        w, h = fs.getNode("image_width").real(), fs.getNode("image_height").real()
    finally:
        fs.release()
    if K is None or K.shape != (3, 3):
        raise ValueError("no 3x3 camera_matrix")
    return K, (np.ravel(D) if D is not None else np.zeros(5)), w, h


def _read_ros(doc: dict):
    K = np.array(doc["camera_matrix"]["data"], float).reshape(3, 3)
    D = np.array((doc.get("distortion_coefficients") or {}).get("data") or [0.0] * 5, float)
    return K, D, doc["image_width"], doc["image_height"]
