"""The loopback camera stream: frames with truth arrive intact, slow clients drop instead of stalling, errors are clear."""

from __future__ import annotations

import argparse
import socket
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from flights.common.frames import quat_from_euler
from flights.common.types import Intrinsics
from sim.camera import SimCamera
from sim.camera_stream import (
    HELLO,
    CameraStreamClient,
    CameraStreamClosed,
    CameraStreamError,
    CameraStreamServer,
    attach_camera,
    encode_message,
)
from sim.city import build_city
from sim.cli import add_camera_arguments
from tests.helpers import free_tcp_port, wait_for

SMALL = Intrinsics.from_hfov(64, 36, np.deg2rad(90))


@pytest.fixture(scope="module")
def frames():
    cam = SimCamera(build_city(2), SMALL)
    try:
        return [
            cam.capture(i * 100_000_000, np.array([i * 2.0, 0.0, -30.0]), quat_from_euler(0, 0, 0.1 * i))
            for i in range(6)
        ]
    finally:
        cam.close()


@pytest.mark.parametrize("codec", ["raw", "zlib"])
def test_frames_arrive_intact(frames, codec):
    with CameraStreamServer(port=0, hello={"rate_hz": 10.0}, depth_codec=codec, queue_frames=8) as server:
        with CameraStreamClient(server.url, buffer=16) as client:
            assert client.hello["version"] == 1 and client.hello["rate_hz"] == 10.0
            wait_for(lambda: server.clients == 1, 5.0, "one client", poll_s=0.01)
            for f in frames:
                server.publish(f)
            got = [client.read(timeout=5.0) for _ in frames]
    for a, b in zip(frames, got):
        assert b.t_capture_ns == a.t_capture_ns and b.seq == a.seq
        np.testing.assert_array_equal(b.image, a.image)
        np.testing.assert_array_equal(b.truth_depth, a.truth_depth)  # lossless, inf sky included
        assert np.isposinf(b.truth_depth).any()
        np.testing.assert_array_equal(b.truth_pose[0], a.truth_pose[0])
        np.testing.assert_array_equal(b.truth_pose[1], a.truth_pose[1])
        assert b.intrinsics == a.intrinsics
        assert b.meta["mount"] == a.meta["mount"] and b.meta["dropped"] == 0


def test_slow_client_is_dropped_not_waited_for(frames):
    big = frames[0]
    big = type(big)(
        big.t_capture_ns,
        np.zeros((540, 960, 3), np.uint8),
        big.intrinsics,
        0,
        np.ones((540, 960), np.float32),
        big.truth_pose,
    )
    with CameraStreamServer(port=0) as server:
        stalled = socket.create_connection(("127.0.0.1", server.port))  # connects and never reads
        try:
            with CameraStreamClient(server.url) as reader:
                wait_for(lambda: server.clients == 2, 5.0, "two clients", poll_s=0.01)
                t0 = time.monotonic()
                for _ in range(150):  # 150 x 2.6 MB: far beyond any socket buffer
                    server.publish(big)
                publish_s = time.monotonic() - t0
                wait_for(lambda: reader.read(timeout=0.1) is not None, 5.0, "a frame", poll_s=0.01)
                stats = server.stats()
        finally:
            stalled.close()
    assert publish_s < 20.0  # publish never blocked on the stalled client (blocking would hang here)
    assert stats["dropped"] >= 100  # the stalled client lost most frames, and they were counted


def test_in_lockstep_a_slow_client_holds_the_server_back_and_loses_nothing(frames):
    """block_when_full on both ends: the server's publish waits for a client that reads only when it is ready."""
    n = 40
    f0 = frames[0]  # 2.6 MB frames: a few fill the socket's buffers, which then hold the server back
    big = [type(f0)(f0.t_capture_ns + i, np.full((540, 960, 3), i, np.uint8), f0.intrinsics, i,
                    np.ones((540, 960), np.float32), f0.truth_pose) for i in range(n)]  # fmt: skip
    with CameraStreamServer(port=0, queue_frames=1, block_when_full=True) as server:
        with CameraStreamClient(server.url, buffer=1, block_when_full=True) as client:
            wait_for(lambda: server.clients == 1, 5.0, "one client", poll_s=0.01)
            published = []

            def publish_all():
                for f in big:
                    server.publish(f)
                    published.append(time.monotonic())

            t = threading.Thread(target=publish_all, daemon=True)
            t.start()
            time.sleep(1.0)
            ahead = len(published)  # what went out while nobody read: what the queues and socket buffers hold
            got = []
            for _ in range(n):
                f = client.read(timeout=5.0)
                assert f is not None
                got.append(f.seq)
            t.join(5.0)
            stats = server.stats()
    assert ahead < n // 2  # publish waited for the reader (without blocking all of them go in a blink)
    assert got == list(range(n))  # every frame, in order
    assert stats["dropped"] == 0 and client.dropped_local == 0


