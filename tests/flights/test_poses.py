"""The pose buffer interpolates to capture times and adds no error of its own on smooth motion."""

import threading
import time

import numpy as np
import pytest

from flights.common import frames
from flights.poses import PoseBuffer


def _truth(t_s):
    """A smooth turn: 8 m/s on a 40 m circle, climbing, yaw along the path."""
    w = 8.0 / 40.0
    p = np.array([40 * np.sin(w * t_s), 40 * (1 - np.cos(w * t_s)), -30 - 0.5 * t_s])
    return p, frames.quat_from_euler(0.05 * np.sin(t_s), 0.02, w * t_s)


def test_interpolation_between_telemetry_samples_matches_truth():
    buf = PoseBuffer()
    for k in range(0, 500):  # 50 Hz telemetry for 10 s
        t = k * 20_000_000
        buf.add(t, *_truth(t / 1e9))
    rng = np.random.default_rng(0)
    for t_s in rng.uniform(0.1, 9.9, 200):  # camera capture times between samples
        pose = buf.at(int(t_s * 1e9))
        assert pose.status == "interpolated"
        p, q = _truth(t_s)
        assert np.linalg.norm(pose.position_ned - p) < 2e-3  # mm: chord error of a 40 m turn at 50 Hz
        angle = 2 * np.arccos(min(1.0, abs(float(np.dot(pose.q_ned_body, q)))))
        assert angle < 1e-3


def test_exact_sample_and_out_of_order_insert():
    buf = PoseBuffer()
    buf.add(200, [2, 0, 0], [1, 0, 0, 0])
    buf.add(100, [1, 0, 0], [1, 0, 0, 0])
    assert buf.at(100).status == "sample"
    assert buf.at(150).position_ned[0] == pytest.approx(1.5)


def test_outside_the_samples_is_none_unless_extrapolation_allowed():
    buf = PoseBuffer()
    buf.add(1_000, [0, 0, 0], [1, 0, 0, 0])
    buf.add(2_000, [1, 0, 0], [1, 0, 0, 0])
    assert buf.at(5_000) is None
    held = buf.at(5_000, max_extrapolate_ns=10_000)
    assert held.status == "extrapolated" and held.position_ned[0] == 1


def test_no_interpolation_across_a_telemetry_gap():
    buf = PoseBuffer(max_gap_s=0.5)
    buf.add(0, [0, 0, 0], [1, 0, 0, 0])
    buf.add(2_000_000_000, [100, 0, 0], [1, 0, 0, 0])
    assert buf.at(1_000_000_000) is None


def test_wait_at_waits_for_the_bracketing_sample():
    buf = PoseBuffer()
    buf.add(0, [0, 0, 0], [1, 0, 0, 0])

    def later():
        time.sleep(0.1)
        buf.add(100_000_000, [1, 0, 0], [1, 0, 0, 0])

    th = threading.Thread(target=later)
    th.start()
    pose = buf.wait_at(50_000_000, timeout_s=2.0)
    th.join()
    assert pose.status == "interpolated" and pose.position_ned[0] == pytest.approx(0.5)
    # Nothing comes: after the timeout it holds the newest pose, flagged.
    assert buf.wait_at(300_000_000, timeout_s=0.05).status == "extrapolated"
