"""The perception worker drops stale frames when inference is slower than the camera, and the counts add up."""

import threading
import time

import numpy as np

from flights.common.types import Frame, Intrinsics
from flights.perception_worker import PerceptionWorker


class SlowEstimator:
    """A real computation that takes ~40 ms per frame (slower than a 100 Hz camera)."""

    def __init__(self, seconds=0.04):
        self.seconds = seconds
        self.seen = []

    def infer(self, rgb):
        t_end = time.perf_counter() + self.seconds
        self.seen.append(int(rgb[0, 0, 0]))
        while time.perf_counter() < t_end:
            pass
        return {"depth_m": np.full(rgb.shape[:2], 5.0, np.float32)}


class BrokenEstimator:
    def infer(self, rgb):
        raise RuntimeError("session lost")


def _frame(i):
    img = np.full((8, 8, 3), i % 256, np.uint8)
    return Frame(i * 10_000_000, img, Intrinsics.from_hfov(8, 8, 1.0), seq=i)


def test_slow_model_drops_stale_frames_and_counts_add_up():
    est = SlowEstimator()
    results, dropped = [], []
    lock = threading.Lock()

    def on_result(inf):
        with lock:
            results.append(inf)

    def on_dropped(frame, counts):
        with lock:
            dropped.append(frame.seq)

    w = PerceptionWorker({"slow": est, "broken": BrokenEstimator()}, on_result, on_dropped)
    for i in range(60):  # 100 Hz camera
        w.submit(_frame(i))
        time.sleep(0.01)
    counts = w.close(drain=True)
    assert counts.frames_in == 60
    assert counts.frames_dropped > 20  # at 40 ms/frame only ~1 in 4 can be inferred
    assert counts.frames_inferred + counts.frames_dropped == 60
    assert len(results) == counts.frames_inferred and len(dropped) == counts.frames_dropped
    seqs = sorted([r.frame.seq for r in results] + dropped)
    assert seqs == list(range(60))  # every frame ends exactly once
    assert results[-1].frame.seq == 59  # drained: the newest frame is inferred, not dropped
    assert all("slow" in r.results and "broken" not in r.results for r in results)
    assert "session lost" in w.errors["broken"]
    assert results[-1].counts.frames_inferred == counts.frames_inferred


def test_close_without_drain_drops_the_pending_frame():
    est = SlowEstimator(0.2)
    w = PerceptionWorker({"slow": est}, lambda inf: None)
    w.submit(_frame(0))
    time.sleep(0.05)  # frame 0 is in inference
    w.submit(_frame(1))  # pending
    counts = w.close(drain=False)
    assert (counts.frames_in, counts.frames_inferred, counts.frames_dropped) == (2, 1, 1)
