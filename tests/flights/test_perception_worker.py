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


def test_a_blocking_worker_holds_the_camera_back_instead_of_dropping():
    """Lockstep: ``submit`` waits for the worker, so a camera four times faster than the model loses nothing."""
    est = SlowEstimator(0.02)
    results = []
    w = PerceptionWorker({"slow": est}, results.append, block=True)
    t0 = time.perf_counter()
    for i in range(20):  # offered at 200 Hz: each submit returns once the worker has taken the frame before it
        w.submit(_frame(i))
        time.sleep(0.005)
    counts = w.close(drain=True)
    assert counts.frames_in == counts.frames_inferred == 20 and counts.frames_dropped == 0
    assert est.seen == list(range(20)) and [r.frame.seq for r in results] == list(range(20))
    assert time.perf_counter() - t0 >= 19 * 0.02  # the caller went at the worker's pace


def test_a_blocking_worker_that_is_closed_lets_a_waiting_submit_go():
    est = SlowEstimator(0.3)
    w = PerceptionWorker({"slow": est}, lambda inf: None, block=True)
    w.submit(_frame(0))
    time.sleep(0.05)  # frame 0 is being inferred
    w.submit(_frame(1))  # pending now
    done = threading.Event()
    threading.Thread(target=lambda: (w.submit(_frame(2)), done.set()), daemon=True).start()
    time.sleep(0.05)
    assert not done.is_set()  # waits for frame 1 to be taken
    counts = w.close(drain=False)
    assert done.wait(2.0)  # closing releases it: the flight is ending and nothing may hang on the worker
    assert counts.frames_in == counts.frames_inferred + counts.frames_dropped
