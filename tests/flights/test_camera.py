"""The OpenCV camera path, with a real video file standing in for a USB camera."""

import time

import cv2
import numpy as np
import pytest

from flights.camera import EndOfStream, OpenCVCamera, open_camera
from flights.common.errors import UserError
from flights.common.types import Intrinsics


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("cam") / "flight.avi"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (96, 64))
    assert out.isOpened()
    for i in range(30):
        img = np.zeros((64, 96, 3), np.uint8)
        img[:, :, 2] = i * 8  # red channel ramps (BGR on disk)
        out.write(img)
    out.release()
    return path


def test_file_read_offline_has_every_frame_with_file_timestamps(video):
    cam = open_camera(str(video), realtime=False)
    frames = []
    with pytest.raises(EndOfStream):
        while True:
            frames.append(cam.read())
    cam.close()
    assert len(frames) == 30
    assert frames[0].image.shape == (64, 96, 3)
    assert frames[10].image[0, 0, 0] > 60 and frames[10].image[0, 0, 2] < 10  # converted to RGB
    dt = np.diff([f.t_capture_ns for f in frames])
    assert np.allclose(dt, 50_000_000, atol=1_000_000)  # 20 fps
    assert [f.seq for f in frames] == list(range(30))


def test_file_as_live_camera_gives_the_newest_frame_to_a_slow_reader(video):
    cam = OpenCVCamera(str(video), Intrinsics.from_hfov(192, 128, 1.2), realtime=True)
    assert cam.intrinsics.width == 96  # scaled to the source's real size
    got = []
    try:
        while True:
            f = cam.read(timeout_s=2.0)
            if f is not None:
                got.append(f)
            time.sleep(0.12)  # slower than the camera's 50 ms
    except EndOfStream:
        pass
    cam.close()
    assert 5 <= len(got) < 30
    assert cam.overwritten > 0
    assert len(got) + cam.overwritten <= 30
    assert all(b.seq > a.seq for a, b in zip(got, got[1:]))


def test_missing_file_and_device_fail_clearly(tmp_path):
    with pytest.raises(UserError, match="no such video file"):
        open_camera(str(tmp_path / "nope.mp4"))
    with pytest.raises(UserError, match="cannot open"):
        open_camera("57")
    with pytest.raises(UserError, match="needs the simulator"):
        open_camera("sim")
