"""uavdepth eval: the Eigen table on a synthetic KITTI layout and on records with truth, against hand-computed values.

The model is a real ONNX graph whose depth is a known function of the pixel's grey level g:
``depth = 10 ** (6 g / 255 - 4)`` (1e-4 m at g = 0, 100 m at g = 255), so a test picks every
prediction by painting the image.
"""

import json
import math

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from flights.cli import main
from flights.common.errors import UserError
from flights.evaluate import evaluate
from flights.record import RecordWriter

KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
W, H, F = 100, 50, 50.0  # KITTI fixture: Garg crop is rows 20..48, columns 3..95


def pred_of(g):
    return 10.0 ** (6.0 * np.asarray(g, dtype=float) / 255.0 - 4.0)


def probe_model(tmp_path, size=(W, H), relative=True):
    """An .onnx with its card next to it (probe.yaml): input = RGB / 255, depth = exp(a * mean + b)."""
    w, h = size
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, h, w])
    y = helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 1, h, w])
    nodes = [
        helper.make_node("ReduceMean", ["image", "axes"], ["m"], keepdims=1),
        helper.make_node("Mul", ["m", "a"], ["am"]),
        helper.make_node("Add", ["am", "b"], ["e"]),
        helper.make_node("Exp", ["e"], ["depth"]),
    ]
    inits = [
        helper.make_tensor("axes", TensorProto.INT64, [1], [1]),
        helper.make_tensor("a", TensorProto.FLOAT, [], [6 * math.log(10)]),
        helper.make_tensor("b", TensorProto.FLOAT, [], [-4 * math.log(10)]),
    ]
    model = helper.make_model(helper.make_graph(nodes, "probe", [x], [y], inits), opset_imports=[helper.make_opsetid("", 18)])  # fmt: skip
    model.ir_version = 9
    path = tmp_path / "probe.onnx"
    onnx.save(model, str(path))
    (tmp_path / "probe.yaml").write_text(f"""\
name: probe
version: "1"
task: depth
description: depth is a known function of grey level
params: 2
gflops: 0.0
input: {{size: [{w}, {h}], multiple: 1, mean: [0, 0, 0], std: [1, 1, 1]}}
output: {{kind: depth, min_depth: 0.0001, max_depth: 100.0, relative: {str(relative).lower()}}}
weights: {{status: user}}
licence: MIT
training_data: none
""")
    return str(path)


def reference(gt, pred, scale=True):
    """Eigen metrics written out by hand for lists of (truth, prediction) of one frame."""
    gt, pred = np.asarray(gt, float), np.asarray(pred, float)
    if scale:
        pred = pred * np.median(gt) / np.median(pred)
    pred = np.clip(pred, 1e-3, 80.0)
    ratio = np.maximum(pred / gt, gt / pred)
    return {
        "abs_rel": np.mean(np.abs(pred - gt) / gt),
        "sq_rel": np.mean((pred - gt) ** 2 / gt),
        "rmse": np.sqrt(np.mean((pred - gt) ** 2)),
        "rmse_log": np.sqrt(np.mean((np.log(pred) - np.log(gt)) ** 2)),
        "a1": np.mean(ratio < 1.25),
        "a2": np.mean(ratio < 1.25**2),
        "a3": np.mean(ratio < 1.25**3),
    }


def mean_of(rows):
    return {k: float(np.mean([r[k] for r in rows])) for k in KEYS}


def assert_metrics(got, want):
    for k in KEYS:
        assert got[k] == pytest.approx(want[k], rel=1e-4, abs=1e-9), k


# ---------------------------------------------------------------------------
# KITTI
# ---------------------------------------------------------------------------

# (row, column, truth m, grey level) per frame; "in" points count, "out" points must not.
KITTI_FRAMES = [
    {
        "in": [(30, 50, 10.0, 200), (35, 20, 20.0, 212), (40, 80, 40.0, 255), (45, 10, 5.0, 0), (25, 90, 79.0, 230),
               (20, 3, 30.0, 220), (48, 95, 15.0, 205)],  # 255 -> 100 m (capped at 80), 0 -> 1e-4 m (floored)
        "out": [(19, 50, 10.0, 0), (49, 50, 10.0, 0), (30, 2, 10.0, 0), (30, 96, 10.0, 0),  # just outside the crop
                (30, 60, 100.0, 0), (33, 60, 80.0, 0)],  # beyond the cap (80 itself: Monodepth2's range is strict)
    },
    {
        "in": [(30, 50, 8.0, 190), (40, 40, 16.0, 205), (22, 70, 12.0, 180)],
        "out": [(5, 5, 3.0, 255), (10, 40, 7.0, 0)],
    },
]  # fmt: skip


