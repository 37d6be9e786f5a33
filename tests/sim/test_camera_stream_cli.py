"""`uavdepth sim --camera` end to end: the real command serves frames a CameraStreamClient reads."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np

from sim.camera_stream import CameraStreamClient, CameraStreamError
from tests.helpers import free_tcp_port, free_udp_port

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_sim_camera_serves_frames_until_stopped():
    port = free_tcp_port()
    api, gcs = free_udp_port(), free_udp_port()
    cmd = [sys.executable, "-m", "flights", "sim", "--api-port", str(api), "--gcs-port", str(gcs)]
    cmd += [
        "--lockstep",
        "--camera",
        "--camera-port",
        str(port),
        "--camera-size",
        "96x54",
        "--camera-rate",
        "5",
        "--world",
        "4",
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        client = None
        deadline = time.monotonic() + 60
        while client is None:
            try:
                client = CameraStreamClient(f"tcp://127.0.0.1:{port}", connect_timeout=2.0)
            except CameraStreamError:
                assert proc.poll() is None, proc.stderr.read()
                assert time.monotonic() < deadline, "the camera stream never came up"
                time.sleep(0.5)
        with client:
            assert client.hello["world_seed"] == 4 and client.intrinsics.width == 96
            frames = [client.read(timeout=20.0) for _ in range(3)]
            assert all(f is not None for f in frames)
            t = [f.t_capture_ns for f in frames]
            # lockstep: a frame every 200 ms of sim time, none skipped; any gap is a counted stream drop
            drops = [f.meta["dropped"] for f in frames]
            for (ta, da), (tb, db) in zip(zip(t, drops), zip(t[1:], drops[1:])):
                assert tb - ta == 200_000_000 * (1 + db - da), (t, drops)
            f = frames[-1]
            assert f.image.shape == (54, 96, 3) and f.truth_depth.shape == (54, 96)
            assert np.isfinite(f.truth_depth).any() and f.truth_pose is not None
            proc.send_signal(signal.SIGINT)
            end = [x for x in client]  # the sim says goodbye: iteration ends, no error
            assert len(end) <= 8
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_sim_camera_bad_options_are_one_line_and_exit_2(cli):
    api, gcs = free_udp_port(), free_udp_port()
    base = ["sim", "--api-port", str(api), "--gcs-port", str(gcs), "--camera", "--camera-port", str(free_tcp_port())]
    for extra, match in ((["--world-mesh", "/nonexistent/city.glb"], "city.glb"), (["--camera-size", "wide"], "WxH")):
        r = cli(*base, *extra, timeout=60)
        assert r.returncode == 2, r.stdout + r.stderr
        assert "Traceback" not in r.stderr and match.replace("WxH", "WIDTHxHEIGHT") in r.stderr
