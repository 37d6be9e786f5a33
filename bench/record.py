"""Benchmark of the flight record: depth codecs, sustained write rate, flight-loop blocking, and replay vs bare inference.

* ``kb_per_frame`` / ``write_fps_by_codec`` / ``log16_vs_32fc1_size_ratio`` /
  ``log16z_vs_log16_size_ratio`` / ``depth_max_rel_err`` — the record's depth codecs
  (:mod:`flights.record.codecs`) on frames the sim renders along a demo-like loop
  over world 7 at 640×192: each frame is a JPEG image, the truth depth and
  RTS-Mono-XS's depth at its card's 320x96, as ``fly`` stores it (or, without
  the perception package, a smoothed, scaled truth at half size), written with ``log16z`` (the default), ``log16`` and ``32FC1`` (12
  mantissa bits) in the same run.  ``depth_max_rel_err`` is the largest relative
  error of any finite depth read back from the log16z and log16 records (the
  bound is ``DEPTH_MAX_REL_ERROR``); ``depth_encode_ms_per_map`` the encoder's time.
* ``write_fps`` — 640×192 frames (JPEG image + log16 depth) per second the
  background writer sustains, from the first ``log_*`` to the closed file,
  and ``write_kb_per_frame`` the file size per frame; ``write_zstd_*`` the same
  with zstd chunks instead of the default lz4.
* ``loop_30hz_*`` — a 30 Hz loop on the main thread that logs one frame per
  tick while the writer is saturated: the slowest ``log_*`` call and the
  worst lateness of a tick (the writer must never stall the flight loop).
* ``replay_fps_vs_bench: {MODEL: ...}`` (``replay_vs_infer``: the lowest) —
  ``uavdepth replay``'s frames/s, decode and write included, divided by the bare
  ``infer_batch`` frames/s of the same model on the same 640x192 frames, measured
  on either side of it, the median of five such rounds (target ≥ 0.9), for
  RTS-Mono-XS and Lite-Mono at their cards' size, when the perception package
  is importable (:func:`bench_replay`).
* ``flight_model_fps_vs_bench`` — the depth worker's model FPS in a one-minute
  ``fly --sim`` flight (640x192 camera at 10 Hz, RTS-Mono-XS) divided by the same
  model's bench FPS measured before and after it (target ≥ 0.8), and
  ``flight_model_fps_vs_paced_bench`` against the bare model called at the
  camera's rate, with the flight's drop fraction (:func:`bench_flight`).

Run: ``.venv/bin/python bench/record.py [--only NAME,...]`` (codecs, write, loop, replay, flight); the last stdout
line is one JSON object.
"""

from __future__ import annotations

import functools
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flights.record import RecordReader, RecordWriter  # noqa: E402

W, H = 640, 192


