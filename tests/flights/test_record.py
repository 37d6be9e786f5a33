"""The flight record: every channel round-trips, a SIGKILLed recorder leaves a readable file, bad files fail clearly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from flights.common.errors import UserError
from flights.common.types import Intrinsics
from flights.live import LiveOptions
from flights.record import RecordReader, RecordWriter, recover
from flights.record.codecs import DEPTH_MAX_REL_ERROR
from tests.helpers import free_tcp_port

INTR = Intrinsics.from_hfov(64, 48, 1.4)


def _write_sample(path, n=12, model="m"):
    rng = np.random.default_rng(0)
    truth = []
    with RecordWriter(path) as w:
        w.write_metadata("uavdepth", {"kind": "test", "n": n})
        w.write_metadata("camera", {"intrinsics": {"width": 64, "height": 48, "fx": INTR.fx, "fy": INTR.fy, "cx": 32, "cy": 24}})  # fmt: skip
        for i in range(n):
            t = 2_000_000_000 + i * 100_000_000
            img = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
            depth = rng.uniform(1, 50, (48, 64)).astype(np.float32)
            truth.append((t, depth))
            w.log_image(t, img)
            w.log_calibration(t, INTR)
            w.log_truth_depth(t, depth)
            w.log_pose(t, [i, 2 * i, -30.0], [1, 0, 0, 0])
            w.log_pose(t, [i, 2 * i, -30.5], [1, 0, 0, 0], topic="/truth/pose")
            w.log_telemetry(t + 3, {"armed": True, "flight_mode": "MISSION"})
            w.log_gps(t, 47.4, 8.5, 518.0, 0.8)
            w.log_tf(t, "world", "base_link", [i, 0, -30], [1, 0, 0, 0])
            w.log_event(t, "item_reached", f"item {i}", seq=i)
            if i % 3 != 2:  # some frames get no depth (as when the worker drops them)
                w.log_depth(model, t, depth * 2)
                w.log_depth_stats(model, t, {"latency_ms": {"total": 5.0}, "frames_dropped": i // 3})
            w.flush()  # one chunk per frame, so a cut file keeps whole frames
    return truth


def test_every_channel_round_trips(tmp_path):
    path = tmp_path / "r.mcap"
    truth = _write_sample(path)
    r = RecordReader(path)
    assert r.complete and r.damage is None
    assert r.frame_count == 12 and r.models == ["m"] and r.has_truth
    for topic in ("/camera/image", "/camera/calibration", "/tf", "/pose", "/gps", "/telemetry",
                  "/depth/m", "/depth/m/stats", "/truth/depth", "/truth/pose", "/mission/events"):  # fmt: skip
        assert r.topics[topic] > 0, topic
    assert r.schemas_by_topic["/depth/m"] == "foxglove.CompressedImage"  # log16z, the default depth codec
    assert r.schemas_by_topic["/camera/image"] == "foxglove.CompressedImage"
    assert r.meta_json("uavdepth", "n") == 12
    frames = list(r.frames())
    assert [f.t_ns for f in frames] == [t for t, _ in truth]
    for f, (_, depth) in zip(frames, truth):
        np.testing.assert_allclose(f.truth_depth, depth, rtol=DEPTH_MAX_REL_ERROR, atol=0)  # log16's bound
        assert f.image.shape == (48, 64, 3)
        assert f.pose is not None and f.truth_pose is not None
        assert f.truth_pose[0][2] == pytest.approx(-30.5)
        if f.index % 3 != 2:
            np.testing.assert_allclose(f.depths["m"], depth * 2, rtol=DEPTH_MAX_REL_ERROR, atol=0)
            assert f.stats["m"]["latency_ms"]["total"] == 5.0
        else:
            assert "m" not in f.depths
    assert [f.index for f in r.frames(every=5)] == [0, 5, 10]
    intr, _ = r.camera()
    assert intr.width == 64 and intr.fx == pytest.approx(INTR.fx)


def test_the_planned_route_is_a_scene_update_foxglove_draws_in_the_world_frame(tmp_path):
    path = tmp_path / "route.mcap"
    corners = [(0.0, 0.0, 0.0), (0.0, 0.0, -30.0), (56.0, 56.0, -30.0), (0.0, 0.0, 0.0)]
    with RecordWriter(path) as w:
        w.log_route(5, corners, ["home", "0 takeoff", "2 waypoint", "3 land"])
    r = RecordReader(path)
    assert r.schemas_by_topic["/mission/route"] == "foxglove.SceneUpdate"
    (msg,) = r.messages(["/mission/route"])
    (entity,) = msg.decoded.entities
    assert (entity.frame_id, entity.id, entity.frame_locked) == ("world", "route", True)  # NED at home, via /tf
    assert [(p.x, p.y, p.z) for p in entity.lines[0].points] == corners
    assert [(s.pose.position.x, s.pose.position.z) for s in entity.spheres] == [(c[0], c[2]) for c in corners]
    assert [t.text for t in entity.texts] == ["home", "0 takeoff", "2 waypoint", "3 land"]
    assert r.frame_count == 0 and r.models == []  # a drawing, not a frame


def test_existing_file_is_not_overwritten(tmp_path):
    path = tmp_path / "r.mcap"
    path.write_bytes(b"keep me")
    with pytest.raises(UserError, match="already exists"):
        RecordWriter(path)
    assert path.read_bytes() == b"keep me"


def test_full_queue_drops_and_counts_instead_of_blocking(tmp_path):
    w = RecordWriter(tmp_path / "r.mcap", queue_size=4)
    big = np.zeros((480, 640), np.float32)
    t0 = time.perf_counter()
    for i in range(400):
        w.log_depth("m", i, big)
    elapsed = time.perf_counter() - t0
    w.close()
    assert w.dropped > 0
    assert w.written + w.dropped == 400
    assert RecordReader(w.path).topics["/depth/m"] == w.written
    assert elapsed < 2.0  # 400 enqueues never waited on the disk


def test_truncated_file_reads_its_complete_chunks(tmp_path):
    path = tmp_path / "r.mcap"
    _write_sample(path, n=40)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    r = RecordReader(cut)
    assert not r.complete
    n = len(list(r.frames()))
    assert 0 < n < 40
    fixed = tmp_path / "fixed.mcap"
    recover(cut, fixed)
    r2 = RecordReader(fixed)
    assert r2.complete and r2.frame_count == r.frame_count
    assert r2.metadata["uavdepth"]["kind"] == "test"


@pytest.mark.parametrize("content", [b"", b"hello, not a record", b"\x89MCAP0\r\n" + os.urandom(300)])
def test_bad_files_end_in_one_clear_message(tmp_path, content):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(UserError, match="bad.mcap"):
        RecordReader(path)


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match="no such record"):
        RecordReader(tmp_path / "nope.mcap")


_KILLED_RECORDER = r"""
import sys, time, numpy as np
from flights.record import RecordWriter
w = RecordWriter(sys.argv[1])
w.write_metadata("uavdepth", {"kind": "crash-test"})
img = np.random.default_rng(1).integers(0, 255, (192, 640, 3), dtype=np.uint8)
# depth as a network gives it: smooth, with a little pixel noise (white noise of 1-80 m is no depth map, and costs
# the writer's PNG encoder twice what any real one does)
yy, xx = np.mgrid[0:192, 0:640]
depth = ((5 + 60 * yy / 192 + 3 * np.sin(xx / 30)) * np.random.default_rng(2).normal(1, 0.002, (192, 640))).astype(np.float32)
i = 0
while True:  # a 30 Hz camera, stamped with the wall clock so the parent can compare
    t = time.time_ns()
    w.log_image(t, img)
    w.log_depth("m", t, depth)
    w.log_pose(t, [i, 0, -10], [1, 0, 0, 0])
    i += 1
    if i == 5:
        print("recording", flush=True)
    time.sleep(1 / 30)
