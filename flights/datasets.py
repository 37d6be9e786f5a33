"""Training data sources: flight records, image folders and KITTI raw, decoded once into a frame cache.

``build_cache(sources, size, poses=...)`` reads every source into one
:class:`perception.data.FrameCache` (one sequence per record, folder or drive)
under ``cache_dir``, keyed by the sources' paths, sizes and modification
times and the training size: a second run with the same data opens the cache
and decodes nothing.

* a flight record (``.mcap``, or a folder searched for ``*.mcap``): frames,
  intrinsics and the camera mount from its metadata; the camera pose of each
  frame from the sim's truth pose when the record has it, else the recorded
  (telemetry) pose, composed with the mount; truth depth where rendered;
* an image folder: frames in name order, intrinsics from ``intrinsics``
  (fx, fy, cx, cy in pixels of the images), no poses;
* KITTI raw (a folder holding ``YYYY_MM_DD/..._sync`` drives), with an Eigen
  split file (``2011_09_26/2011_09_26_drive_0001_sync 123 l`` per line): the
  listed left-camera frames and their neighbours, K from ``P_rect_02``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from flights.common import frames as fr
from flights.common.errors import UserError
from perception.data import CacheWriter, FrameCache

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


def default_cache_dir() -> Path:
    return Path(os.environ.get("UAVDEPTH_TRAIN_CACHE") or Path.home() / ".cache" / "uavdepth" / "train")


def expand_sources(sources) -> list[Path]:
    """Records, folders of records, image folders and KITTI roots, each checked to exist."""
    out = []
    for s in sources:
        p = Path(s)
        if not p.exists():
            raise UserError(f"--data {p}: no such file or folder")
        if p.is_dir() and not _is_kitti_root(p) and not _images_in(p):
            records = sorted(p.rglob("*.mcap"))
            if not records:
                raise UserError(f"--data {p}: holds no .mcap records, images or KITTI drives")
            out += records
        else:
            out.append(p)
    return out


def _images_in(p: Path) -> list[Path]:
    return sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)


def _is_kitti_root(p: Path) -> bool:
    return any(p.glob("*/calib_cam_to_cam.txt"))


def _key(paths: list[Path], size, extra: dict) -> str:
    parts = []
    for p in paths:
        st = p.stat()
        parts.append(f"{p.resolve()}:{st.st_size}:{st.st_mtime_ns}")
    text = json.dumps({"paths": parts, "size": list(size), **extra}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def build_cache(
    sources,
    size: tuple[int, int],
    cache_dir: str | Path | None = None,
    intrinsics: tuple[float, float, float, float] | None = None,
    split: str | Path | None = None,
    log=print,
) -> FrameCache:
    """One frame cache for all ``sources`` at ``size`` (width, height); reused when nothing changed."""
    paths = expand_sources(sources)
    extra = {"intrinsics": intrinsics, "split": str(split) if split else None}
    root = Path(cache_dir or default_cache_dir()) / _key(paths, size, extra)
    if (root / "meta.json").exists():
        return FrameCache.open(root)
    kinds = [_kind(p) for p in paths]
    if "folder" in kinds and intrinsics is None:
        raise UserError("--data: an image folder needs --intrinsics fx,fy,cx,cy (pixels of its images)")
    sizes = [_inspect(p, k, split) for p, k in zip(paths, kinds)]
    capacity = sum(n for n, _ in sizes)
    with_truth = any(truth for _, truth in sizes)
    writer = CacheWriter(root.with_name(root.name + ".part"), size, capacity, with_truth)
    seq = 0
    for p, kind in zip(paths, kinds):
        log(f"decoding {p} ({kind})")
        if kind == "record":
            _add_record(writer, p, seq)
            seq += 1
        elif kind == "folder":
            _add_folder(writer, p, seq, intrinsics)
            seq += 1
        else:
            seq = _add_kitti(writer, p, seq, split)
    cache = writer.close([str(p) for p in paths])
    tmp = cache.root
    del cache
    if root.exists():  # another run finished the same cache meanwhile
        import shutil

        shutil.rmtree(tmp)
    else:
        tmp.rename(root)
    return FrameCache.open(root)


def _kind(p: Path) -> str:
    if p.is_file():
        if p.suffix.lower() != ".mcap":
            raise UserError(f"--data {p}: expected a .mcap record, an image folder or a KITTI raw folder")
        return "record"
    return "kitti" if _is_kitti_root(p) else "folder"


def _inspect(p: Path, kind: str, split) -> tuple[int, bool]:
    """(frames, has truth depth) of one source, reading a record's index once."""
    if kind == "record":
        from flights.record import RecordReader

        reader = RecordReader(p)
        return reader.frame_count, reader.has_truth
    if kind == "folder":
        return len(_images_in(p)), False
    return len(_kitti_frames(p, split)), False