def _frames(n_distinct: int = 8):
    """Camera-like content: smooth gradients plus texture (JPEG compresses it like a real scene)."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:H, 0:W]
    out = []
    for i in range(n_distinct):
        base = (np.sin(xx / (17 + i)) * 60 + yy / H * 120 + 40).astype(np.float32)
        img = np.clip(base[..., None] + rng.normal(0, 12, (H, W, 3)), 0, 255).astype(np.uint8)
        depth = (5 + 60 * (1 - yy / H) + rng.normal(0, 0.5, (H, W))).astype(np.float32)
        out.append((img, depth))
    return out


def _rendered_frames(n: int) -> tuple[list, str]:
    """(rgb, truth depth, model depth) along a demo-like loop over world 7, and where the model depth came from."""
    from bench.render import flight_poses
    from flights.common.types import Intrinsics
    from sim.city import build_city
    from sim.render import Renderer

    K = Intrinsics.from_hfov(W, H, np.deg2rad(90)).K
    with Renderer(build_city(7), W, H) as r:
        views = [r.render(K, p) for p in flight_poses(n)]
    try:
        from perception import load_estimator

        # at its card's size, stored as fly stores it: the network's own map (320x96 for a 640x192 camera)
        est = load_estimator("rtsmono-xs", backend="auto", threads=2)
        models = [res.native_m for res in est.infer_batch([rgb for rgb, _ in views], batch_size=8)]
        source = "rtsmono-xs"
    except Exception as exc:  # no perception package / model: a smooth stand-in of the same range
        import cv2

        models = [cv2.resize(cv2.GaussianBlur(np.where(np.isfinite(d), d, 300.0), (9, 9), 3) * 0.8, (W // 2, H // 2))
                  for _, d in views]  # fmt: skip
        source = f"blurred truth ({type(exc).__name__})"
    return [(rgb, d, np.asarray(m, np.float32)) for (rgb, d), m in zip(views, models)], source


def bench_codecs(tmp: Path, n: int = 120, repeat: int = 3) -> dict:
    """log16z (the default) against log16 and 32FC1 (12 mantissa bits) on the same rendered frames, in one run."""
    from flights.record.codecs import DEPTH_MAX_REL_ERROR

    frames, source = _rendered_frames(n)
    kb, fps, err = {}, {}, 0.0
    for codec in ("log16z", "log16", "32FC1"):
        path = tmp / f"codec-{codec}.mcap"
        w = RecordWriter(path, queue_size=64, block_when_full=True, depth_codec=codec)
        t0 = time.perf_counter()
        for i in range(n * repeat):
            rgb, truth, model = frames[i % n]
            t = i * 200_000_000
            w.log_image(t, rgb)
            w.log_truth_depth(t, truth)
            w.log_depth("rtsmono-xs", t, model)
        w.close()
        fps[codec] = round(n * repeat / (time.perf_counter() - t0), 1)
        kb[codec] = round(path.stat().st_size / (n * repeat) / 1e3, 1)
        if codec in ("log16z", "log16"):
            for k, f in enumerate(RecordReader(path).frames()):
                _, truth, model = frames[k % n]
                for got, want in ((f.truth_depth, truth), (f.depths["rtsmono-xs"], model)):
                    ok = np.isfinite(want) & (want >= 0.01)
                    assert np.array_equal(np.isposinf(got), np.isposinf(want))
                    rel = np.abs(got[ok].astype(np.float64) / want[ok].astype(np.float64) - 1.0)
                    err = max(err, float(rel.max(initial=0.0)))
    # one depth map on its own: log16's PNG against 32FC1's 12-bit float32 through lz4 (what a chunk does to it)
    import lz4.frame

    from flights.record import codecs, round_mantissa
    from flights.record.codecs import LOG16Z_TRUTH_ZSTD_LEVEL, LOG16Z_ZSTD_LEVEL, encode_log16

    per_map, encode_ms = {}, {}
    for name, k, level in (("truth", 1, LOG16Z_TRUTH_ZSTD_LEVEL), ("model", 2, LOG16Z_ZSTD_LEVEL)):
        maps = [f[k] for f in frames]
        encode_log16z = functools.partial(codecs.encode_log16z, level=level)  # at the level the writer uses
        for codec, fn in (("log16z", encode_log16z), ("log16", encode_log16)):
            t0 = time.perf_counter()
            for d in maps:
                fn(d)
            encode_ms[f"{name}_{codec}"] = round((time.perf_counter() - t0) / len(maps) * 1e3, 2)
        per_map[name] = {
            "log16z": round(float(np.mean([len(encode_log16z(d)) for d in maps])) / 1e3, 1),
            "log16": round(float(np.mean([len(encode_log16(d)) for d in maps])) / 1e3, 1),
            "32FC1": round(
                float(np.mean([len(lz4.frame.compress(round_mantissa(d, 12).tobytes())) for d in maps])) / 1e3, 1
            ),  # fmt: skip
        }
    return {
        "kb_per_frame": kb,
        "depth_kb_per_map": per_map,
        "depth_encode_ms_per_map": encode_ms,
        "log16_vs_32fc1_size_ratio": round(kb["32FC1"] / kb["log16"], 2),
        "log16z_vs_log16_size_ratio": round(kb["log16"] / kb["log16z"], 2),
        "write_fps_by_codec": fps,
        "depth_max_rel_err": err,
        "depth_max_rel_err_bound": DEPTH_MAX_REL_ERROR,
        "codec_frames": f"{n} rendered {W}x{H} views of world 7 x{repeat}: jpeg + truth + {source} depth",
    }


def bench_write(tmp: Path, n: int = 600) -> dict:
    """The default (lz4) writer, and zstd in the same run for the size/speed trade."""
    frames = _frames()
    out = {}
    for compression in ("lz4", "zstd"):
        path = tmp / f"write-{compression}.mcap"
        w = RecordWriter(path, queue_size=64, block_when_full=True, compression=compression)
        t0 = time.perf_counter()
        for i in range(n):
            img, depth = frames[i % len(frames)]
            t = i * 33_333_333
            w.log_image(t, img)
            w.log_depth("bench", t, depth)
        w.close()
        elapsed = time.perf_counter() - t0
        size = path.stat().st_size
        assert RecordReader(path).frame_count == n
        key = "write" if compression == "lz4" else f"write_{compression}"
        out[f"{key}_fps"] = round(n / elapsed, 1)
        out[f"{key}_kb_per_frame"] = round(size / n / 1e3, 1)
    return out


def bench_loop(tmp: Path, seconds: float = 4.0) -> dict:
    """A 30 Hz loop logs a frame per tick while a second producer keeps the writer saturated."""
    import threading

    frames = _frames()
    w = RecordWriter(tmp / "loop.mcap", queue_size=256)
    stop = threading.Event()

    def flood():
        i = 0
        while not stop.is_set():
            img, depth = frames[i % len(frames)]
            w.log_image(10**12 + i, img)
            w.log_depth("flood", 10**12 + i, depth)
            i += 1
            if w.pending() > 128:
                time.sleep(0.001)

    th = threading.Thread(target=flood, daemon=True)
    th.start()
    period = 1 / 30
    worst_call = worst_late = 0.0
    ticks = int(seconds * 30)
    start = time.perf_counter()
    for k in range(ticks):
        target = start + k * period
        now = time.perf_counter()
        if now < target:
            time.sleep(target - now)
        worst_late = max(worst_late, time.perf_counter() - target)
        img, depth = frames[k % len(frames)]
        c0 = time.perf_counter()
        w.log_image(k * 33_333_333, img)
        w.log_depth("loop", k * 33_333_333, depth)
        worst_call = max(worst_call, time.perf_counter() - c0)
    stop.set()
    th.join()
    w.close()
    return {
        "loop_30hz_log_call_max_ms": round(worst_call * 1e3, 2),
        "loop_30hz_late_max_ms": round(worst_late * 1e3, 2),
        "loop_30hz_ticks": ticks,
        "flood_dropped": w.dropped,  # the flooding producer overran the queue (by design)
    }


def _one_frame(est) -> np.ndarray:
    """A (1, 3, H, W) input at the estimator's network size: what ``uavdepth models bench`` times."""
    w, h = est.card.input.size
    return np.random.default_rng(0).random((1, 3, h, w), dtype=np.float32)


