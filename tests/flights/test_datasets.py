"""Training data sources: image folders and KITTI raw (with an Eigen split) into the frame cache, decoded once."""

import cv2
import numpy as np
import pytest

from flights.common.errors import UserError
from flights.datasets import build_cache
from perception.bench import synthetic_scene
from perception.data import select_triplets

W, H = 120, 40


def _frames(folder, n, ext=".png"):
    folder.mkdir(parents=True)
    base = synthetic_scene(W, H, seed=2)
    for i in range(n):
        cv2.imwrite(str(folder / f"{i:010d}{ext}"), np.roll(base, 3 * i, axis=1)[:, :, ::-1])
    return folder


def _kitti(root, n=6):
    date = root / "2011_09_26"
    _frames(date / "2011_09_26_drive_0002_sync" / "image_02" / "data", n)
    (date / "calib_cam_to_cam.txt").write_text(
        f"S_rect_02: {W}.0 {H}.0\nR_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: 60 0 {W / 2} 0 0 60 {H / 2} 0 0 0 1 0\n"
    )
    (date / "calib_velo_to_cam.txt").write_text("R: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")
    return root


def test_kitti_with_a_split_caches_the_listed_frames_and_their_neighbours(tmp_path):
    root = _kitti(tmp_path / "kitti")
    split = tmp_path / "train_files.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 2 l\n2011_09_26/2011_09_26_drive_0002_sync 4 l\n")
    cache = build_cache([root], (64, 32), tmp_path / "cache", split=split, log=lambda *_: None)
    assert len(cache) == 5 and list(cache.t_ns) == [1, 2, 3, 4, 5]  # frames 1..5, by index
    assert np.allclose(cache.K[0], [[60 * 64 / W, 0, 32], [0, 60 * 32 / H, 16], [0, 0, 1]])
    assert not cache.has_poses and cache.truth is None
    assert {tuple(t) for t in select_triplets(cache)} >= {(0, 1, 2), (2, 3, 4)}


def test_a_bad_split_line_names_the_file_and_line(tmp_path):
    root = _kitti(tmp_path / "kitti")
    split = tmp_path / "split.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 2 l\nnonsense\n")
    with pytest.raises(UserError, match=r"split.txt:2: expected 'DATE/DRIVE FRAME"):
        build_cache([root], (64, 32), tmp_path / "cache", split=split)
    split.write_text("2011_09_26/2011_09_26_drive_0099_sync 2 l\n")
    with pytest.raises(UserError, match="drive 2011_09_26/2011_09_26_drive_0099_sync is not under"):
        build_cache([root], (64, 32), tmp_path / "cache", split=split)


def test_an_image_folder_needs_intrinsics_and_is_decoded_once(tmp_path):
    folder = _frames(tmp_path / "frames", 5, ".jpg")
    with pytest.raises(UserError, match="--intrinsics"):
        build_cache([folder], (64, 32), tmp_path / "cache")
    said = []
    cache = build_cache([folder], (64, 32), tmp_path / "cache", intrinsics=(60, 60, 60, 20), log=said.append)
    assert len(cache) == 5 and len(said) == 1
    again = build_cache([folder], (64, 32), tmp_path / "cache", intrinsics=(60, 60, 60, 20), log=said.append)
    assert again.root == cache.root and len(said) == 1  # nothing decoded the second time
    other = build_cache([folder], (32, 16), tmp_path / "cache", intrinsics=(60, 60, 60, 20), log=said.append)
    assert other.root != cache.root and other.images.shape[1:3] == (16, 32)


def test_sources_that_are_not_data_are_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="holds no .mcap records, images or KITTI drives"):
        build_cache([tmp_path / "empty"], (64, 32), tmp_path / "cache")
    (tmp_path / "notes.txt").write_text("hi")
    with pytest.raises(UserError, match="expected a .mcap record"):
        build_cache([tmp_path / "notes.txt"], (64, 32), tmp_path / "cache")