def write_kitti(root):
    """ROOT/2011_09_26/{calib, 2011_09_26_drive_0002_sync/{image_02,velodyne_points}}: one point per listed pixel."""
    date = root / "2011_09_26"
    drive = date / "2011_09_26_drive_0002_sync"
    (drive / "image_02" / "data").mkdir(parents=True)
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    (date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\n"
        f"S_rect_02: {W}.0 {H}.0\nR_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: {F} 0 {W / 2} 0 0 {F} {H / 2} 0 0 0 1 0\n"
    )
    (date / "calib_velo_to_cam.txt").write_text("R: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")  # x fwd, y left, z up
    for k, frame in enumerate(KITTI_FRAMES):
        img = np.full((H, W, 3), 170, np.uint8)
        pts = [[-5.0, 0.0, 0.0, 1.0]]  # behind the car
        for r, c, z, g in frame["in"] + frame["out"]:
            img[r, c] = g
            # pixel centre (c + 0.5, r + 0.5) at depth z: u = F * (-y) / x + cx, v = F * (-z_up) / x + cy
            pts.append([z, -(c + 0.5 - W / 2) * z / F, -(r + 0.5 - H / 2) * z / F, 1.0])
        cv2.imwrite(str(drive / "image_02" / "data" / f"{k:010d}.png"), img)
        np.asarray(pts, np.float32).tofile(drive / "velodyne_points" / "data" / f"{k:010d}.bin")
    return root


def kitti_reference(frames, scale=True):
    return mean_of([reference([p[2] for p in f["in"]], pred_of([p[3] for p in f["in"]]), scale) for f in frames])


def constant_reference(frames):
    return mean_of([reference([p[2] for p in f["in"]], np.ones(len(f["in"])), True) for f in frames])


@pytest.fixture
def kitti(tmp_path):
    return write_kitti(tmp_path / "kitti")


def test_kitti_garg_crop_range_and_scaling_match_hand_computed(tmp_path, kitti):
    model = probe_model(tmp_path)
    res = evaluate(model, kitti, backend="onnxruntime", progress=False)
    assert res["frames"] == 2 and res["scaling"] == "median" and res["model"] == "probe"
    assert_metrics(res["metrics"], kitti_reference(KITTI_FRAMES))
    assert_metrics(res["constant_baseline"], constant_reference(KITTI_FRAMES))
    assert res["constant_baseline"]["abs_rel"] != pytest.approx(res["metrics"]["abs_rel"])
    # frame 0: median(truth) 20 / median(prediction) pred_of(212); the frames' median of the two scales
    s0 = 20.0 / pred_of(212)
    s1 = 12.0 / pred_of(190)
    assert res["scale_ratio"]["median"] == pytest.approx((s0 + s1) / 2, rel=1e-4)


def test_kitti_metric_mode_clips_without_scaling(tmp_path, kitti):
    res = evaluate(probe_model(tmp_path), kitti, metric=True, backend="onnxruntime", progress=False)
    assert res["scaling"] == "metric" and res["scale_ratio"] is None
    want = kitti_reference(KITTI_FRAMES, scale=False)
    assert_metrics(res["metrics"], want)
    assert_metrics(res["constant_baseline"], constant_reference(KITTI_FRAMES))  # the baseline stays median-scaled
    # frame 0 written out: the 100 m prediction counts as 80 against 40, the 1e-4 m one as 1e-3 against 5
    split = tmp_path / "first.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 0 l\n")
    f0 = evaluate(probe_model(tmp_path), kitti, split=split, metric=True, backend="onnxruntime", progress=False)
    terms = [abs(pred_of(g) - z) / z for _, _, z, g in KITTI_FRAMES[0]["in"] if g not in (0, 255)]
    assert f0["metrics"]["abs_rel"] == pytest.approx((sum(terms) + 40 / 40 + (5 - 1e-3) / 5) / 7, rel=1e-5)


def test_kitti_split_and_every(tmp_path, kitti):
    model = probe_model(tmp_path)
    split = tmp_path / "test_files.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 0000000001 l\n\n")
    res = evaluate(model, kitti, split=split, backend="onnxruntime", progress=False)
    assert res["frames"] == 1
    assert_metrics(res["metrics"], kitti_reference(KITTI_FRAMES[1:]))
    res = evaluate(model, kitti / "2011_09_26", every=2, backend="onnxruntime", progress=False)  # a date folder
    assert res["frames"] == 1
    assert_metrics(res["metrics"], kitti_reference(KITTI_FRAMES[:1]))


