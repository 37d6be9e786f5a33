"""Eigen metrics and the scale helpers, against hand-computed values."""

import numpy as np
import pytest

from perception.metrics import (
    apply_scale,
    choose_scale,
    constant_baseline,
    eigen_metrics,
    garg_crop_mask,
    ground_plane_scale,
    kitti_mask,
    mean_metrics,
    median_scale,
    pool_depth_bins,
)


def test_perfect_prediction_up_to_scale():
    rng = np.random.default_rng(0)
    gt = rng.uniform(2, 60, (40, 50))
    m = eigen_metrics(gt / 3.0, gt)
    assert m["scale"] == pytest.approx(3.0)
    assert m["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert m["a1"] == 1.0 and m["n_valid"] == gt.size


def test_known_values_without_median_scaling():
    gt = np.array([[10.0, 20.0], [40.0, np.nan]])
    pred = np.array([[11.0, 18.0], [40.0, 5.0]])
    m = eigen_metrics(pred, gt, median_scaling=False)
    # valid: 3 pixels (nan truth ignored)
    assert m["n_valid"] == 3
    assert m["abs_rel"] == pytest.approx((0.1 + 0.1 + 0.0) / 3)
    assert m["sq_rel"] == pytest.approx((1 / 10 + 4 / 20 + 0) / 3)
    assert m["rmse"] == pytest.approx(np.sqrt((1 + 4 + 0) / 3))
    assert m["rmse_log"] == pytest.approx(np.sqrt((np.log(1.1) ** 2 + np.log(0.9) ** 2) / 3))
    assert m["a1"] == 1.0 and m["scale"] == 1.0


def test_depth_bins_split_abs_rel_and_a1_by_truth_range_and_pool_by_pixel():
    gt = np.array([[5.0, 15.0, 30.0, 80.0], [9.0, 12.0, np.nan, 1e-4]])
    pred = np.array([[5.5, 15.0, 45.0, 60.0], [9.0, 6.0, 3.0, 2.0]])
    edges = (1e-3, 10.0, 20.0, 80.0)
    m = eigen_metrics(pred, gt, median_scaling=False, depth_bins=edges)
    n, rel, good = m["by_depth"]
    # valid: 5, 9 | 15, 12 | 30, 80 (the cap falls in the last range); nan and 1e-4 m are not valid
    assert n.tolist() == [2, 2, 2]
    assert rel == pytest.approx([0.1 + 0.0, 0.0 + 0.5, 0.5 + 0.25])
    assert good.tolist() == [2, 1, 0]  # 60 / 80 = 0.75: 80 / 60 > 1.25
    assert rel.sum() / n.sum() == pytest.approx(m["abs_rel"])  # the ranges add up to the whole
    empty = eigen_metrics(pred, np.full_like(gt, np.nan), depth_bins=edges)
    assert empty["n_valid"] == 0 and not empty["by_depth"].any()
    rows = pool_depth_bins([m["by_depth"], empty["by_depth"], m["by_depth"]], edges)
    assert [r["range_m"] for r in rows] == [[1e-3, 10.0], [10.0, 20.0], [20.0, 80.0]]
    assert [r["pixels"] for r in rows] == [4, 4, 4] and sum(r["share"] for r in rows) == pytest.approx(1.0)
    assert [r["abs_rel"] for r in rows] == pytest.approx([0.05, 0.25, 0.375])
    assert [r["a1"] for r in rows] == pytest.approx([1.0, 0.5, 0.0])
    none = pool_depth_bins([empty["by_depth"]], edges)
    assert none[0]["pixels"] == 0 and np.isnan(none[0]["abs_rel"]) and none[0]["share"] == 0.0


def test_cap_and_inf_truth_are_ignored():
    gt = np.array([5.0, np.inf, 100.0, 0.0, 8.0])
    pred = np.array([5.0, 1.0, 1.0, 1.0, 16.0])
    m = eigen_metrics(pred, gt, median_scaling=False)
    assert m["n_valid"] == 2
    assert m["a1"] == 0.5 and m["abs_rel"] == pytest.approx(0.5)


def test_no_valid_pixel_gives_nan():
    m = eigen_metrics(np.ones(4), np.full(4, np.nan))
    assert np.isnan(m["abs_rel"]) and m["n_valid"] == 0
    assert np.isnan(median_scale(np.ones(4), np.full(4, np.inf)))
    assert mean_metrics([m])["abs_rel"] != mean_metrics([m])["abs_rel"]  # nan


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="shape"):
        eigen_metrics(np.ones((2, 2)), np.ones((2, 3)))


def test_ground_plane_scale_recovers_scale_of_a_flat_ground():
    # camera 12 m above flat ground, pitched down 30 deg: build the true depth, predict it / 4.
    w, h, f = 160, 120, 100.0
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]])
    pitch = np.deg2rad(30)
    # optical (x right, y down, z fwd) -> level frame (x fwd, y right, z down), camera pitched down
    R_level_from_optical_level = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=float)
    R_pitch = np.array([[np.cos(pitch), 0, -np.sin(pitch)], [0, 1, 0], [np.sin(pitch), 0, np.cos(pitch)]])
    R = R_pitch @ R_level_from_optical_level
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([(u - w / 2) / f, (v - h / 2) / f, np.ones_like(u)], -1)
    down = rays @ R[2]
    depth = np.where(down > 0, 12.0 / np.maximum(down, 1e-9), np.inf)
    depth = np.where(depth < 200, depth, 200.0)
    s = ground_plane_scale(depth / 4.0, K, R, 12.0)
    assert s == pytest.approx(4.0, rel=1e-6)
    assert np.isnan(ground_plane_scale(depth, K, R, -1.0))
    out = apply_scale(depth / 4.0, s)
    assert out.dtype == np.float32 and np.allclose(out[down > 0.2], depth[down > 0.2], rtol=1e-5)


def test_choose_scale_follows_the_policy():
    gt = np.linspace(5, 50, 100).reshape(10, 10)
    assert choose_scale(gt, relative=False, truth=gt * 2) == (1.0, "metric")
    s, how = choose_scale(gt / 2, relative=True, truth=gt)
    assert how == "median-vs-truth" and s == pytest.approx(2.0)
    s, how = choose_scale(gt, relative=True)
    assert how == "none" and np.isnan(s)


def test_garg_crop_and_kitti_mask():
    m = garg_crop_mask(375, 1242)  # KITTI's size: Monodepth2's crop_mask[153:371, 44:1197]
    rows, cols = np.nonzero(m)
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (153, 370, 44, 1196)
    gt = np.full((375, 1242), 10.0)
    gt[200, 100], gt[200, 101], gt[200, 102] = 80.0, 1e-3, np.nan
    k = kitti_mask(gt)
    assert k.sum() == m.sum() - 3  # strict range: 80 and 1e-3 themselves are out


def test_constant_baseline_is_the_median_everywhere():
    gt = np.array([2.0, 4.0, 8.0, np.nan])
    m = constant_baseline(gt)
    assert m["scale"] == pytest.approx(4.0) and m["n_valid"] == 3
    assert m["abs_rel"] == pytest.approx((1.0 + 0.0 + 0.5) / 3)
    assert constant_baseline(gt, mask=np.array([True, False, False, False]))["abs_rel"] == 0.0
