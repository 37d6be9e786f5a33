"""Compare the depth models of a record: Eigen metrics, temporal consistency, latency and FPS.

Reference: ``truth`` (the sim's /truth/depth) or one of the record's models
(real flights have no truth).  ``auto`` takes truth when the record has it,
else the first model, and says so.  Metrics are :mod:`perception.metrics`'
(Eigen protocol: cap 80 m, per-frame median scaling for relative models);
a prediction at another resolution than the reference is resized to it
(bilinear) before scoring.

Temporal consistency: points of a model's (scaled) depth in one frame are moved
into its next depth frame (at most 0.5 s later; a model that flew has gaps where
it dropped frames, so its pairs can be further apart) with the recorded poses
(/pose and the camera mount from the record's metadata) and compared with that
frame's depth where they land: ``tc_abs_rel`` = mean |z_moved - d_next| / d_next.  The world is static, so a
perfect depth with perfect poses scores 0 up to occlusions; the reference's
own score (reported too) is that floor for the recorded poses.

Latency and FPS come from /depth/<model>/stats: ``fps_model`` is 1000 / mean
total latency (what the model sustains), ``fps_achieved`` the frames that got
depth per second of flight, and drops the worker's counters.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from flights.common import frames as fr
from flights.common.errors import UserError
from flights.common.jsonable import jsonable
from flights.common.paths import writable_dir
from flights.depth_stats import DepthStats
from flights.progress import ProgressBar
from flights.record import RecordReader
from flights.repair import cut_note
from perception.card import card_from_dict
from perception.metrics import METRIC_NAMES, eigen_metrics, mean_metrics

TC_STRIDE = 4  # temporal consistency on every 4th pixel: plenty of points, 16x cheaper
TC_MAX_GAP_NS = 500_000_000  # pair depth frames at most this far apart


@dataclass
class ModelResult:
    name: str
    per_frame: list[dict] = field(default_factory=list)  # t_s, index, metrics, pose
    tc: list[float] = field(default_factory=list)
    latency_total_ms: list[float] = field(default_factory=list)
    last_stats: DepthStats = field(default_factory=DepthStats)
    frames_with_depth: int = 0


@dataclass
class ModelComparison:
    """One model's scores in a :class:`Comparison` (metrics.json's ``models.<name>``)."""

    name: str
    overall: dict  # Eigen metrics over the frames every model has depth for
    overall_all_frames: dict  # ... and over all of this model's frames
    frames_scored: int
    measured_in: str  # "flight" or "replay": how its latency was measured
    frames_with_depth: int
    temporal_consistency: dict  # {"tc_abs_rel": ..., "pairs": ...}
    latency_ms: dict  # {"mean", "p50", "p95"}
    fps_model: float | None
    fps_achieved: float
    drops: dict  # the worker's counters: frames_in, frames_inferred, frames_dropped
    card: dict
    untrained: bool
    per_frame: list[dict]  # index, t_s, metrics, scale, n_valid, north, east
    backend: str = ""  # what ran it (e.g. "onnxruntime CPU, 2 threads"), from the record's model metadata
    # every model timed the same way on this machine at the end of compare (compare --bench; flights.model_bench)
    bench: dict | None = None  # fps, latency_ms {p50, p95}, backend, input_size, runs — or skipped: why not


@dataclass
class SheetRow:
    """One contact-sheet row, kept by compare so the report needs not read the record again."""

    index: int
    image: np.ndarray  # RGB at the reference's size
    depths: dict[str, np.ndarray]  # each model's depth, resized to the reference and median-scaled to it
    reference: np.ndarray


@dataclass
class Comparison:
    """What ``compare`` found; :meth:`to_dict` is metrics.json, the report reads the attributes."""

    record: str
    record_complete: bool
    record_cut: str | None
    reference: str
    every: int
    cap_m: float
    median_scaling: bool
    frames: int
    frames_scored: int
    frames_common: int
    duration_s: float
    reference_temporal_consistency: float
    models: dict[str, ModelComparison]
    software: dict = field(default_factory=dict)  # the record's software versions (its "software" metadata)
    bench: dict | None = None  # where and how compare --bench timed the models: machine, seconds, threads
    sheet_every: int = 1
    sheet: list[SheetRow] = field(default_factory=list)  # not in metrics.json

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("models", "sheet", "sheet_every")}
        d["models"] = {m: {k: v for k, v in asdict(r).items() if k != "name"} for m, r in self.models.items()}
        return d


def _resize_to(depth: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    if depth.shape == shape:
        return depth
    import cv2

    return cv2.resize(depth, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def _finite_mean(values) -> float:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    return float(v.mean()) if v.size else float("nan")


def temporal_consistency(depth_a, depth_b, pose_a, pose_b, K, mount, cap: float = 80.0) -> float:
    """Mean relative disagreement of frame a's depth, moved into frame b, with frame b's depth."""
    if pose_a is None or pose_b is None or mount is None:
        return float("nan")
    h, w = depth_a.shape
    v, u = np.mgrid[0:h:TC_STRIDE, 0:w:TC_STRIDE]
    d = depth_a[v, u].astype(np.float64)
    ok = np.isfinite(d) & (d > 0) & (d < cap)
    if ok.sum() < 16:
        return float("nan")
    u, v, d = u[ok] + 0.5, v[ok] + 0.5, d[ok]
    Kinv = np.linalg.inv(K)
    pts_a = (np.stack([u, v, np.ones_like(u)], -1) @ Kinv.T) * d[:, None]  # optical frame of a
    pa, qa = fr.camera_pose_ned(pose_a[0], pose_a[1], mount)
    pb, qb = fr.camera_pose_ned(pose_b[0], pose_b[1], mount)
    world = pts_a @ fr.quat_to_rotmat(qa).T + pa
    pts_b = (world - pb) @ fr.quat_to_rotmat(qb)
    z = pts_b[:, 2]
    front = z > 1e-3
    uv = fr.project(K, pts_b[front])
    z = z[front]
    ub, vb = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    inside = (ub >= 0) & (ub < w) & (vb >= 0) & (vb < h)
    if inside.sum() < 16:
        return float("nan")
    db = depth_b[vb[inside], ub[inside]].astype(np.float64)
    z = z[inside]
    good = np.isfinite(db) & (db > 0) & (db < cap)
    if good.sum() < 16:
        return float("nan")
    return float(np.mean(np.abs(z[good] - db[good]) / db[good]))


def compare(
    record: str | Path,
    reference: str = "auto",
    every: int = 1,
    cap: float = 80.0,
    progress: bool = True,
    sheet_every: int | None = None,
    sheet_rows: int = 8,
    bench_s: float = 0.0,
) -> Comparison:
    """Score every model of ``record`` against ``reference``.

    ``sheet_every``: frames between contact-sheet rows (default: about 7 rows over the record); at most
    ``sheet_rows`` rows are kept.  ``bench_s`` > 0: afterwards, time each model's network for that long,
    one after another on this machine (:mod:`flights.model_bench`), so their FPS compare like with like.
    """
    reader = RecordReader(record)
    reader.require_frames("compare")
    cut = cut_note(reader)
    if cut:  # scoring half a flight must never look like scoring all of it
        print(f"warning: {cut}; scoring what is readable (`uavdepth repair` writes an indexed copy)", file=sys.stderr)
    models = reader.models
    if reference == "auto":
        if reader.has_truth:
            reference = "truth"
        elif models:
            reference = models[0]
        else:
            raise UserError(f"{reader.path}: the record has no depth and no truth; run `uavdepth replay` first")
    if reference == "truth":
        if not reader.has_truth:
            raise UserError(
                f"{reader.path}: no /truth/depth in this record (a real flight?); "
                f"use --reference MODEL with one of: {', '.join(models) or '(no models recorded)'}"
            )
    elif reference not in models:
        have = (["truth"] if reader.has_truth else []) + models
        raise UserError(
            f"--reference {reference!r}: not in {reader.path}; it has: {', '.join(have) or 'no depth at all'}"
        )
    scored = [m for m in models if m != reference]
    if not scored:
        raise UserError(f"{reader.path}: only {reference!r} has depth; there is no other model to compare with it")
    intr, mount = reader.camera()

    results = {m: ModelResult(m) for m in scored}
    ref_tc: list[float] = []
    prev_scaled: dict[str, tuple] = {}  # model -> (t_ns, scaled depth, pose) of its last depth frame
    n_scored_frames = 0
    t0 = reader.start_ns or 0
    if sheet_every is None:
        sheet_every = max(1, reader.frame_count // 7)
    sheet: list[SheetRow] = []
    next_sheet_index = 0

    bar = ProgressBar(progress, reader.frame_count // max(1, every), f"compare {reader.path.name}")
    for frame in reader.frames(models, every=every, truth=reference == "truth"):
        bar.advance()
        ref = frame.truth_depth if reference == "truth" else frame.depths.get(reference)
        scaled_now: dict[str, np.ndarray] = {}
        for m in scored:
            res = results[m]
            if m in frame.stats:
                st = res.last_stats = DepthStats.from_dict(frame.stats[m])
                if st.total_latency_ms is not None:
                    res.latency_total_ms.append(st.total_latency_ms)
            pred = frame.depths.get(m)
            if pred is None:
                continue
            res.frames_with_depth += 1
            if ref is None:
                continue
            pred = _resize_to(pred, ref.shape)
            mt = eigen_metrics(pred, ref, cap=cap, median_scaling=True)
            res.per_frame.append({
                "index": frame.index,
                "t_s": (frame.t_ns - t0) / 1e9,
                **{k: mt[k] for k in (*METRIC_NAMES, "scale", "n_valid")},
                "north": None if frame.pose is None else float(frame.pose[0][0]),
                "east": None if frame.pose is None else float(frame.pose[0][1]),
            })  # fmt: skip
            scale = mt["scale"] if np.isfinite(mt["scale"]) else 1.0
            scaled_now[m] = pred * scale
        if ref is not None:
            n_scored_frames += 1
            if len(sheet) < sheet_rows and frame.index >= next_sheet_index:
                row = _sheet_row(frame, ref, scaled_now, scored, cap, has_poses=bool(reader.topics.get("/pose")))
                if row is not None:
                    sheet.append(row)
                    next_sheet_index = frame.index + sheet_every
            scaled_now["__ref__"] = ref
        if intr is not None and mount is not None and frame.pose is not None:
            for m, d_now in scaled_now.items():
                last = prev_scaled.get(m)
                # Pair with this model's previous depth frame (models that flew skip frames) if it is recent.
                if last is not None and frame.t_ns - last[0] <= TC_MAX_GAP_NS:
                    K = intr.scaled(d_now.shape[1], d_now.shape[0]).K
                    tc = temporal_consistency(last[1], d_now, last[2], frame.pose, K, mount, cap)
                    (ref_tc if m == "__ref__" else results[m].tc).append(tc)
                prev_scaled[m] = (frame.t_ns, d_now, frame.pose)
    bar.close()
    if n_scored_frames == 0:
        raise UserError(f"{reader.path}: no frame has {reference} depth; nothing to score against")

    duration_s = max(1e-9, ((reader.end_ns or 0) - (reader.start_ns or 0)) / 1e9)
    # The main numbers are over the frames every model has depth for (models that flew skip frames
    # when inference is busy; replayed ones have them all), so the table compares like with like.
    common = set.intersection(*({p["index"] for p in r.per_frame} for r in results.values()))
    out_models = {}
    for m, res in results.items():
        lat = np.asarray(res.latency_total_ms, dtype=float)
        card = reader.meta_json(f"model/{m}", "card") or {}
        st = res.last_stats
        out_models[m] = ModelComparison(
            name=m,
            overall=mean_metrics([p for p in res.per_frame if p["index"] in common] if common else res.per_frame),
            overall_all_frames=mean_metrics(res.per_frame),
            frames_scored=len(res.per_frame),
            measured_in="replay" if st.replay else "flight",
            frames_with_depth=res.frames_with_depth,
            temporal_consistency={"tc_abs_rel": _finite_mean(res.tc), "pairs": int(np.isfinite(res.tc).sum())},
            latency_ms={
                "mean": float(lat.mean()) if lat.size else None,
                "p50": float(np.percentile(lat, 50)) if lat.size else None,
                "p95": float(np.percentile(lat, 95)) if lat.size else None,
            },
            fps_model=(1000.0 / float(lat.mean())) if lat.size and lat.mean() > 0 else None,
            fps_achieved=res.frames_with_depth * max(1, every) / duration_s,
            drops={
                "frames_in": st.frames_in,
                "frames_inferred": st.frames_inferred,
                "frames_dropped": st.frames_dropped,
            },  # fmt: skip
            card=card,
            untrained=_is_untrained(card),
            per_frame=res.per_frame,
            backend=str(reader.meta_json(f"model/{m}", "backend") or ""),
        )
    bench = None
    if bench_s > 0:
        from flights.model_bench import bench_models, machine

        threads, backend = 2, "auto"
        timed = bench_models({m: r.card for m, r in out_models.items()}, bench_s, backend=backend, threads=threads)
        for m, b in timed.items():
            out_models[m].bench = asdict(b)
        bench = {"machine": machine(), "seconds": bench_s, "threads": threads, "backend": backend}
    return Comparison(
        bench=bench,
        record=str(reader.path),
        record_complete=reader.complete,
        record_cut=cut,
        reference=reference,
        every=every,
        cap_m=cap,
        median_scaling=True,
        frames=reader.frame_count,
        frames_scored=n_scored_frames,
        frames_common=len(common),
        duration_s=duration_s,
        reference_temporal_consistency=_finite_mean(ref_tc),
        models=out_models,
        software=dict(reader.metadata.get("software", {})),
        sheet_every=sheet_every,
        sheet=sheet,
    )


def _sheet_row(frame, ref, scaled: dict, models: list[str], cap: float, has_poses: bool) -> SheetRow | None:
    """A contact-sheet row of this frame, if it is one worth showing (else None).

    Worth showing: every model has depth, the reference covers the view, and the vehicle is flying
    (the ground before take-off says little); a torn JPEG has no picture to show.
    """
    if not all(m in scaled for m in models):
        return None
    if np.mean(np.isfinite(ref) & (ref > 0) & (ref <= cap)) < 0.3:
        return None
    if (frame.pose is None and has_poses) or (frame.pose is not None and -frame.pose[0][2] < 2.0):
        return None
    try:
        image = frame.image  # decodes the JPEG
    except ValueError:
        return None
    h, w = ref.shape
    if image.shape[:2] != (h, w):
        import cv2

        image = cv2.resize(image, (w, h))
    return SheetRow(frame.index, image, {m: scaled[m] for m in models}, ref)


def _is_untrained(card: dict) -> bool:
    """Whether a recorded card says its weights are untrained (read by perception.card; a card it cannot read does not)."""
    try:
        return card_from_dict(card, "the record's model card").weights.status == "untrained"
    except (UserError, ValueError, TypeError, KeyError):
        return False


def write_metrics(result: Comparison, out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "metrics.json"
    path.write_text(json.dumps(jsonable(result.to_dict()), indent=2))
    return path


def print_summary(metrics: dict) -> None:
    """The comparison's table on the terminal: each model's Eigen metrics, speed and temporal consistency."""
    from rich.console import Console
    from rich.table import Table

    def f(v, digits=3):
        return "–" if v is None else f"{v:.{digits}f}"

    ref = "ground truth" if metrics["reference"] == "truth" else f"reference model {metrics['reference']}"
    table = Table(title=f"{Path(metrics['record']).name}: against {ref}, {metrics['frames_common']} common frames")
    benched = metrics.get("bench") is not None
    cols = ["model", "Abs Rel ↓", "RMSE ↓", "δ<1.25 ↑", *(["FPS (bench)"] if benched else []), "FPS (model)",
            "measured in", "TC Abs Rel ↓", "pairs"]  # fmt: skip
    for col in cols:
        table.add_column(col, justify="left" if col in ("model", "measured in") else "right")
    for name, m in metrics["models"].items():
        o, tc = m["overall"], m["temporal_consistency"]
        label = name + (" †" if m.get("untrained") else "")
        bench = [f((m.get("bench") or {}).get("fps"), 1)] if benched else []
        table.add_row(label, f(o.get("abs_rel")), f(o.get("rmse")), f(o.get("a1")), *bench, f(m.get("fps_model"), 1),
                      m.get("measured_in", ""), f(tc.get("tc_abs_rel")), str(tc.get("pairs", 0)))  # fmt: skip
    if benched:
        b = metrics["bench"]
        table.caption = (f"FPS (bench): every model's network timed the same way here ({b['machine']}, {b['threads']} "
                         f"threads, {b['seconds']:g} s each); FPS (model): as measured in its flight or replay")  # fmt: skip
    # A pipe or a log file gets the whole row, not rich's 80-column fallback that wraps every header.
    console = Console(width=None if sys.stdout.isatty() else 160)
    console.print(table)
    if any(m.get("untrained") for m in metrics["models"].values()):
        console.print("† untrained weights: these numbers measure the pipeline, not the method")


def run_compare(record, reference="auto", every=1, out_dir="report", contact_every=None, progress=True, bench_s=0.0) -> tuple[Path, Path]:  # fmt: skip
    """compare + metrics.json + report.html; returns their paths."""
    from flights.report import write_report

    out = writable_dir(out_dir, "--out")
    result = compare(record, reference=reference, every=every, progress=progress, sheet_every=contact_every,
                     bench_s=bench_s)  # fmt: skip
    metrics_path = write_metrics(result, out)
    html = write_report(result, out)
    return metrics_path, html
