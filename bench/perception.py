"""Deployment benchmark of the depth networks (the paper's deployment table) — run on its own.

    .venv/bin/python bench/perception.py [--models rtsmono-xs litemono] [--size 640x192] [--threads 2]

For each model: params, GFLOPs, FPS and latency p50/p95 on ONNX Runtime CPU
fp32, OpenVINO f32 / bf16 / int8, ONNX Runtime int8 and PyTorch eager, all in
this one run, with each backend's accuracy change against ONNX Runtime fp32
(see perception/bench.py).  The frames are the sim's (``--scenes sim``, the
default): the int8 files are calibrated on 32 views of training world 1 and
every backend is scored on 16 views of the held-out world 7 against the
renderer's truth depth (Abs Rel, median-scaled: ``abs_rel_vs_truth``, and its
change from fp32, ``int8_abs_rel_change_vs_truth``; the speed issue's bound is
0.005), all rendered as the training data's camera sees them (480x270, 90°
hfov).  ``--scenes synthetic`` uses ``uavdepth models bench``'s synthetic
scenes, which have no truth.  Prints a table on stderr-free stdout, then, as the
last line, one JSON object::

    {"models": {NAME: {"params_m", "gflops", "ort_fps", "ort_p95_ms", "torch_fps", "best_fps", "best_backend", ...}}, ...}

Targets (2 cores, 640x192): RTS-Mono-XS best_fps >= 30 and our runtime >= 2x PyTorch eager
(the first wave's), and best_fps >= 60 (the speed issue's: it needs a CPU with AMX or VNNI for
int8); the summary lists both ratios for every model ("speedup_vs_torch" = best_fps / torch_fps).
Each model runs with the weights its card names (the table's "weights" column: trained for the
shipped defaults, untrained for the rest, whose accuracy changes are only indicative).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception import bench  # noqa: E402
from perception.registry import BUILTIN_NAMES, parse_size  # noqa: E402

CAMERA = (480, 270)  # the training data's camera (flights/training_data.py), 90° hfov
CALIBRATION_WORLD, HELDOUT_WORLD = 1, 7


def sim_scenes(n: int = 16, n_calibration: int = 32) -> bench.Scenes:
    """Views rendered by the sim: calibration on a training world, accuracy on the held-out one, with truth."""
    import numpy as np

    from bench.render import flight_poses
    from flights.common.types import Intrinsics
    from sim.city import build_city
    from sim.render import Renderer

    K = Intrinsics.from_hfov(*CAMERA, np.deg2rad(90)).K
    with Renderer(build_city(HELDOUT_WORLD), *CAMERA) as r:
        views = [r.render(K, p) for p in flight_poses(n)]
    with Renderer(build_city(CALIBRATION_WORLD), *CAMERA) as r:
        # 30 m higher than the held-out loop: world 1's towers reach above it
        calibration = [r.render(K, p)[0] for p in flight_poses(n_calibration, up=30.0)]
    return bench.Scenes(
        images=[rgb for rgb, _ in views],
        truth=[depth for _, depth in views],
        calibration=calibration,
        source="sim",
        extra={
            "camera": "{}x{}".format(*CAMERA),
            "heldout_world": HELDOUT_WORLD,
            "calibration_world": CALIBRATION_WORLD,
        },
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=list(BUILTIN_NAMES))
    ap.add_argument("--size", default="640x192")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=2.0, help="timing per backend and model")
    ap.add_argument("--no-int8", action="store_true", help="skip the int8 exports (they need a calibration pass)")
    ap.add_argument("--scenes", choices=("sim", "synthetic"), default="sim",
                    help="rendered sim views with truth (default), or synthetic scenes without")  # fmt: skip
    args = ap.parse_args()
    scenes = sim_scenes() if args.scenes == "sim" else bench.synthetic_scenes()
    result = bench.run(
        args.models,
        parse_size(args.size),
        args.threads,
        args.seconds,
        int8=not args.no_int8,
        log=lambda msg: print(f"  {msg}", file=sys.stderr, flush=True),
        scenes=scenes,
    )
    from rich.console import Console

    Console(width=160).print(bench.table(result))
    for m in result["models"].values():
        m["speedup_vs_torch"] = round(m["best_fps"] / m["torch_fps"], 2) if m["torch_fps"] else None
        m["ort_speedup_vs_torch"] = round(m["ort_fps"] / m["torch_fps"], 2) if m["torch_fps"] else None
    xs = result["models"].get("rtsmono-xs")
    if xs:
        result["targets"] = {
            "rtsmono-xs_best_fps>=30": xs["best_fps"] >= 30,
            "rtsmono-xs_runtime>=2x_torch": bool(xs["speedup_vs_torch"] and xs["speedup_vs_torch"] >= 2),
            "rtsmono-xs_best_fps>=60": xs["best_fps"] >= 60,
        }
        if xs.get("int8_abs_rel_change_vs_truth") is not None:
            result["targets"]["rtsmono-xs_int8_abs_rel_within_0.005_of_fp32"] = (
                abs(xs["int8_abs_rel_change_vs_truth"]) <= 0.005
            )
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