"""


def test_sigkilled_recorder_leaves_a_record_readable_to_two_seconds_before_the_kill(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_RECORDER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "recording"
        time.sleep(3.0)
        t_kill = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
        proc.stdout.close()
    r = RecordReader(path)
    assert not r.complete
    assert r.metadata["uavdepth"]["kind"] == "crash-test"
    frames = list(r.frames())
    assert len(frames) > 30
    last = frames[-1].t_ns
    assert t_kill - last <= 2_000_000_000, f"lost {(t_kill - last) / 1e9:.2f} s"
    # a kill can fall between one frame's image, depth and pose: only the last frame may lack a part
    assert all("m" in f.depths and f.pose is not None for f in frames[:-1])


def test_depth_rounding_keeps_inf_nan_and_can_be_lossless(tmp_path):
    from flights.record import round_mantissa

    d = np.array([[1.0, 1.2345678, np.inf, np.nan, 79.99, 1e-3]], np.float32)
    r = round_mantissa(d, 12)
    assert np.isinf(r[0, 2]) and np.isnan(r[0, 3])
    fin = np.isfinite(d)
    assert np.all(np.abs(r[fin] - d[fin]) <= d[fin] * 2.0**-13)
    with RecordWriter(tmp_path / "l.mcap", depth_codec="32FC1", depth_mantissa_bits=None) as w:
        w.log_truth_depth(1, d)
    got = next(RecordReader(tmp_path / "l.mcap").messages(["/truth/depth"]))
    from flights.record import depth_from_msg

    np.testing.assert_array_equal(depth_from_msg(got.decoded), d)


def test_live_streams_over_foxglove_websocket_on_loopback(tmp_path):
    """--live: the same channels go to a Foxglove WebSocket server bound to 127.0.0.1."""
    import base64
    import socket

    port = free_tcp_port()
    w = RecordWriter(tmp_path / "live.mcap", live=LiveOptions(port=port))
    try:
        assert w.live_port == port
        with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
            key = base64.b64encode(os.urandom(16)).decode()
            s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                       f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                       "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n").encode())  # fmt: skip
            data = s.recv(65536)
            assert data.startswith(b"HTTP/1.1 101"), data
            w.log_pose(1, [1, 2, 3], [1, 0, 0, 0])
            deadline = time.time() + 5
            while b"serverInfo" not in data and time.time() < deadline:
                data += s.recv(65536)
            assert b"serverInfo" in data  # Foxglove's first message after the handshake
    finally:
        w.close()
    assert RecordReader(tmp_path / "live.mcap").topics["/pose"] == 1


def test_channel_patterns_choose_what_is_recorded(tmp_path):
    with RecordWriter(tmp_path / "c.mcap", channels=("/camera/*", "/pose")) as w:
        w.log_image(1, np.zeros((8, 8, 3), np.uint8))
        w.log_calibration(1, INTR)
        w.log_pose(1, [0, 0, 0], [1, 0, 0, 0])
        w.log_truth_depth(1, np.ones((8, 8), np.float32))
        w.log_telemetry(1, {"armed": True})
    topics = {t for t, n in RecordReader(tmp_path / "c.mcap").topics.items() if n}
    assert topics == {"/camera/image", "/camera/calibration", "/pose"}