def test_server_goodbye_ends_iteration(frames):
    server = CameraStreamServer(port=0, queue_frames=8).start()
    client = CameraStreamClient(server.url, buffer=16)
    wait_for(lambda: server.clients == 1, 5.0, "one client", poll_s=0.01)
    for f in frames[:3]:
        server.publish(f)
    time.sleep(0.2)
    server.close()
    seqs = [f.seq for f in client]  # iteration ends cleanly at BYE
    assert seqs == [0, 1, 2]
    with pytest.raises(CameraStreamClosed, match="stopped"):
        client.read(timeout=1.0)
    client.close()


def test_clients_beyond_the_cap_are_told_the_server_is_full_and_cost_no_thread(frames, caplog):
    """1,000 idle clients once took 1.27 GB and 1,010 threads; now the 4th of max_clients=3 is refused at once."""
    server = CameraStreamServer(port=0, queue_frames=2, max_clients=3).start()
    try:
        kept = [CameraStreamClient(server.url) for _ in range(3)]
        wait_for(lambda: server.clients == 3, 5.0, "three clients", poll_s=0.01)
        threads_before = threading.active_count()
        for _ in range(40):  # a flood of connections beyond the cap
            with pytest.raises(CameraStreamError, match="server full: 3 clients connected"):
                CameraStreamClient(server.url, connect_timeout=2.0)
        assert server.clients == 3 and server.refused == 40
        assert threading.active_count() <= threads_before + 1  # refused without a sender thread each
        assert sum("refusing more" in r.getMessage() for r in caplog.records) == 1  # logged once, then counted
        server.publish(frames[0])
        assert all(c.read(timeout=5.0).seq == 0 for c in kept)  # those admitted still get every frame
        kept[0].close()

        def gone():  # a link learns its client left when a frame cannot be sent, as in a flight
            server.publish(frames[1])
            return server.clients == 2

        wait_for(gone, 5.0, "a client to leave", poll_s=0.05)
        CameraStreamClient(server.url).close()  # a free place is taken again
        for c in kept[1:]:
            c.close()
    finally:
        server.close()


def test_server_vanishing_is_a_clear_error():
    """A server that dies without BYE: read raises, naming the URL."""
    lsock = socket.socket()
    lsock.bind(("127.0.0.1", 0))
    lsock.listen(1)
    port = lsock.getsockname()[1]

    def serve_then_die():
        conn, _ = lsock.accept()
        conn.sendall(encode_message(HELLO, {"version": 1}))
        time.sleep(0.2)
        conn.close()

    t = threading.Thread(target=serve_then_die)
    t.start()
    try:
        with CameraStreamClient(f"tcp://127.0.0.1:{port}") as client:
            assert client.read(timeout=0.05) is None  # a timeout is not an error
            with pytest.raises(CameraStreamError, match=f"tcp://127.0.0.1:{port}.*lost the server"):
                client.read(timeout=5.0)
    finally:
        t.join()
        lsock.close()


def test_nothing_listening_and_bad_urls():
    port = free_tcp_port()
    with pytest.raises(CameraStreamError, match=f"tcp://127.0.0.1:{port}.*uavdepth sim --camera"):
        CameraStreamClient(f"tcp://127.0.0.1:{port}", connect_timeout=1.0)
    for url in ("udp://127.0.0.1:5601", "127.0.0.1:5601", "tcp://127.0.0.1:notaport"):
        with pytest.raises(CameraStreamError, match="camera stream URL"):
            CameraStreamClient(url)


def test_port_in_use_is_a_user_error():
    with CameraStreamServer(port=0) as a:
        with pytest.raises(Exception, match=f"{a.port}.*--camera-port"):
            CameraStreamServer(port=a.port).start()


def _camera_args(*extra):
    p = argparse.ArgumentParser()
    add_camera_arguments(p)
    return p.parse_args(["--camera", "--camera-port", "0", "--camera-size", "64x36", "--world", "2", *extra])


class FakeSim:
    """Just the part of sim.Simulator that attach_camera uses."""

    def __init__(self, lockstep):
        self.cfg = SimpleNamespace(lockstep=lockstep, home=None)
        self.listeners = []

    def add_step_listener(self, fn, rate_hz):
        self.listeners.append((fn, rate_hz))

    def remove_step_listener(self, fn):
        self.listeners = [x for x in self.listeners if x[0] is not fn]