def _pose_matrix(position, q) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = fr.quat_to_rotmat(q)
    T[:3, 3] = position
    return T


def _add_record(writer: CacheWriter, path: Path, seq: int) -> None:
    from flights.record import RecordReader

    reader = RecordReader(path)
    reader.require_frames("train on")
    intr, mount = reader.camera()
    if intr is None:
        raise UserError(f"{path}: has no camera calibration; training needs the intrinsics")
    mount = mount or fr.CameraMount()
    K = fr.intrinsics_matrix(intr.fx, intr.fy, intr.cx, intr.cy)
    for f in reader.frames(models=[], truth=reader.has_truth):
        pose = f.truth_pose or f.pose
        T = None
        if pose is not None:
            T = _pose_matrix(*fr.camera_pose_ned(pose[0], pose[1], mount))
        writer.add(f.image, K, seq, f.t_ns, T, f.truth_depth)


def _add_folder(writer: CacheWriter, path: Path, seq: int, intrinsics) -> None:
    import cv2

    K = fr.intrinsics_matrix(*intrinsics)
    for k, f in enumerate(_images_in(path)):
        bgr = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if bgr is None:
            raise UserError(f"{f}: not a readable image")
        writer.add(bgr[:, :, ::-1], K, seq, k)


def _kitti_frames(root: Path, split) -> list[tuple[Path, int]]:
    """(drive folder, frame index) of every frame the split needs: each listed frame and its two neighbours."""
    if split is None:
        return [(d, int(f.stem)) for d in sorted(root.glob("*/*_sync")) for f in sorted((d / "image_02" / "data").glob("*.png"))]  # fmt: skip
    wanted = set()
    for n, line in enumerate(Path(split).read_text().splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split()
        try:
            drive, index = parts[0], int(parts[1])
        except (IndexError, ValueError):
            raise UserError(f"{split}:{n}: expected 'DATE/DRIVE FRAME [l|r]', got {line!r}") from None
        if not (root / drive).is_dir():
            raise UserError(f"{split}:{n}: drive {drive} is not under {root}")
        for i in (index - 1, index, index + 1):
            if (root / drive / "image_02" / "data" / f"{i:010d}.png").exists():
                wanted.add((root / drive, i))
    return sorted(wanted)


def _add_kitti(writer: CacheWriter, root: Path, seq: int, split) -> int:
    import cv2

    from flights.kitti import read_camera_calib

    last_drive = None
    for drive, i in _kitti_frames(root, split):
        if drive != last_drive:
            calib = read_camera_calib(drive.parent, cam=2)
            K = calib.P[:, :3]
            if last_drive is not None:
                seq += 1
            last_drive = drive
        bgr = cv2.imread(str(drive / "image_02" / "data" / f"{i:010d}.png"), cv2.IMREAD_COLOR)
        if bgr is None:
            raise UserError(f"{drive}: frame {i} is not a readable image")
        writer.add(bgr[:, :, ::-1], K, seq, i)
    return seq + 1