def _models_bench_ms(est, x: np.ndarray, seconds: float) -> float:
    """Median ms of the bare backend on ``x``, one frame per call back to back, as ``uavdepth models bench``."""
    from perception.runtime_backends import time_backend

    return float(np.median(time_backend(est.backend, x, seconds=seconds)))


def bench_replay(
    tmp: Path, n: int = 120, rounds: int = 5, models: tuple[str, ...] = ("rtsmono-xs", "litemono")
) -> dict:
    """``uavdepth replay`` of 640x192 frames against bare ``infer_batch``, each model at its card's size.

    This machine's speed drifts by a third within a minute, so one replay against one bare run says more about
    the drift than about replay.  Bare runs and replays alternate (bare, replay, bare, replay, ..., bare), each
    replay is divided by the mean of the bare runs on either side of it, and the median of those ``rounds``
    ratios is the figure; ``replay_best_vs_best`` (fastest replay over fastest bare run) is the same question
    asked of the quietest moments, and the per-round spread is kept so the noise is visible.
    """
    try:
        from perception import load_estimator
    except ImportError as exc:
        return {"replay_vs_infer": None, "replay_note": f"perception not available: {exc}"}
    from flights.replay import replay

    frames = _frames()
    src = tmp / "src.mcap"
    with RecordWriter(src, block_when_full=True) as w:
        for i in range(n):
            w.log_image(i * 100_000_000, frames[i % len(frames)][0])
    images = [frames[i % len(frames)][0] for i in range(n)]
    ratio, best, spread, vs_single, fps = {}, {}, {}, {}, {}
    for model in models:
        est = load_estimator(model, backend="auto", threads=2)
        est.infer_batch(images[:8])  # warm-up

        def bare(est=est) -> float:
            t0 = time.perf_counter()
            for k in range(0, n, 8):
                est.infer_batch(images[k : k + 8])
            return n / (time.perf_counter() - t0)

        x1 = _one_frame(est)

        def models_bench(est=est, x1=x1) -> float:
            return 1000.0 / _models_bench_ms(est, x1, seconds=3.0)

        single = [models_bench()]
        bares, replays = [bare()], []
        for r in range(rounds):
            t0 = time.perf_counter()
            replay(src, [model], tmp / f"replayed-{model}-{r}.mcap", batch=8, progress=False, estimators={model: est})
            replays.append(n / (time.perf_counter() - t0))
            bares.append(bare())
        single.append(models_bench())
        per_round = [rep / ((bares[k] + bares[k + 1]) / 2) for k, rep in enumerate(replays)]
        ratio[model] = round(float(np.median(per_round)), 3)
        best[model] = round(max(replays) / max(bares), 3)
        spread[model] = [round(min(per_round), 3), round(max(per_round), 3)]
        vs_single[model] = round(float(np.median(replays)) / float(np.mean(single)), 3)
        fps[model] = {"replay": round(float(np.median(replays)), 2), "infer_batch": round(float(np.median(bares)), 2),
                      "models_bench": [round(v, 2) for v in single]}  # fmt: skip
    return {
        "replay_vs_infer": min(ratio.values()),
        "replay_fps_vs_bench": ratio,  # the name: replay FPS over bare inference FPS, per model (median)
        "replay_best_vs_best": best,
        "replay_ratio_range": spread,
        "replay_fps_vs_models_bench": vs_single,
        "replay_fps": fps,
    }


