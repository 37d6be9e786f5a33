"""Hardware-in-the-loop, as a companion computer runs it: `uavdepth fly` with a video file as the camera and
`uavdepth sim` as the flight controller behind a serial line (a pseudo-terminal at 921600 baud), then a compare.

Nothing in the flight knows the autopilot is simulated: the link is `serial://…:921600`, exactly what a Jetson
wired to a Pixhawk's TELEM2 port is given, and the frames come from a file, as from a camera driver.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from flights.record import RecordReader
from tests.helpers import free_udp_port, stop_process

pytestmark = pytest.mark.slow

SPEC = """
name: hil
mission:
  home: {{lat: 47.397742, lon: 8.545594, alt: 488.0}}
  cruise_speed: 8.0
  route:
    - {{type: takeoff, alt: 10}}
    - {{type: waypoint, north: 30, east: 0, alt: 10}}
    - {{type: land}}
vehicle:
  connect: {connect}
  connect_timeout: 20
  sim: null  # no simulator of its own: the autopilot is the one on the serial line
camera:
  source: {video}
  width: 160
  height: 96
  rate_hz: 10
  intrinsics: {{fx: 80, fy: 80, cx: 80, cy: 48}}
perception:
  models: [rtsmono-xs, litemono]
record:
  out: out/hil
"""


def _textured_video(path, n=150, fps=10.0):
    """A 15 s flight-like video: a textured ground plane sliding under the camera, brighter towards the horizon."""
    rng = np.random.default_rng(4)
    ground = cv2.resize(rng.integers(0, 255, (64, 256, 3), dtype=np.uint8), (1024, 384), interpolation=cv2.INTER_CUBIC)
    sky = np.linspace(255, 120, 96)[:, None, None] * np.ones((1, 160, 3))
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (160, 96))
    for i in range(n):
        frame = ground[200 - (i % 150) : 296 - (i % 150), 400:560].astype(float)
        frame[:30] = sky[:30]
        out.write(frame.astype(np.uint8))
    out.release()
    return path


def test_fly_over_a_serial_line_to_the_sim_with_a_video_camera_then_compare(cli, tmp_path):
    video = _textured_video(tmp_path / "camera.avi")
    sim = subprocess.Popen(
        [sys.executable, "-m", "flights", "sim", "--serial", "pty", "--baud", "921600", "--speed", "4", "--no-gusts",
         "--api-port", str(free_udp_port()), "--gcs-port", str(free_udp_port())],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        ready = sim.stdout.readline()
        m = re.search(r"\((serial://\S+:921600)\)", ready)
        assert m, ready + sim.stderr.read() if sim.poll() is not None else ready
        url = m.group(1)
        spec = tmp_path / "hil.yaml"
        spec.write_text(SPEC.format(connect=url, video=video))
        out = tmp_path / "flight"
        r = cli("fly", str(spec), "--out", str(out), "--timeout", "90", timeout=200)
        assert r.returncode == 0, r.stdout + r.stderr
    finally:
        stop_process(sim)

    rec = RecordReader(out / "record.mcap")
    assert rec.complete and rec.metadata["spec"]["yaml"].count(url) == 1
    summary = rec.metadata["summary"]
    assert summary["end_reason"].startswith(("mission complete", "landed")), summary["end_reason"]
    for topic in ("/camera/image", "/pose", "/gps", "/telemetry", "/mission/events", "/depth/rtsmono-xs",
                  "/depth/litemono"):  # fmt: skip
        assert rec.topics.get(topic, 0) > 0, topic
    assert "/truth/depth" not in rec.topics  # a real companion computer's record: no truth
    events = [m.decoded["text"] for m in rec.messages(["/mission/events"])]
    assert f"connected to {url}" in events, events  # over the serial line, not a sim of fly's own
    frames = list(rec.frames())
    posed = [f for f in frames if f.pose is not None]
    assert len(frames) >= 60 and len(posed) >= 0.5 * len(frames)  # telemetry over the serial line posed them
    heights = np.array([-f.pose[0][2] for f in posed])
    assert heights.max() > 8.0  # the frames were taken in flight, at the mission's 10 m

    report = tmp_path / "report"
    r = cli("compare", str(out / "record.mcap"), "--reference", "rtsmono-xs", "--out", str(report), "--bench", "0",
            timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["reference"] == "rtsmono-xs"
    lite = metrics["models"]["litemono"]
    assert lite["frames_scored"] > 0 and lite["measured_in"] == "flight"
    assert 0 < lite["overall"]["abs_rel"] < 10 and lite["latency_ms"]["p50"] > 0
    assert (report / "report.html").is_file()
