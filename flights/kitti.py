"""The KITTI raw layout: calibration files, Velodyne scans projected into a camera, and Eigen split files.

Shared by ``uavdepth import`` (a drive into a record) and ``uavdepth eval`` (the Eigen benchmark).

Layout: ``ROOT/DATE/{calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt}`` next to
``ROOT/DATE/DATE_drive_NNNN_sync/{image_02,image_03}/data/NNNNNNNNNN.png`` (or ``.jpg``, as
Monodepth2 converts them), ``velodyne_points/data/NNNNNNNNNN.bin`` (float32 x, y, z, reflectance)
and ``oxts/``.

Ground truth (the Eigen split's): every Velodyne point ahead of the car (x > 0.5 m) is projected
with ``P_rect_0c · R_rect_00 · T_cam0←velo`` into camera c (2 = left colour, 3 = right); its camera
z is the depth; where several points land on one pixel the nearest wins; nan elsewhere.  A point
at image coordinate u lands in pixel ``floor(u)`` (pixel k spans [k, k+1)); Monodepth2's
exporter uses ``round(u) - 1`` and keeps points from x >= 0, half a pixel up-left on average.

Split files (Monodepth2's ``splits/eigen/test_files.txt``): one frame a line,
``DATE/DATE_drive_NNNN_sync FRAME SIDE`` with side ``l`` (image_02) or ``r`` (image_03).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from flights.common.errors import UserError

IMAGE_SUFFIXES = (".png", ".jpg")
SPLIT_HELP = "expected 'DATE/DATE_drive_NNNN_sync FRAME l|r' (as Monodepth2's splits/eigen/test_files.txt)"


def read_calib(path: Path) -> dict[str, np.ndarray]:
    """A KITTI calibration file as ``{key: numbers}`` (non-numeric entries such as calib_time are skipped)."""
    if not path.is_file():
        raise UserError(f"KITTI: {path} is missing (the calibration files sit next to the drive folders)")
    out = {}
    for line in path.read_text().splitlines():
        key, _, value = line.partition(":")
        try:
            out[key.strip()] = np.array([float(v) for v in value.split()])
        except ValueError:
            continue
    return out


def rigid(R: np.ndarray, T: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R.reshape(3, 3), T.reshape(3)
    return M


@dataclass(frozen=True)
class CameraCalib:
    """One rectified camera of a KITTI date: projection, rectification, Velodyne extrinsics, image size."""

    P: np.ndarray  # 3x4 P_rect_0c
    R_rect: np.ndarray  # 4x4 R_rect_00
    T_cam0_velo: np.ndarray  # 4x4 Velodyne -> camera 0
    size: tuple[int, int] | None  # S_rect_0c (width, height)

    @property
    def P_velo(self) -> np.ndarray:
        """3x4: Velodyne points (homogeneous) -> this camera's pixels (times z)."""
        return self.P @ self.R_rect @ self.T_cam0_velo


def read_camera_calib(date_dir: Path, cam: int = 2) -> CameraCalib:
    cam_path, velo_path = date_dir / "calib_cam_to_cam.txt", date_dir / "calib_velo_to_cam.txt"
    cam_cal, velo_cal = read_calib(cam_path), read_calib(velo_path)
    try:
        P = cam_cal[f"P_rect_0{cam}"].reshape(3, 4)
        R_rect = np.eye(4)
        R_rect[:3, :3] = cam_cal["R_rect_00"].reshape(3, 3)
    except (KeyError, ValueError) as exc:
        raise UserError(f"KITTI: {cam_path} lacks a valid {exc} (need P_rect_0{cam} and R_rect_00)") from None
    try:
        T = rigid(velo_cal["R"], velo_cal["T"])
    except (KeyError, ValueError) as exc:
        raise UserError(f"KITTI: {velo_path} lacks a valid {exc} (need R and T)") from None
    size = cam_cal.get(f"S_rect_0{cam}")
    return CameraCalib(P, R_rect, T, None if size is None else (int(size[0]), int(size[1])))


@lru_cache(maxsize=16)
def _p_velo(date_dir: Path, cam: int) -> np.ndarray:
    return read_camera_calib(date_dir, cam).P_velo


