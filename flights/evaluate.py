"""``uavdepth eval``: one depth model on a benchmark — the Eigen table over flight records with truth, or KITTI.

:func:`evaluate` runs a model (a registered name, an ``.onnx`` path, or a
:class:`~perception.runtime.DepthEstimator`) on every frame (every Nth with
``every``) of its data and averages the per-frame Eigen metrics of
:mod:`perception.metrics` (Abs Rel, Sq Rel, RMSE, RMSE log, δ<1.25, δ<1.25²,
δ<1.25³) over all frames pooled.  Predictions are scaled per frame by the
median ratio against truth (default) or used as they are (``metric=True``),
then clipped to [1e-3, 80] m.  Beside them it scores the constant-depth
baseline (one value everywhere, median-scaled) on the same pixels, so the table
shows how far a model is above "no information".  With ``depth_bins`` (edges
in metres between the two limits, e.g. 10, 20, 40) it also gives Abs Rel and
δ<1.25 of both per range of truth depth, pooled over all frames' pixels
(:func:`perception.metrics.pool_depth_bins`): where a model beats the constant
and where it does not.

Data:

* flight records (``.mcap``, or a folder of them) with ``/truth/depth``: valid
  pixels are those whose truth is finite and in [1e-3, 80] m;
* a KITTI raw folder (:mod:`flights.kitti`) with an optional Eigen split
  file: truth from the Velodyne scan projected into the camera, scored inside
  the Garg crop with Monodepth2's strict range 1e-3 < d* < 80 m
  (:func:`perception.metrics.kitti_mask`).

A prediction at another resolution than its truth is resized (bilinear) to it.
The model runs in fp32 unless ``precision`` says otherwise (OpenVINO's bf16
changes the numbers a little).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flights.common.errors import UserError
from flights.common.jsonable import jsonable
from flights.progress import ProgressBar

CAP_M, MIN_DEPTH_M = 80.0, 1e-3


@dataclass
class _Source:
    """Frames of one dataset: ``count`` for the progress bar, ``samples()`` -> (RGB, truth, extra mask or None)."""

    label: str
    count: int
    samples: Callable[[], Iterator[tuple[np.ndarray, np.ndarray, np.ndarray | None]]]


def _record_source(path: Path, every: int, min_height: float = 0.0) -> _Source:
    from flights.record import RecordReader

    reader = RecordReader(path)
    reader.require_frames("evaluate")
    if not reader.has_truth:
        raise UserError(
            f"{reader.path}: no /truth/depth in this record (a real flight?); eval needs truth depth — "
            f"compare the record's models against one of them with `uavdepth compare {reader.path} --reference MODEL`"
        )

    def samples() -> Iterator:
        for frame in reader.frames(models=[], every=every, truth=True):
            if frame.truth_depth is None:
                continue
            pose = frame.truth_pose or frame.pose
            if min_height and (pose is None or -float(pose[0][2]) < min_height):
                continue  # on the ground, taking off or landing: not what a flight's depth is judged on
            yield frame.image, frame.truth_depth, None

    return _Source(str(reader.path), math.ceil(reader.frame_count / every), samples)


def _kitti_source(root: Path, split: Path | None, every: int) -> _Source:
    from flights import kitti
    from perception.metrics import kitti_mask

    frames = kitti.read_split(Path(split), root) if split else kitti.find_frames(root)
    if not frames:
        raise UserError(f"{root}: a KITTI raw folder, but no image_02 frame has a velodyne_points/data/*.bin scan")
    frames = frames[::every]

    def samples() -> Iterator:
        for frame in frames:
            rgb, gt = frame.load()
            yield rgb, gt, kitti_mask(gt, CAP_M, MIN_DEPTH_M)

    return _Source(str(root), len(frames), samples)


def _sources(data, split, every: int, min_height: float = 0.0) -> list[_Source]:
    from flights import kitti

    paths = [Path(p) for p in ([data] if isinstance(data, (str, Path)) else data)]
    if not paths:
        raise UserError("--data: give at least one record (.mcap), folder of records, or KITTI raw folder")
    records: list[Path] = []
    kitti_roots: list[Path] = []
    for p in paths:
        if not p.exists():
            raise UserError(f"--data {p}: no such file or folder")
        if p.is_file():
            records.append(p)
        elif found := sorted(p.rglob("*.mcap")):  # a folder of records, at any depth (as train's --data reads it)
            records += found
        elif kitti.drive_folders(p):
            kitti_roots.append(p)
        else:
            raise UserError(
                f"--data {p}: neither a folder of flight records (*.mcap) nor a KITTI raw folder "
                "(DATE/DATE_drive_NNNN_sync/image_02/data/*.png with the calib_*.txt files in DATE/)"
            )
    if split is not None and len(kitti_roots) != 1:
        raise UserError(f"--split {split}: names KITTI frames; give exactly one KITTI raw folder as --data")
    return [_record_source(r, every, min_height) for r in records] + [
        _kitti_source(k, split, every) for k in kitti_roots
    ]


def _resize_to(depth: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    if depth.shape == shape:
        return depth
    import cv2

    return cv2.resize(depth, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def evaluate(
    model,
    data,
    *,
    metric: bool = False,
    every: int = 1,
    split: str | Path | None = None,
    backend: str = "auto",
    input_size: tuple[int, int] | None = None,
    threads: int | None = None,
    precision: str = "fp32",
    progress: bool = True,
    min_height: float = 0.0,
    depth_bins: tuple[float, ...] | None = None,
) -> dict:
    """The Eigen table of ``model`` on ``data`` (one path or a list); see the module docstring.

    Returns ``{"model", "backend", "data", "scaling", "every", "frames", "frames_without_truth",
    "metrics": {abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3}, "constant_baseline": {...},
    "scale_ratio": {"median", "std"}}`` (scale_ratio: the per-frame median scales; None with ``metric``),
    and with ``depth_bins`` ``"by_depth"``: one row per range, ``{range_m, pixels, share, abs_rel, a1,
    constant_abs_rel, constant_a1}``.
    """
    from perception.metrics import (
        METRIC_NAMES,
        constant_baseline,
        eigen_metrics,
        mean_metrics,
        pool_depth_bins,
        valid_mask,
    )
    from perception.runtime import DepthEstimator, load_estimator

    if every < 1:
        raise UserError(f"--every {every}: must be at least 1")
    edges = None if depth_bins is None else _depth_edges(depth_bins)
    sources = _sources(data, split, every, min_height)
    est = model if isinstance(model, DepthEstimator) else load_estimator(
        model, input_size=input_size, backend=backend, threads=threads, precision=precision
    )  # fmt: skip
    scored, baseline = [], []
    skipped = 0
    with ProgressBar(progress, sum(s.count for s in sources), f"eval {est.card.name}", stderr=True) as bar:
        for source in sources:
            for rgb, gt, mask in source.samples():
                pred = _resize_to(est.infer(rgb).depth_m, gt.shape)
                use = valid_mask(gt, pred, CAP_M, MIN_DEPTH_M) & (True if mask is None else mask)
                m = eigen_metrics(pred, gt, CAP_M, MIN_DEPTH_M, median_scaling=not metric, mask=use, depth_bins=edges)
                bar.advance()
                if m["n_valid"] == 0:
                    skipped += 1
                    continue
                scored.append(m)
                baseline.append(constant_baseline(gt, CAP_M, MIN_DEPTH_M, mask=use, depth_bins=edges))
    if not scored:
        where = ", ".join(s.label for s in sources)
        raise UserError(f"--data {where}: no frame has truth depth in [{MIN_DEPTH_M:g}, {CAP_M:g}] m to score against")
    scales = np.array([m["scale"] for m in scored])
    ratio = {"median": float(np.median(scales)), "std": float(np.std(scales / np.median(scales)))}
    result = {
        "model": est.card.name,
        "weights": est.card.weights.status,
        "backend": est.backend_label,
        "input_size": list(est.card.input.size),
        "data": [s.label for s in sources],
        "scaling": "metric" if metric else "median",
        "every": every,
        "min_height_m": min_height,
        "cap_m": CAP_M,
        "min_depth_m": MIN_DEPTH_M,
        "frames": len(scored),
        "frames_without_truth": skipped,
        "metrics": {k: v for k, v in mean_metrics(scored).items() if k in METRIC_NAMES},
        "constant_baseline": {k: v for k, v in mean_metrics(baseline).items() if k in METRIC_NAMES},
        "scale_ratio": None if metric else ratio,
    }
    if edges is not None:
        rows = pool_depth_bins([m["by_depth"] for m in scored], edges)
        base = pool_depth_bins([m["by_depth"] for m in baseline], edges)
        result["by_depth"] = [{**r, "constant_abs_rel": b["abs_rel"], "constant_a1": b["a1"]} for r, b in zip(rows, base)]  # fmt: skip
    return result


def _depth_edges(inner) -> tuple[float, ...]:
    """``10,20,40`` -> (1e-3, 10, 20, 40, 80): the ranges that --by-depth scores, checked."""
    try:
        inner = [float(v) for v in (inner.split(",") if isinstance(inner, str) else inner)]
    except ValueError:
        raise UserError(f"--by-depth {inner!r}: expected depths in metres, comma-separated, e.g. 10,20,40") from None
    edges = (MIN_DEPTH_M, *inner, CAP_M)
    if not inner or any(b <= a for a, b in zip(edges, edges[1:])):
        given = ",".join(f"{v:g}" for v in inner)
        raise UserError(f"--by-depth {given}: edges must increase and lie between {MIN_DEPTH_M:g} and {CAP_M:g} m")
    return edges


HEADERS = ("Abs Rel", "Sq Rel", "RMSE", "RMSE log", "δ<1.25", "δ<1.25²", "δ<1.25³")


def print_table(result: dict) -> None:
    """The Eigen table (the model and the constant baseline) on stdout, with rich."""
    from rich.console import Console
    from rich.table import Table

    from perception.metrics import METRIC_NAMES

    scaling = "no scaling (--metric)" if result["scaling"] == "metric" else "per-frame median scaling"
    table = Table(title=f"{result['model']} on {result['frames']} frames, {scaling}, cap {result['cap_m']:g} m")
    table.add_column("")
    for h in HEADERS:
        table.add_column(h, justify="right")
    table.add_row(result["model"], *(f"{result['metrics'][k]:.3f}" for k in METRIC_NAMES))
    table.add_row("constant, median-scaled", *(f"{result['constant_baseline'][k]:.3f}" for k in METRIC_NAMES), style="dim")  # fmt: skip
    console = Console()
    if not console.is_terminal:  # piped: rich would squeeze the table into 80 columns
        console = Console(width=140)
    console.print(table)
    ours, base = result["metrics"]["abs_rel"], result["constant_baseline"]["abs_rel"]
    lines = [
        f"frames: {result['frames']} from {', '.join(result['data'])}"
        + (f" ({result['frames_without_truth']} without valid truth skipped)" if result["frames_without_truth"] else ""),
        f"Abs Rel {ours:.3f} against {base:.3f} for a constant depth (median-scaled, no information): "
        f"{ours / base:.0%} of it" if base > 0 else f"Abs Rel {ours:.3f}",
        f"backend {result['backend']}, weights {result['weights']}"
        + (f", median scale {result['scale_ratio']['median']:.3g} (std {result['scale_ratio']['std']:.3f})" if result["scale_ratio"] else ""),
    ]  # fmt: skip
    console.print("\n".join(lines), highlight=False)
    if result.get("by_depth"):
        console.print(_depth_table(result), highlight=False)


def _depth_table(result: dict):
    from rich.table import Table

    table = Table(title=f"by truth depth (pixels pooled over the {result['frames']} frames)")
    for h in ("truth depth", "share of pixels", "Abs Rel", "Abs Rel, constant", "δ<1.25", "δ<1.25, constant"):
        table.add_column(h, justify="right")
    for r in result["by_depth"]:
        lo, hi = r["range_m"]
        table.add_row(f"{lo:g}-{hi:g} m", f"{r['share']:.1%}", *(f"{r[k]:.3f}" if r["pixels"] else "-"
                      for k in ("abs_rel", "constant_abs_rel", "a1", "constant_a1")))  # fmt: skip
    return table


# ---------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "eval",
        help="the Eigen table of one depth model on flight records with truth or on KITTI raw (Eigen split)",
        description="Run MODEL on DATA's frames and print Abs Rel, Sq Rel, RMSE, RMSE log and δ1-δ3 "
        "(median scaling per frame unless --metric), with the constant-depth baseline beside it.",
    )
    p.add_argument("--model", required=True, metavar="NAME|FILE.onnx", help="a model of `uavdepth models list` or an .onnx file")  # fmt: skip
    p.add_argument("--data", required=True, nargs="+", metavar="REC|DIR",
                   help="records (.mcap) with /truth/depth, folders of them, or a KITTI raw folder")  # fmt: skip
    p.add_argument("--split", metavar="FILE", help="KITTI: the frames to score, e.g. Monodepth2's eigen test_files.txt (default: every frame with a scan)")  # fmt: skip
    p.add_argument("--metric", action="store_true", help="score depth as it is (no per-frame median scaling)")
    p.add_argument("--every", type=int, default=1, metavar="N", help="score every Nth frame (default 1)")
    p.add_argument("--min-height", type=float, default=0.0, metavar="M",
                   help="records: score only frames with the vehicle at least M above home (skips take-off and landing)")  # fmt: skip
    p.add_argument("--by-depth", nargs="?", const="10,20,40", metavar="EDGES",
                   help="also Abs Rel and δ<1.25 per range of truth depth, edges in metres (default 10,20,40)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="also print the result as one JSON line, last")
    p.add_argument("--backend", default="auto", choices=("auto", "onnxruntime", "openvino"))
    p.add_argument("--precision", default="fp32", choices=("auto", "fp32", "bf16"), help="default fp32")
    p.add_argument("--input-size", metavar="WxH", help="network input size (default: the model card's)")
    p.add_argument("--threads", type=int, default=None)
    p.set_defaults(func=_cmd_eval)


def _cmd_eval(args) -> int:
    from perception.registry import parse_size

    size = parse_size(args.input_size) if args.input_size else None
    result = evaluate(
        args.model, args.data, metric=args.metric, every=args.every, split=args.split, backend=args.backend,
        input_size=size, threads=args.threads, precision=args.precision, min_height=args.min_height,
        depth_bins=args.by_depth,
    )  # fmt: skip
    print_table(result)
    if args.json:
        print(json.dumps(jsonable(result)))
    return 0


__all__ = ["evaluate", "print_table", "register"]
