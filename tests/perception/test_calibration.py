"""Calibration/training frames from a folder, a video and an MCAP record written with Foxglove's SDK."""

import cv2
import numpy as np
import pytest

from flights.common.errors import UserError
from perception.bench import synthetic_scene
from perception.calibration import calibration_images


def test_mcap_record_camera_frames(tmp_path):
    foxglove = pytest.importorskip("foxglove")
    from foxglove import channels as fc
    from foxglove import messages as fm

    path = tmp_path / "flight.mcap"
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(path, context=ctx)
    cam = fc.CompressedImageChannel("/camera/image", context=ctx)
    depth = fc.RawImageChannel("/depth/x", context=ctx)
    for i in range(5):
        img = synthetic_scene(64, 48, seed=i)
        ok, png = cv2.imencode(".png", img[:, :, ::-1])
        t = fm.Timestamp(sec=i, nsec=0)
        cam.log(
            fm.CompressedImage(timestamp=t, frame_id="camera", data=png.tobytes(), format="png"), log_time=i * 10**9
        )
        d = np.ones((48, 64), np.float32)
        depth.log(fm.RawImage(timestamp=t, width=64, height=48, encoding="32FC1", step=256, data=d.tobytes()), log_time=i * 10**9)  # fmt: skip
    writer.close()
    frames = calibration_images(path, limit=3)
    assert len(frames) == 3 and frames[0].shape == (48, 64, 3) and frames[0].dtype == np.uint8
    np.testing.assert_array_equal(frames[0], synthetic_scene(64, 48, seed=0))  # png is lossless, RGB order kept


def test_folder_and_video(tmp_path):
    for i in range(4):
        cv2.imwrite(str(tmp_path / f"{i}.png"), synthetic_scene(64, 48, seed=i)[:, :, ::-1])
    assert len(calibration_images(tmp_path)) == 4
    video = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for i in range(6):
        vw.write(synthetic_scene(64, 48, seed=i)[:, :, ::-1])
    vw.release()
    frames = calibration_images(video, limit=4)
    assert len(frames) == 4 and frames[0].shape == (48, 64, 3)


def test_nothing_usable_is_a_clear_error(tmp_path):
    with pytest.raises(UserError, match="no such file"):
        calibration_images(tmp_path / "missing")
    (tmp_path / "notes.txt").write_text("hi")
    with pytest.raises(UserError, match="found no camera images"):
        calibration_images(tmp_path)