FLIGHT_SPEC = """
name: bench-flight
mission:
  home: {lat: 47.397742, lon: 8.545594, alt: 488.0}
  cruise_speed: 6.0
  route:
    - {type: takeoff, alt: 20}
    - {type: waypoint, north: 60, east: 0, alt: 20}
    - {type: waypoint, north: 60, east: 40, alt: 20}
    - {type: land}
vehicle:
  connect: udpin://127.0.0.1:14540
  sim: {speed: 1, seed: 3}
camera: {source: sim, width: 640, height: 192, rate_hz: 10}
perception: {models: [rtsmono-xs], threads: 2}
record: {out: OUT}
"""


def _paced_ms(backend, x: np.ndarray, rate_hz: float, seconds: float = 5.0) -> float:
    """Median latency of ``backend.run(x)`` called at ``rate_hz`` (idle between calls), as a camera paces the worker."""
    period, times = 1.0 / rate_hz, []
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        t0 = time.perf_counter()
        backend.run(x)
        t1 = time.perf_counter()
        times.append((t1 - t0) * 1e3)
        time.sleep(max(0.0, period - (t1 - t0)))
    return float(np.median(times))


def bench_flight(tmp: Path, seconds: float = 60.0, model: str = "rtsmono-xs") -> dict:
    """A `fly --sim` flight with the model on every frame it can take, against the bare backend timed beside it.

    The depth worker's FPS is 1000 / its mean inference latency (the ``infer`` part of each frame's stats;
    ``total`` adds pre- and post-processing).  The bench FPS is :func:`perception.runtime_backends.time_backend`
    on the same file, backend and threads, as ``uavdepth models bench`` times it, before and after the flight
    (the mean of the two medians: this machine's speed drifts).  ``paced_bench_model_fps`` times the same
    backend called at the flight camera's 10 Hz with nothing else running: the latency a worker that idles
    between frames gets (its threads sleep and wake each frame), which no thread budget removes.
    """
    import subprocess

    try:
        from perception import load_estimator
    except ImportError as exc:
        return {"flight_model_fps_vs_bench": None, "flight_note": f"perception not available: {exc}"}
    est = load_estimator(model, backend="auto", threads=2)
    x = _one_frame(est)
    before_ms = _models_bench_ms(est, x, seconds=5.0)
    paced_ms = _paced_ms(est.backend, x, rate_hz=10.0)
    out = tmp / "flight"
    spec = tmp / "flight.yaml"
    spec.write_text(FLIGHT_SPEC.replace("OUT", str(out)))
    cmd = [sys.executable, "-m", "flights", "fly", str(spec), "--sim", "--timeout", str(seconds)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 120)
    if proc.returncode != 0:
        return {"flight_model_fps_vs_bench": None, "flight_note": proc.stderr.strip().splitlines()[-1:]}
    after_ms = _models_bench_ms(est, x, seconds=5.0)
    rec = RecordReader(out / "record.mcap")
    stats = [m.decoded for m in rec.messages([f"/depth/{model}/stats"])][3:]  # past the first, warming frames
    infer_ms = float(np.mean([s["latency_ms"]["infer"] for s in stats]))
    infer_p50_ms = float(np.median([s["latency_ms"]["infer"] for s in stats]))  # robust to a noisy neighbour's burst
    total_ms = float(np.mean([s["latency_ms"]["total"] for s in stats]))
    summary = rec.metadata["summary"]
    bench_ms = (before_ms + after_ms) / 2
    return {
        "flight_model_fps_vs_bench": round(bench_ms / infer_ms, 3),
        "flight_model_fps_vs_paced_bench": round(paced_ms / infer_ms, 3),
        "flight_model_fps": round(1000 / infer_ms, 2),
        "flight_model_fps_p50": round(1000 / infer_p50_ms, 2),
        "flight_model_fps_with_pre_post": round(1000 / total_ms, 2),
        "bench_model_fps": round(1000 / bench_ms, 2),
        "bench_model_fps_before_after": [round(1000 / before_ms, 2), round(1000 / after_ms, 2)],
        "paced_bench_model_fps": round(1000 / paced_ms, 2),
        "flight_frames": int(summary["frames"]),
        "flight_frames_dropped_fraction": round(int(summary["frames_dropped"]) / max(1, int(summary["frames"])), 3),
        "flight_backend": est.backend_label,
    }


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench-record-"))
    parts = {"codecs": bench_codecs, "write": bench_write, "loop": bench_loop, "replay": bench_replay,
             "flight": bench_flight}  # fmt: skip
    only = sys.argv[sys.argv.index("--only") + 1].split(",") if "--only" in sys.argv else list(parts)
    try:
        out = {}
        for name in only:
            out.update(parts[name](tmp))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out["frame"] = f"{W}x{H} jpeg + log16z depth"
    print(json.dumps(out))


if __name__ == "__main__":
    main()
