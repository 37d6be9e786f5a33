"""The deployment benchmark behind ``uavdepth models bench`` and ``bench/perception.py``.

For each model, in one process and one after the other on the same input:

* ONNX Runtime CPU fp32 (the reference and ``ort_fps``);
* OpenVINO f32 and bf16 (bf16 only where the CPU has bf16 units), and int8
  (a static QDQ file calibrated on the scenes' calibration frames, by NNCF where
  the ``int8`` extra installed it, else ONNX Runtime's quantiser) on ONNX Runtime
  and OpenVINO when ``int8=True``; ``int8_fps`` / ``int8_abs_rel_vs_fp32`` are the
  fastest int8 backend's, whether or not its accuracy made it ``best``;
* PyTorch eager (``torch.inference_mode``, same thread count) when torch is
  installed.

All of them are opened first and then timed in alternating bursts
(:func:`time_round_robin`), so load from other processes on a shared machine
falls on every backend alike and the ratios stay comparable within a run.

Each backend's accuracy change is recorded next to its speed, on the
:class:`Scenes` given (default: a few synthetic ones, no truth): the mean
relative depth difference from ONNX Runtime fp32 (``abs_rel_vs_fp32``, the
Eigen abs-rel with fp32 as truth, no median scaling), for pose networks the
relative difference of the pose vector; and ``err_over_spread``, the RMS output
difference over the fp32 output's spread across the image (untrained networks
vary little, so abs-rel alone flatters).  With truth depth (``bench/perception.py``
renders sim frames: int8 calibrated on a training world, scored on the held-out
one) each backend also gets ``abs_rel_vs_truth`` (median-scaled, 80 m cap) and
``abs_rel_change_vs_truth``, its difference from ONNX Runtime fp32's: the
issue's measure, as a trained network's output differences on scenes unlike its
training data say little (RTS-Mono-XS int8 at 640x192: 0.097 off fp32 on the
synthetic scenes, within 0.003 of fp32's Abs Rel on rendered ones).  ``best`` is the fastest
backend whose accuracy holds: ``abs_rel_change_vs_truth`` ≤ ``max_change_vs_truth``
(0.005) with truth, else ``abs_rel_vs_fp32`` ≤ ``max_abs_rel`` (0.02).  Latencies
are of the inference call alone (what the backends differ in); FPS = 1000 /
median latency.

Only this module's torch part imports torch, lazily.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flights.common.machine import cpu_model
from perception.card import ModelCard
from perception.metrics import eigen_metrics
from perception.registry import get_card, resolve_onnx, torch_available
from perception.runtime import Postprocessor, Preprocessor
from perception.runtime_backends import (
    OpenVinoBackend,
    OrtBackend,
    cpu_has_bf16,
    gpu_providers_for,
    openvino_installed,
    time_backend,
)


def synthetic_scene(w: int = 480, h: int = 270, seed: int = 0) -> np.ndarray:
    """A deterministic outdoor-looking RGB image: sky gradient, textured ground in perspective, a few boxes."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.float32)
    horizon = int(h * rng.uniform(0.3, 0.5))
    t = np.linspace(0, 1, horizon)[:, None]
    img[:horizon] = (np.array([110, 150, 220]) * (1 - t) + np.array([200, 215, 235]) * t)[:, None, :]
    v = np.arange(horizon, h)[:, None] - horizon + 1.0
    u = np.arange(w)[None, :] - w / 2
    z = 400.0 / v  # depth along the ground grows towards the horizon
    checker = ((np.floor(u * z / 60.0) + np.floor(z / 2.0)) % 2)[..., None]
    img[horizon:] = np.array([70, 110, 60]) + checker * np.array([40, 30, 20]) + rng.normal(0, 8, (h - horizon, w, 1))
    for _ in range(4):
        bw, bh = rng.integers(w // 12, w // 5), rng.integers(h // 8, h // 3)
        x0, y0 = rng.integers(0, w - bw), rng.integers(horizon - bh // 2, h - bh)
        img[y0 : y0 + bh, x0 : x0 + bw] = rng.integers(40, 220, 3)
    return np.clip(img, 0, 255).astype(np.uint8)


@dataclass
class Scenes:
    """What the benchmark runs on: RGB frames for the accuracy check (with truth depth in metres, same size, if
    known) and RGB frames to calibrate the int8 files on."""

    images: list[np.ndarray]
    calibration: list[np.ndarray]
    truth: list[np.ndarray] | None = None
    source: str = "synthetic scenes"
    extra: dict = field(default_factory=dict)  # where they came from, for the JSON


def synthetic_scenes(n: int = 3, n_calibration: int = 16) -> Scenes:
    """The default: deterministic synthetic scenes, no truth (what ``uavdepth models bench`` uses)."""
    return Scenes(
        images=[synthetic_scene(seed=i) for i in range(n)],
        calibration=[synthetic_scene(seed=100 + i) for i in range(n_calibration)],
    )


def _inputs(card: ModelCard, images: list[np.ndarray]) -> tuple[list[np.ndarray], list]:
    """The network inputs (N=1) of ``images`` and their geometries."""
    pre = Preprocessor(card)
    xs, geos = [], []
    for img in images:
        x, geo = pre(img)
        xs.append(x[None])
        geos.append(geo)
    if card.task == "pose":  # a frame pair: the scene and the next one
        xs = [np.concatenate([x, np.roll(x, 4, axis=3)], axis=1) for x in xs]
    return xs, geos


def _abs_rel_vs_truth(card: ModelCard, outs: list[np.ndarray], geos: list, truth: list[np.ndarray]) -> float:
    """Mean per-frame Abs Rel (median-scaled, 80 m cap) of the outputs' depth, at camera size, against ``truth``."""
    post = Postprocessor(card)
    vals = [eigen_metrics(post(o.reshape(o.shape[-2:]), g), t)["abs_rel"] for o, g, t in zip(outs, geos, truth)]
    return float(np.nanmean(vals))


def _accuracy(card: ModelCard, outs: list[np.ndarray], refs: list[np.ndarray]) -> float:
    if card.task == "pose":
        return float(np.mean([np.abs(o - r).sum() / max(np.abs(r).sum(), 1e-12) for o, r in zip(outs, refs)]))
    post = Postprocessor(card)
    vals = []
    for o, r in zip(outs, refs):
        d, dr = post.to_depth(o.reshape(o.shape[-2:])), post.to_depth(r.reshape(r.shape[-2:]))
        ok = np.isfinite(d) & np.isfinite(dr)
        vals.append(float(np.mean(np.abs(d[ok] - dr[ok]) / dr[ok])))
    return float(np.mean(vals))


def _spread_error(outs: list[np.ndarray], refs: list[np.ndarray]) -> float:
    """RMS output difference over the reference output's own spread (std over pixels), mean over inputs.

    Untrained networks give nearly constant disparity, which makes depth abs-rel changes look tiny; this
    ratio shows the precision loss against the variation the network actually produces.
    """
    vals = []
    for o, r in zip(outs, refs):
        spread = float(np.std(r))
        vals.append(float(np.sqrt(np.mean((o - r) ** 2))) / spread if spread > 0 else 0.0)
    return float(np.mean(vals))


def _row(times: list[float]) -> dict:
    p50 = float(np.median(times))
    return {
        "fps": round(1000.0 / p50, 2),
        "p50_ms": round(p50, 2),
        "p95_ms": round(float(np.percentile(times, 95)), 2),
        "min_ms": round(float(np.min(times)), 2),
        "runs": len(times),
    }


class TorchRunner:
    """PyTorch eager on the deploy module (same input, same thread count), with the backends' ``run``."""

    name = "pytorch"

    def __init__(self, card: ModelCard, threads: int):
        import torch

        from perception.export import deploy_module

        torch.set_num_threads(threads)
        self.torch = torch
        self.module = deploy_module(card)

    def run(self, x: np.ndarray) -> np.ndarray:
        with self.torch.inference_mode():
            return self.module(self.torch.from_numpy(x)).numpy()


def time_round_robin(runners: dict, x: np.ndarray, seconds: float, rounds: int = 4, warmup: int = 2) -> dict:
    """Latencies (ms) per runner, timed in ``rounds`` alternating bursts of ``seconds / rounds`` each.

    Alternating spreads any load from other processes over every backend
    instead of penalising whichever ran while the machine was busy.
    """
    for r in runners.values():
        for _ in range(warmup):
            r.run(x)
    times: dict[str, list[float]] = {k: [] for k in runners}
    burst = seconds / rounds
    for _ in range(rounds):
        for label, r in runners.items():
            time.sleep(0.05)  # let the previous backend's spinning worker threads park
            times[label] += time_backend(r, x, seconds=burst, warmup=0, min_runs=2)
    return times


def _int8_file(card: ModelCard, workdir: Path, calibration: list[np.ndarray]) -> tuple[Path, str]:
    """A QDQ int8 export calibrated on ``calibration`` (RGB; needs torch), and the tool that quantised it."""
    from perception.export import export_model

    calib = workdir / "calib"
    calib.mkdir(exist_ok=True)
    import cv2

    for i, img in enumerate(calibration):
        cv2.imwrite(str(calib / f"{i:03d}.png"), np.ascontiguousarray(img[:, :, ::-1]))
    out = workdir / f"{card.name}-int8.onnx"
    report = export_model(card, out, int8=True, calibrate=calib, verify=False)
    return out, report["quantizer"]


def bench_model(
    name: str,
    size: tuple[int, int] = (640, 192),
    threads: int = 2,
    seconds: float = 3.0,
    backends: tuple[str, ...] = ("onnxruntime", "openvino"),
    providers=None,
    with_torch: bool = True,
    int8: bool = False,
    max_abs_rel: float = 0.02,
    log=None,
    scenes: Scenes | None = None,
    max_change_vs_truth: float = 0.005,
) -> dict:
    """Benchmark one model; returns the JSON row (see the module docstring)."""
    say = log or (lambda msg: None)
    scenes = scenes or synthetic_scenes()
    card = get_card(name).at_size(*size)
    path = resolve_onnx(card)
    xs, geos = _inputs(card, scenes.images)
    truth = scenes.truth if card.task != "pose" else None
    x = xs[0]
    errors: dict[str, str] = {}
    runners: dict[str, object] = {}

    def add(label, open_runner):
        say(f"{name}: opening {label}")
        try:
            runners[label] = open_runner()
        except Exception as exc:  # one backend failing on one model must not end the benchmark
            errors[label] = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]

    ort_be = OrtBackend(path, threads, providers)
    ref_label = "onnxruntime-fp32" if ort_be.device == "CPU" else f"onnxruntime-{ort_be.device.lower()}-fp32"
    runners[ref_label] = ort_be
    if "openvino" in backends and openvino_installed():
        add("openvino-fp32", lambda: OpenVinoBackend(path, threads, "fp32"))
        if cpu_has_bf16():
            add("openvino-bf16", lambda: OpenVinoBackend(path, threads, "bf16"))
    if "cuda" in backends:
        add("onnxruntime-cuda-fp32", lambda: OrtBackend(path, threads, gpu_providers_for("cuda")))
    if "tensorrt" in backends:
        add("tensorrt-fp32", lambda: OrtBackend(path, threads, gpu_providers_for("tensorrt"), "fp32"))
        add("tensorrt-fp16", lambda: OrtBackend(path, threads, gpu_providers_for("tensorrt"), "fp16"))
    tmp = None
    int8_quantizer_used = None
    if int8 and torch_available():
        tmp = tempfile.TemporaryDirectory()
        say(f"{name}: int8 export")
        try:
            q, int8_quantizer_used = _int8_file(card, Path(tmp.name), scenes.calibration)
        except Exception as exc:  # record it and go on with the other backends
            errors["int8-export"] = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
            q = None
        if q is not None:
            add("onnxruntime-int8", lambda: OrtBackend(q, threads, ["cpu"]))
            if "openvino" in backends and openvino_installed():
                add("openvino-int8", lambda: OpenVinoBackend(q, threads, "fp32"))
    if with_torch and torch_available():
        add("pytorch-eager", lambda: TorchRunner(card, threads))
    say(f"{name}: timing {', '.join(runners)}")
    times = time_round_robin(runners, x, seconds * len(runners))
    refs = [ort_be.run(xi) for xi in xs]
    rows: dict[str, dict] = {}
    torch_row = None
    for label, runner in runners.items():
        outs = refs if label == ref_label else [runner.run(xi) for xi in xs]
        row = {
            **_row(times[label]),
            "abs_rel_vs_fp32": _accuracy(card, outs, refs),
            "err_over_spread": round(_spread_error(outs, refs), 6),
        }
        if truth is not None:
            row["abs_rel_vs_truth"] = round(_abs_rel_vs_truth(card, outs, geos, truth), 5)
        if label == "pytorch-eager":
            torch_row = {**row, "max_abs_diff_vs_onnx": float(max(np.max(np.abs(o - r)) for o, r in zip(outs, refs)))}
        else:
            rows[label] = row
    if tmp is not None:
        tmp.cleanup()
    if truth is not None:
        for r in rows.values():
            r["abs_rel_change_vs_truth"] = round(r["abs_rel_vs_truth"] - rows[ref_label]["abs_rel_vs_truth"], 5)
        ok = {k: r for k, r in rows.items() if r["abs_rel_change_vs_truth"] <= max_change_vs_truth}
    else:
        ok = {k: r for k, r in rows.items() if r["abs_rel_vs_fp32"] <= max_abs_rel}
    best = max(ok, key=lambda k: ok[k]["fps"])
    ort = rows[ref_label]
    int8_rows = {k: r for k, r in rows.items() if k.endswith("-int8")}
    int8_best = max(int8_rows, key=lambda k: int8_rows[k]["fps"]) if int8_rows else None
    return {
        "params_m": round(card.params_m, 3),
        "gflops": card.gflops,
        "weights": card.weights.status,
        "ort_fps": ort["fps"],
        "ort_p50_ms": ort["p50_ms"],
        "ort_p95_ms": ort["p95_ms"],
        "torch_fps": torch_row["fps"] if torch_row else None,
        "torch_p95_ms": torch_row["p95_ms"] if torch_row else None,
        "best_fps": rows[best]["fps"],
        "best_backend": best,
        "best_abs_rel_vs_fp32": rows[best]["abs_rel_vs_fp32"],
        # the fastest int8 backend, whether or not its accuracy let it be "best"
        "int8_fps": int8_rows[int8_best]["fps"] if int8_best else None,
        "int8_backend": int8_best,
        "int8_abs_rel_vs_fp32": int8_rows[int8_best]["abs_rel_vs_fp32"] if int8_best else None,
        "int8_quantizer": int8_quantizer_used if int8_best else None,
        **(
            {
                "fp32_abs_rel_vs_truth": ort["abs_rel_vs_truth"],
                "best_abs_rel_change_vs_truth": rows[best]["abs_rel_change_vs_truth"],
                "int8_abs_rel_vs_truth": int8_rows[int8_best]["abs_rel_vs_truth"] if int8_best else None,
                "int8_abs_rel_change_vs_truth": int8_rows[int8_best]["abs_rel_change_vs_truth"] if int8_best else None,
            }
            if truth is not None
            else {}
        ),
        "backends": rows,
        "errors": errors,
    }


def environment() -> dict:
    import onnxruntime

    info = {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "onnxruntime": onnxruntime.__version__,
        "bf16_units": cpu_has_bf16(),
        # other processes' load while we ran: on a shared machine read the FPS with it
        "loadavg_1m": round(os.getloadavg()[0], 2),
    }
    if openvino_installed():
        import openvino

        info["openvino"] = openvino.__version__
    return info


def run(
    models: list[str],
    size: tuple[int, int],
    threads: int,
    seconds: float,
    backends=("onnxruntime", "openvino"),
    providers=None,
    with_torch=True,
    int8=False,
    log=None,
    scenes: Scenes | None = None,
) -> dict:
    t0 = time.perf_counter()
    scenes = scenes or synthetic_scenes()
    out = {
        name: bench_model(
            name, size, threads, seconds, tuple(backends), providers, with_torch, int8, log=log, scenes=scenes
        )
        for name in models
    }
    return {
        "models": out,
        "scenes": {
            "source": scenes.source,
            "images": len(scenes.images),
            "calibration": len(scenes.calibration),
            "truth": scenes.truth is not None,
            **scenes.extra,
        },
        "size": "{}x{}".format(*size),
        "threads": threads,
        "env": environment(),
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def table(result: dict):
    """A rich table like the paper's deployment table."""
    from rich.table import Table

    t = Table(title=f"Depth networks at {result['size']}, {result['threads']} threads ({result['env']['cpu']})")
    with_truth = bool(result.get("scenes", {}).get("truth"))
    cols = ["model", "weights", "params M", "GFLOPs", "backend", "FPS", "p50 ms", "p95 ms", "Δ abs-rel vs fp32"]
    cols += ["Abs Rel vs truth", "Δ Abs Rel"] if with_truth else []
    for col in cols:
        t.add_column(col, justify="left" if col in ("model", "weights", "backend") else "right")
    for name, m in result["models"].items():
        first = True
        rows = list(m["backends"].items())
        if m["torch_fps"] is not None:
            rows.append(
                ("pytorch-eager", {"fps": m["torch_fps"], "p50_ms": 1000 / m["torch_fps"], "p95_ms": m["torch_p95_ms"]})
            )
        for label, r in rows:
            star = " *" if label == m["best_backend"] else ""
            dr = r.get("abs_rel_vs_fp32")
            t.add_row(
                name if first else "",
                m["weights"] if first else "",
                f"{m['params_m']:.2f}" if first else "",
                f"{m['gflops']:.2f}" if first else "",
                label + star,
                f"{r['fps']:.1f}",
                f"{r['p50_ms']:.1f}",
                f"{r['p95_ms']:.1f}",
                "" if dr is None else f"{dr:.2e}",
                *(
                    [
                        "" if r.get(k) is None else f"{r[k]:+.4f}" if k.endswith("change_vs_truth") else f"{r[k]:.4f}"
                        for k in ("abs_rel_vs_truth", "abs_rel_change_vs_truth")
                    ]
                    if with_truth
                    else []
                ),
            )
            first = False
        t.add_section()
    return t