def test_cli_prints_the_table_and_json_last(tmp_path, kitti, capsys):
    model = probe_model(tmp_path)
    rc = main(["eval", "--model", model, "--data", str(kitti), "--json", "--backend", "onnxruntime", "--input-size", f"{W}x{H}"])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0
    for header in ("Abs Rel", "Sq Rel", "RMSE", "RMSE log", "δ<1.25", "δ<1.25²", "δ<1.25³", "constant"):
        assert header in out
    data = json.loads(out.strip().splitlines()[-1])
    assert data["frames"] == 2
    assert set(data["metrics"]) == set(KEYS) and set(data["constant_baseline"]) == set(KEYS)
    assert data["metrics"]["abs_rel"] == pytest.approx(kitti_reference(KITTI_FRAMES)["abs_rel"], rel=1e-4)


# ---------------------------------------------------------------------------
# Records with truth
# ---------------------------------------------------------------------------

RW, RH = 16, 8


def write_record(path, seed, n=3, truth=True):
    """Frames painted with random grey levels; truth random in [1, 60] m with invalid values sprinkled in."""
    rng = np.random.default_rng(seed)
    frames = []
    with RecordWriter(
        path, image_encoding="png", depth_codec="32FC1", depth_mantissa_bits=None, block_when_full=True
    ) as rec:
        for i in range(n):
            t = 1_000_000_000 + i * 100_000_000
            g = rng.integers(120, 256, (RH, RW)).astype(np.uint8)
            gt = rng.uniform(1.0, 60.0, (RH, RW)).astype(np.float32)
            gt[0, :6] = [np.nan, np.inf, 0.0, 5e-4, 85.0, -1.0]  # never valid
            gt[1, 0], gt[1, 1] = 80.0, 1e-3  # records: [1e-3, 80] is inclusive
            rec.log_image(t, np.repeat(g[:, :, None], 3, axis=2))
            if truth:
                rec.log_truth_depth(t, gt)
            frames.append((g, gt))
    return path, frames


def record_reference(frames, scale=True):
    rows, base = [], []
    for g, gt in frames:
        gt = gt.astype(float)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(gt) & (gt >= 1e-3) & (gt <= 80.0)
        rows.append(reference(gt[ok], pred_of(g[ok]), scale))
        base.append(reference(gt[ok], np.ones(ok.sum()), True))
    return mean_of(rows), mean_of(base)


def test_records_with_truth_pool_all_frames(tmp_path):
    model = probe_model(tmp_path, size=(RW, RH))
    (tmp_path / "recs").mkdir()
    a, fa = write_record(tmp_path / "recs" / "a.mcap", seed=1)
    b, fb = write_record(tmp_path / "recs" / "b.mcap", seed=2, n=2)
    res = evaluate(model, [a, b], backend="onnxruntime", progress=False)
    want, want_base = record_reference(fa + fb)
    assert res["frames"] == 5
    assert_metrics(res["metrics"], want)
    assert_metrics(res["constant_baseline"], want_base)
    folder = evaluate(model, tmp_path / "recs", backend="onnxruntime", progress=False)  # a folder of records
    assert folder["frames"] == 5 and folder["metrics"] == pytest.approx(res["metrics"])
    metric = evaluate(model, a, metric=True, every=2, backend="onnxruntime", progress=False)
    assert metric["frames"] == 2
    assert_metrics(metric["metrics"], record_reference([fa[0], fa[2]], scale=False)[0])
    # a folder of flight folders, as training_data writes it (heldout/w7-streets/record.mcap ...): found below
    for name, rec in (("w1", a), ("w2", b)):
        (tmp_path / "flights" / name).mkdir(parents=True)
        rec.rename(tmp_path / "flights" / name / "record.mcap")
    nested = evaluate(model, tmp_path / "flights", backend="onnxruntime", progress=False)
    assert nested["frames"] == 5 and nested["metrics"] == pytest.approx(res["metrics"])


