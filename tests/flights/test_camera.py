"""The OpenCV camera path, with a real video file standing in for a USB camera."""

import time

import cv2
import numpy as np
import pytest

from flights.camera import (
    EndOfStream,
    OpenCVCamera,
    driver_timestamp_ns,
    open_camera,
    opencv_has_gstreamer,
    request_mode,
)
from flights.common.errors import UserError
from flights.common.types import Intrinsics
from tests.helpers import free_tcp_port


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


@pytest.mark.skipif(opencv_has_gstreamer(), reason="this OpenCV has GStreamer: the pipeline would try to open")
def test_a_gstreamer_pipeline_on_an_opencv_without_gstreamer_is_one_message():
    jetson = "nvarguscamerasrc ! video/x-raw(memory:NVMM),width=1280,height=720 ! nvvidconv ! appsink"
    with pytest.raises(UserError, match=r"this OpenCV was built without GStreamer .*JetPack's python3-opencv"):
        open_camera(jetson)
    with pytest.raises(UserError, match="cannot open"):
        open_camera("/dev/video57")  # a V4L2 path that is not there: a device, not a missing video file


def test_driver_capture_timestamps_are_used_only_when_they_are_recent_monotonic_times():
    now = 5_000_000_000_000
    assert driver_timestamp_ns((now - 33_000_000) / 1e6, now) == now - 33_000_000  # the driver's, 33 ms ago
    assert driver_timestamp_ns(0.0, now) == now  # none given
    assert driver_timestamp_ns(1234.0, now) == now  # a position, not a capture time
    assert driver_timestamp_ns((now + 5_000_000) / 1e6, now) == now  # in the future: another clock


def test_a_device_is_asked_for_size_rate_and_fourcc_and_what_it_gives_is_kept(caplog):
    """request_mode against a stand-in VideoCapture that, like a real UVC driver, gives its nearest mode."""
    import cv2

    class Device:  # the driver offers 1280x720 @ 30 in MJPG only
        def __init__(self):
            self.props = {}

        def set(self, prop, value):
            self.props[prop] = value
            return True

        def get(self, prop):
            return {cv2.CAP_PROP_FRAME_WIDTH: 1280, cv2.CAP_PROP_FRAME_HEIGHT: 720, cv2.CAP_PROP_FPS: 30.0,
                    cv2.CAP_PROP_FOURCC: cv2.VideoWriter_fourcc(*"MJPG")}[prop]  # fmt: skip

    dev = Device()
    got = request_mode(dev, (1920, 1080), 30.0, "MJPG")
    assert dev.props[cv2.CAP_PROP_FOURCC] == cv2.VideoWriter_fourcc(*"MJPG") and dev.props[cv2.CAP_PROP_FPS] == 30.0
    assert dev.props[cv2.CAP_PROP_FRAME_WIDTH] == 1920 and dev.props[cv2.CAP_PROP_FRAME_HEIGHT] == 1080
    assert got == {"size": (1280, 720), "fps": 30.0, "fourcc": "MJPG"}
    assert "the camera gives size (1280, 720), not the (1920, 1080) asked for" in caplog.text


def test_sim_stream_camera_over_real_tcp():
    """The sim camera path: a real CameraStreamServer on loopback, read through open_camera('tcp://…')."""
    import sim.camera_stream as sim_stream
    from flights.common.frames import CameraMount
    from flights.common.types import Frame

    port = free_tcp_port()
    intr = Intrinsics.from_hfov(32, 24, 1.5)
    mount = CameraMount((0.1, 0.0, 0.0), -0.3)
    hello = {"intrinsics": {"width": 32, "height": 24, "fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy},
             "mount": {"position": [0.1, 0, 0], "pitch": -0.3, "yaw": 0.0, "roll": 0.0}}  # fmt: skip
    server = sim_stream.CameraStreamServer(port=port, hello=hello, mount=mount).start()
    try:
        cam = open_camera(f"tcp://127.0.0.1:{port}")
        assert cam.intrinsics.width == 32 and cam.mount.pitch == pytest.approx(-0.3)
        deadline = time.time() + 5
        while server.clients == 0 and time.time() < deadline:
            time.sleep(0.01)
        for i in range(3):
            depth = np.full((24, 32), 10.0 + i, np.float32)
            server.publish(Frame(1_000_000 * i, np.zeros((24, 32, 3), np.uint8), intr, seq=i, truth_depth=depth,
                                 truth_pose=(np.array([i, 0.0, -5.0]), np.array([1.0, 0, 0, 0]))))  # fmt: skip
            time.sleep(0.05)
        got = [cam.read(2.0) for _ in range(3)]
        assert [f.t_capture_ns for f in got] == [0, 1_000_000, 2_000_000]
        assert got[2].truth_depth[0, 0] == 12.0 and got[1].truth_pose[0][0] == 1.0
    finally:
        server.close()
    with pytest.raises(EndOfStream):
        for _ in range(5):
            cam.read(2.0)
    cam.close()