def velodyne_depth(scan: Path, P_velo: np.ndarray, w: int, h: int) -> np.ndarray:
    """Project a Velodyne scan into the image: sparse z-depth (nearest point per pixel), nan elsewhere."""
    raw = np.fromfile(scan, dtype=np.float32)
    if raw.size % 4:
        raise UserError(f"{scan}: not a Velodyne scan (float32 x, y, z, reflectance records)")
    pts = raw.reshape(-1, 4)
    pts = pts[pts[:, 0] > 0.5]  # in front of the car
    hom = np.c_[pts[:, :3], np.ones(len(pts))]
    uvz = hom @ P_velo.T
    z = uvz[:, 2]
    ok = z > 0.1
    u = np.floor(uvz[ok, 0] / z[ok]).astype(int)
    v = np.floor(uvz[ok, 1] / z[ok]).astype(int)
    z = z[ok]
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v, z = u[inside], v[inside], z[inside]
    depth = np.full((h, w), np.inf, dtype=np.float64)
    np.minimum.at(depth, (v, u), z)
    depth[~np.isfinite(depth)] = np.nan
    return depth.astype(np.float32)


@dataclass(frozen=True)
class KittiFrame:
    """One evaluation frame: its image, its Velodyne scan, and the date folder holding the calibration."""

    image: Path
    scan: Path
    date_dir: Path
    cam: int = 2

    def load(self) -> tuple[np.ndarray, np.ndarray]:
        """(RGB uint8 image, sparse truth depth at the image's resolution)."""
        import cv2

        bgr = cv2.imread(str(self.image))
        if bgr is None:
            raise UserError(f"{self.image}: not a readable image")
        h, w = bgr.shape[:2]
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), velodyne_depth(self.scan, _p_velo(self.date_dir, self.cam), w, h)


def drive_folders(root: Path) -> list[Path]:
    """The ``*_sync`` drives of a KITTI root, of one date folder, or ``root`` itself if it is a drive."""
    if (root / "image_02" / "data").is_dir():
        return [root]
    pattern = "*_sync" if (root / "calib_cam_to_cam.txt").is_file() else "*/*_sync"
    return sorted(d for d in root.glob(pattern) if (d / "image_02" / "data").is_dir())


def _image(data_dir: Path, stem: str) -> Path | None:
    return next((p for s in IMAGE_SUFFIXES if (p := data_dir / (stem + s)).is_file()), None)


def find_frames(root: Path) -> list[KittiFrame]:
    """Every left-camera frame under ``root`` that has a Velodyne scan, in drive and frame order."""
    frames = []
    for drive in drive_folders(root):
        scans = drive / "velodyne_points" / "data"
        images = sorted(p for p in (drive / "image_02" / "data").iterdir() if p.suffix in IMAGE_SUFFIXES)
        for img in images:
            if (scans / (img.stem + ".bin")).is_file():
                frames.append(KittiFrame(img, scans / (img.stem + ".bin"), drive.parent))
    return frames


def read_split(path: Path, root: Path) -> list[KittiFrame]:
    """The frames a split file lists, relative to ``root``; a bad or dangling line is a UserError naming it."""
    if not path.is_file():
        raise UserError(f"--split {path}: no such file")
    frames = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        side = parts[2] if len(parts) == 3 else "l"
        if len(parts) not in (2, 3) or not parts[1].isdigit() or side not in ("l", "r"):
            raise UserError(f"--split {path}:{n}: {line.strip()!r} is not a split line; {SPLIT_HELP}")
        drive, cam, stem = root / parts[0], 2 if side == "l" else 3, f"{int(parts[1]):010d}"
        image = _image(drive / f"image_0{cam}" / "data", stem)
        scan = drive / "velodyne_points" / "data" / f"{stem}.bin"
        if image is None:
            raise UserError(f"--split {path}:{n}: no image {drive / f'image_0{cam}' / 'data' / stem}.png under {root}")
        if not scan.is_file():
            raise UserError(f"--split {path}:{n}: no Velodyne scan {scan}")
        frames.append(KittiFrame(image, scan, drive.parent, cam))
    if not frames:
        raise UserError(f"--split {path}: lists no frames; {SPLIT_HELP}")
    return frames


__all__ = [
    "CameraCalib",
    "KittiFrame",
    "drive_folders",
    "find_frames",
    "read_calib",
    "read_camera_calib",
    "read_split",
    "rigid",
    "velodyne_depth",
]