def test_by_depth_scores_each_truth_range_pooled_over_pixels(tmp_path, capsys):
    model = probe_model(tmp_path, size=(RW, RH))
    a, fa = write_record(tmp_path / "a.mcap", seed=1)
    b, fb = write_record(tmp_path / "b.mcap", seed=2, n=2)
    res = evaluate(model, [a, b], backend="onnxruntime", progress=False, depth_bins=(10, 30))
    edges = [(1e-3, 10.0), (10.0, 30.0), (30.0, 80.0)]
    want = {e: [[], []] for e in edges}  # per range: |d - d*| / d* and δ<1.25 of every pixel in it, all frames
    for g, gt in fa + fb:
        gt = gt.astype(float)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(gt) & (gt >= 1e-3) & (gt <= 80.0)
        pred = pred_of(g[ok])
        d = np.clip(pred * np.median(gt[ok]) / np.median(pred), 1e-3, 80.0)
        for lo, hi in edges:
            sel = (gt[ok] >= lo) & ((gt[ok] < hi) | (hi == 80.0))
            want[lo, hi][0] += (np.abs(d - gt[ok]) / gt[ok])[sel].tolist()
            want[lo, hi][1] += (np.maximum(d / gt[ok], gt[ok] / d) < 1.25)[sel].tolist()
    assert [tuple(r["range_m"]) for r in res["by_depth"]] == edges
    for row, (rel, good) in zip(res["by_depth"], want.values()):
        assert row["pixels"] == len(rel) > 0
        assert row["abs_rel"] == pytest.approx(np.mean(rel), rel=1e-4)
        assert row["a1"] == pytest.approx(np.mean(good))
        assert 0 < row["constant_abs_rel"] and 0 <= row["constant_a1"] <= 1
    assert sum(r["share"] for r in res["by_depth"]) == pytest.approx(1.0)
    assert res["metrics"] == pytest.approx(evaluate(model, [a, b], backend="onnxruntime", progress=False)["metrics"])
    rc = main(["eval", "--model", model, "--data", str(a), "--by-depth", "--json", "--backend", "onnxruntime"])
    out = capsys.readouterr().out
    assert rc == 0 and "by truth depth" in out and "10-20 m" in out and "40-80 m" in out
    assert [r["range_m"] for r in json.loads(out.strip().splitlines()[-1])["by_depth"]][1] == [10.0, 20.0]


# ---------------------------------------------------------------------------
# Unhappy paths: one line, exit 2
# ---------------------------------------------------------------------------


def _fails(capsys, *args) -> str:
    rc = main(["eval", *args])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


def test_missing_folder_record_without_truth_and_bad_split(tmp_path, kitti, capsys):
    model = probe_model(tmp_path)
    err = _fails(capsys, "--model", model, "--data", str(tmp_path / "nowhere"))
    assert "nowhere: no such file or folder" in err
    (tmp_path / "empty").mkdir()
    assert "neither a folder of flight records" in _fails(capsys, "--model", model, "--data", str(tmp_path / "empty"))
    rec, _ = write_record(tmp_path / "real.mcap", seed=3, n=1, truth=False)
    err = _fails(capsys, "--model", model, "--data", str(rec))
    assert "no /truth/depth" in err and "--reference MODEL" in err
    split = tmp_path / "split.txt"
    split.write_text(
        "2011_09_26/2011_09_26_drive_0002_sync 0000000000 l\n2011_09_26/2011_09_26_drive_0002_sync zero l\n"
    )
    err = _fails(capsys, "--model", model, "--data", str(kitti), "--split", str(split))
    assert "split.txt:2" in err and "is not a split line" in err
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 0000000007 l\n")
    assert "split.txt:1: no image" in _fails(capsys, "--model", model, "--data", str(kitti), "--split", str(split))
    with pytest.raises(UserError, match="--every 0"):
        evaluate(model, kitti, every=0, progress=False)
    for bad in ("20,10", "10,80", "0"):
        err = _fails(capsys, "--model", model, "--data", str(kitti), "--by-depth", bad)
        assert f"--by-depth {bad}: edges must increase and lie between 0.001 and 80 m" in err
    assert "expected depths in metres" in _fails(capsys, "--model", model, "--data", str(kitti), "--by-depth", "ten")


def test_min_height_scores_only_frames_in_flight(tmp_path):
    from flights.record import TOPIC_TRUTH_POSE

    path = tmp_path / "r.mcap"
    rng = np.random.default_rng(5)
    heights = [0.3, 5.0, 20.0, 35.0]  # on the ground, climbing, cruising, cruising
    with RecordWriter(
        path, image_encoding="png", depth_codec="32FC1", depth_mantissa_bits=None, block_when_full=True
    ) as rec:
        for i, h in enumerate(heights):
            t = 1_000_000_000 + i * 100_000_000
            g = rng.integers(120, 256, (RH, RW)).astype(np.uint8)
            rec.log_image(t, np.repeat(g[:, :, None], 3, axis=2))
            rec.log_truth_depth(t, rng.uniform(1.0, 60.0, (RH, RW)).astype(np.float32))
            rec.log_pose(t, [0.0, 0.0, -h], [1.0, 0.0, 0.0, 0.0], topic=TOPIC_TRUTH_POSE)
    model = probe_model(tmp_path)
    assert evaluate(model, path, progress=False)["frames"] == 4
    flying = evaluate(model, path, progress=False, min_height=10.0)
    assert flying["frames"] == 2 and flying["min_height_m"] == 10.0
    with pytest.raises(UserError, match="no frame"):
        evaluate(model, path, progress=False, min_height=100.0)