def test_attach_camera_streams_truth_poses_in_lockstep():
    sim = FakeSim(lockstep=True)
    # a deep client queue: on a loaded machine the sender may lag; drops are tested on their own above
    att = attach_camera(sim, _camera_args("--camera-rate", "20", "--camera-depth-codec", "zlib"), queue_frames=16)
    assert att.server.depth_codec == "zlib"
    in_process = []
    att.add_frame_listener(lambda f: in_process.append(f.seq))
    try:
        ((fn, rate),) = sim.listeners
        assert rate == 20.0
        with CameraStreamClient(att.server.url, buffer=32) as client:
            assert client.intrinsics.width == 64 and client.mount.pitch == pytest.approx(np.deg2rad(-15))
            wait_for(lambda: att.server.clients == 1, 5.0, "one client", poll_s=0.01)
            for k in range(8):
                state = SimpleNamespace(
                    t_ns=k * 50_000_000, position_ned=np.array([k, 0.0, -30.0]), q_ned_body=quat_from_euler(0, 0, 0.0)
                )
                fn(state)  # the sim thread: returns at once unless the previous frame is still rendering
            got = [client.read(timeout=10.0) for _ in range(8)]
    finally:
        att.close()
    assert [f.t_capture_ns for f in got] == [k * 50_000_000 for k in range(8)]
    assert [f.truth_pose[0][0] for f in got] == list(range(8))
    assert in_process == [f.seq for f in got] and att.last_frame.seq == 7  # the same frames in-process
    assert att.stats()["rendered"] == 8 and att.skipped == 0 and att.error is None
    assert sim.listeners == []


def test_attach_camera_skips_when_busy_without_lockstep():
    sim = FakeSim(lockstep=False)
    att = attach_camera(sim, _camera_args())
    try:
        ((fn, _),) = sim.listeners
        t0 = time.monotonic()
        for k in range(50):  # a burst far faster than rendering
            fn(SimpleNamespace(t_ns=k * 1_000_000, position_ned=np.zeros(3), q_ned_body=np.array([1.0, 0, 0, 0])))
        burst_s = time.monotonic() - t0
        wait_for(
            lambda: att.rendered + att.listener.skipped == 50 and not att.listener.busy,
            5.0,
            "50 frames rendered or skipped",
            poll_s=0.01,
        )
    finally:
        att.close()
    assert burst_s < 3.0  # a coarse bound; that the sim thread did not wait shows in the skips below
    assert att.listener.skipped > 0 and att.rendered >= 1


def test_attach_camera_without_flag_does_nothing():
    p = argparse.ArgumentParser()
    add_camera_arguments(p)
    sim = FakeSim(False)
    assert attach_camera(sim, p.parse_args([])) is None and sim.listeners == []


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--camera-size", "640by480"], "WIDTHxHEIGHT"),
        (["--camera-hfov", "200"], "hfov"),
        (["--camera-rate", "0"], "rate"),
    ],
)
def test_bad_camera_options_are_user_errors(extra, match):
    from flights.common.errors import UserError

    with pytest.raises(UserError, match=match):
        attach_camera(FakeSim(False), _camera_args(*extra))


def test_real_simulator_streams_frames_at_truth_poses():
    """sim.Simulator in lockstep + attach_camera: one frame per 1/rate of sim time, at the vehicle's truth pose."""
    from sim import SimConfig, Simulator

    sim = Simulator(SimConfig(api_port=None, gcs_port=None, lockstep=True, yaw_deg=30.0))
    truths = {}
    sim.add_step_listener(lambda s: truths.setdefault(s.t_ns, s), 10.0)  # registered first: sees the same states
    att = attach_camera(sim, _camera_args("--camera-rate", "10"), queue_frames=16)
    try:
        with CameraStreamClient(att.server.url, buffer=32) as client:
            wait_for(lambda: att.server.clients == 1, 5.0, "one client", poll_s=0.01)
            sim.run_for(1.0)
            got = [client.read(timeout=10.0) for _ in range(10)]
    finally:
        att.close()
        sim.stop()
    assert [f.t_capture_ns for f in got] == [k * 100_000_000 for k in range(1, 11)]
    for f in got:
        t = truths[f.t_capture_ns]
        np.testing.assert_array_equal(f.truth_pose[0], t.position_ned)
        np.testing.assert_allclose(f.truth_pose[1], t.q_ned_body, atol=1e-12)
        assert np.isfinite(f.truth_depth).mean() > 0.3  # standing on the ground in the home park: it sees the city


def test_attach_camera_reports_a_renderer_failure_at_once(monkeypatch):
    """No GL context on the render thread: attach_camera raises the UserError instead of serving nothing."""
    from flights.common.errors import UserError
    from sim import render

    real = render.Renderer.__init__

    def no_gl(self, *a, **kw):
        real(self, *a, **{**kw, "backend": "no-such-backend"})

    monkeypatch.setattr(render.Renderer, "__init__", no_gl)
    sim = FakeSim(False)
    with pytest.raises(UserError, match="OpenGL"):
        attach_camera(sim, _camera_args())
    assert sim.listeners == []
