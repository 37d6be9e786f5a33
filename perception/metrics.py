"""Depth accuracy metrics (the Eigen protocol) and the scale policy for relative depth models.

Pure numpy, no torch: ``flights.compare`` and the runtime both use it.

Eigen protocol (Eigen et al. 2014, as used by Monodepth2 / Lite-Mono / RTS-Mono):
valid pixels are those whose truth is finite and inside ``[min_depth, cap]``;
monocular (relative) predictions are first multiplied by the per-image median
ratio ``median(gt) / median(pred)`` over the valid pixels; the prediction is then
clipped to ``[min_depth, cap]`` and these are reported:

* ``abs_rel``  = mean(|d - d*| / d*)
* ``sq_rel``   = mean((d - d*)^2 / d*)
* ``rmse``     = sqrt(mean((d - d*)^2))
* ``rmse_log`` = sqrt(mean((log d - log d*)^2))
* ``a1, a2, a3`` = fraction of pixels with max(d/d*, d*/d) < 1.25, 1.25^2, 1.25^3

With ``depth_bins`` (edges in metres) :func:`eigen_metrics` also returns the
sums that Abs Rel and δ<1.25 per truth-depth range are made of, so a caller can
pool them over frames by pixel (:func:`pool_depth_bins`): a frame may hold only
a few pixels of one range, and a mean of per-frame means would weigh those as
much as a frame full of them.

Scale policy for relative models (self-supervised monocular networks predict
depth only up to an unknown scale):

* in simulation, where truth depth exists, the scale is the per-frame median
  ratio against truth (:func:`median_scale`) — the Eigen protocol's own choice,
  so numbers compare with the papers';
* in real flights there is no truth: :func:`ground_plane_scale` fits the scale
  that makes the predicted depth of the pixels that look at the ground agree
  with a flat ground plane ``height_m`` below the camera (height above ground
  from telemetry: the rangefinder if present, else altitude above home), given
  the camera's attitude.  :func:`apply_scale` multiplies a depth map by a scale;
  :func:`choose_scale` applies this policy given what is at hand.

Metric models (card ``relative: false``) are used as they are (scale 1).

KITTI (Eigen split): :func:`kitti_mask` is Monodepth2's evaluation mask — the
Garg crop (:func:`garg_crop_mask`) and the strict range ``min_depth < d* < cap``.
:func:`constant_baseline` scores a prediction that is one constant everywhere
(median-scaled, so it is ``median(d*)``): the "no information" floor a model
should beat.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

METRIC_NAMES = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
# Garg et al.'s crop as fractions of the image: rows top..bottom, columns left..right (Monodepth2's numbers).
GARG_CROP = (0.40810811, 0.99189189, 0.03594771, 0.96405229)


def valid_mask(
    gt: np.ndarray, pred: np.ndarray | None = None, cap: float = 80.0, min_depth: float = 1e-3
) -> np.ndarray:
    """Pixels with finite truth inside ``[min_depth, cap]`` (and a finite, positive prediction if given)."""
    gt = np.asarray(gt)
    with np.errstate(invalid="ignore"):
        mask = np.isfinite(gt) & (gt >= min_depth) & (gt <= cap)
        if pred is not None:
            pred = np.asarray(pred)
            mask &= np.isfinite(pred) & (pred > 0)
    return mask


def median_scale(pred: np.ndarray, gt: np.ndarray, cap: float = 80.0, min_depth: float = 1e-3) -> float:
    """The per-image scale ``median(gt) / median(pred)`` over valid pixels; ``nan`` when none are valid."""
    pred, gt = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction {pred.shape} and truth {gt.shape} differ in shape")
    mask = valid_mask(gt, pred, cap, min_depth)
    if not mask.any():
        return float("nan")
    return float(np.median(gt[mask]) / np.median(pred[mask]))


def eigen_metrics(
    pred: np.ndarray,
    gt: np.ndarray,
    cap: float = 80.0,
    min_depth: float = 1e-3,
    median_scaling: bool = True,
    mask: np.ndarray | None = None,
    depth_bins: tuple[float, ...] | None = None,
) -> dict[str, float]:
    """Eigen metrics of one depth map against truth (both metres, same shape; truth may hold nan/inf).

    Returns ``abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3`` plus ``scale`` (the
    median scale applied, 1.0 without median scaling) and ``n_valid``.  With no
    valid pixel every metric is ``nan``.  ``mask`` (boolean, same shape)
    narrows the valid pixels further, e.g. to :func:`kitti_mask`.  With
    ``depth_bins`` (increasing edges, metres) it also returns ``by_depth``: a
    3 x bins array of, per truth range ``[edges[i], edges[i+1])`` (the last
    one closed), the valid pixels, their sum of ``|d - d*| / d*`` and how many
    have δ < 1.25; valid truth outside the edges is left out.
    """
    pred, gt = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction {pred.shape} and truth {gt.shape} differ in shape")
    use = valid_mask(gt, pred, cap, min_depth)
    if mask is not None:
        if np.shape(mask) != gt.shape:
            raise ValueError(f"mask {np.shape(mask)} and truth {gt.shape} differ in shape")
        use &= np.asarray(mask, dtype=bool)
    n = int(use.sum())
    if n == 0:
        empty = {} if depth_bins is None else {"by_depth": np.zeros((3, len(depth_bins) - 1))}
        return {**{k: float("nan") for k in METRIC_NAMES}, "scale": float("nan"), "n_valid": 0, **empty}
    d_true = gt[use]
    d = pred[use]
    scale = float(np.median(d_true) / np.median(d)) if median_scaling else 1.0
    d = np.clip(d * scale, min_depth, cap)
    ratio = np.maximum(d / d_true, d_true / d)
    diff = d - d_true
    rel = np.abs(diff) / d_true
    good = ratio < 1.25  # δ1's pixels, also counted per depth range
    out = {
        "abs_rel": float(np.mean(rel)),
        "sq_rel": float(np.mean(diff**2 / d_true)),
        "rmse": float(np.sqrt(np.mean(diff**2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(d) - np.log(d_true)) ** 2))),
        "a1": float(np.mean(good)),
        "a2": float(np.mean(ratio < 1.25**2)),
        "a3": float(np.mean(ratio < 1.25**3)),
        "scale": scale,
        "n_valid": n,
    }
    if depth_bins is not None:
        out["by_depth"] = _depth_bin_sums(d_true, rel, good, np.asarray(depth_bins, dtype=np.float64))
    return out


def _depth_bin_sums(d_true: np.ndarray, rel: np.ndarray, good: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Per truth range: pixels, sum of ``rel`` (|d - d*| / d*) and count of ``good`` (δ < 1.25)."""
    bins = len(edges) - 1
    idx = np.searchsorted(edges, d_true, side="right") - 1
    idx[d_true == edges[-1]] = bins - 1  # the last range includes its upper edge (the cap)
    keep = (idx >= 0) & (idx < bins)
    idx = idx[keep]
    return np.stack([
        np.bincount(idx, minlength=bins),
        np.bincount(idx, weights=rel[keep], minlength=bins),
        np.bincount(idx, weights=good[keep], minlength=bins),
    ]).astype(np.float64)  # fmt: skip


def pool_depth_bins(per_frame: list[np.ndarray], edges) -> list[dict]:
    """Sum ``by_depth`` arrays of many frames into one row per range: ``range_m, pixels, share, abs_rel, a1``.

    Pooled by pixel; a range with no pixel has ``abs_rel`` and ``a1`` ``nan``.
    """
    total = np.sum(per_frame, axis=0) if per_frame else np.zeros((3, len(edges) - 1))
    n, rel, good = total
    with np.errstate(invalid="ignore", divide="ignore"):
        share, abs_rel, a1 = n / max(n.sum(), 1), rel / n, good / n
    return [
        {"range_m": [float(edges[i]), float(edges[i + 1])], "pixels": int(n[i]), "share": float(share[i]),
         "abs_rel": float(abs_rel[i]), "a1": float(a1[i])}
        for i in range(len(n))
    ]  # fmt: skip


def garg_crop_mask(height: int, width: int) -> np.ndarray:
    """Garg's crop (:data:`GARG_CROP`, truncated to whole pixels as Monodepth2 does) as a boolean H x W mask."""
    top, bottom, left, right = (int(f * n) for f, n in zip(GARG_CROP, (height, height, width, width)))
    mask = np.zeros((height, width), dtype=bool)
    mask[top:bottom, left:right] = True
    return mask


def kitti_mask(gt: np.ndarray, cap: float = 80.0, min_depth: float = 1e-3) -> np.ndarray:
    """Monodepth2's KITTI evaluation pixels: inside the Garg crop with ``min_depth < gt < cap`` (strict)."""
    gt = np.asarray(gt)
    with np.errstate(invalid="ignore"):
        return garg_crop_mask(*gt.shape) & (gt > min_depth) & (gt < cap)


def constant_baseline(
    gt: np.ndarray,
    cap: float = 80.0,
    min_depth: float = 1e-3,
    mask: np.ndarray | None = None,
    depth_bins: tuple[float, ...] | None = None,
) -> dict[str, float]:
    """Eigen metrics of a constant prediction, median-scaled (so ``median(gt)`` everywhere): no information."""
    gt = np.asarray(gt, dtype=np.float64)
    return eigen_metrics(np.ones_like(gt), gt, cap, min_depth, median_scaling=True, mask=mask, depth_bins=depth_bins)


def mean_metrics(per_frame: list[dict[str, float]]) -> dict[str, float]:
    """The mean of per-frame metric dicts (frames with no valid pixel are skipped), as the papers average."""
    rows = [m for m in per_frame if m.get("n_valid", 1) > 0]
    if not rows:
        return {k: float("nan") for k in (*METRIC_NAMES, "scale")}
    return {k: float(np.mean([m[k] for m in rows])) for k in (*METRIC_NAMES, "scale")}


@lru_cache(maxsize=4)
def _pixel_rays(h: int, w: int, fx: float, fy: float, cx: float, cy: float) -> tuple[np.ndarray, np.ndarray]:
    """Rays through the pixel centres (z = 1) and their lengths; a flight asks for the same camera every frame."""
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    norm = np.linalg.norm(rays, axis=-1)
    rays.flags.writeable = norm.flags.writeable = False  # shared between calls
    return rays, norm


def ground_plane_scale(
    depth: np.ndarray,
    K: np.ndarray,
    R_level_from_cam: np.ndarray,
    height_m: float,
    max_range_m: float = 80.0,
    min_ray_down: float = 0.05,
) -> float:
    """Scale for a relative depth map from a flat ground ``height_m`` below the camera.

    ``K`` is the 3x3 intrinsic matrix of ``depth``'s resolution;
    ``R_level_from_cam`` rotates camera-optical vectors (x right, y down, z forward)
    into a gravity-aligned frame whose z axis points down (e.g. NED: R_ned_from_body @ R_body_from_cam).
    For each pixel whose ray points down by more than ``min_ray_down`` (sine of
    the depression angle) the ground plane predicts depth ``height_m / ray_down``
    (z-depth, since rays are built with z = 1); pixels predicted beyond
    ``max_range_m`` are dropped.  The scale is the median of predicted/estimated
    depth over those pixels, so obstacles above the ground (a minority) do not
    move it much.  ``nan`` when no pixel sees the ground (camera level and high).
    """
    depth = np.asarray(depth, dtype=np.float64)
    h, w = depth.shape
    if not (height_m > 0 and np.isfinite(height_m)):
        return float("nan")
    rays, norm = _pixel_rays(h, w, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    down = rays @ np.asarray(R_level_from_cam, dtype=np.float64)[2]  # z (down) component of each ray, z_cam = 1
    ground = (down / norm) > min_ray_down
    expected = np.full_like(depth, np.inf)
    expected[ground] = height_m / down[ground]
    with np.errstate(invalid="ignore"):
        use = ground & (expected <= max_range_m) & np.isfinite(depth) & (depth > 0)
    if use.sum() < 16:
        return float("nan")
    return float(np.median(expected[use] / depth[use]))


def choose_scale(
    depth: np.ndarray,
    relative: bool,
    truth: np.ndarray | None = None,
    K: np.ndarray | None = None,
    R_level_from_cam: np.ndarray | None = None,
    height_m: float | None = None,
    cap: float = 80.0,
) -> tuple[float, str]:
    """The scale policy in one call: ``(scale, how)``.

    ``how`` is ``"metric"`` (relative is False: scale 1), ``"median-vs-truth"``
    (truth given: sim), ``"ground-plane"`` (intrinsics, attitude and height
    above ground given: real flights) or ``"none"`` (nothing to scale with:
    scale nan, so a relative map is never shown as if it were metric).
    """
    if not relative:
        return 1.0, "metric"
    if truth is not None:
        return median_scale(depth, truth, cap=cap), "median-vs-truth"
    if K is not None and R_level_from_cam is not None and height_m is not None:
        return ground_plane_scale(depth, K, R_level_from_cam, height_m, max_range_m=cap), "ground-plane"
    return float("nan"), "none"


MIN_GROUND_SCALE_HEIGHT_M = 2.0  # below this the camera sees its own landing spot, not a ground plane to scale by


def flight_scale(
    depth: np.ndarray,
    relative: bool,
    K: np.ndarray | None,
    R_level_from_cam: np.ndarray | None,
    height_m: float | None,
    cap: float = 80.0,
) -> float | None:
    """The metric scale of one in-flight depth map (no truth): 1 if metric, the ground-plane scale if relative.

    None where it cannot be told: no pose, on or near the ground (under
    :data:`MIN_GROUND_SCALE_HEIGHT_M`), or no pixel sees the ground.  What ``fly``
    and ``replay`` both record in ``/depth/<model>/stats``.
    """
    if not relative:
        return 1.0
    if K is None or R_level_from_cam is None or height_m is None or not height_m >= MIN_GROUND_SCALE_HEIGHT_M:
        return None
    s, _ = choose_scale(depth, True, K=K, R_level_from_cam=R_level_from_cam, height_m=height_m, cap=cap)
    return float(s) if np.isfinite(s) else None


def apply_scale(depth: np.ndarray, scale: float) -> np.ndarray:
    """``depth * scale`` as float32 (nan stays nan); a non-finite scale gives an all-nan map."""
    if not np.isfinite(scale):
        return np.full(np.shape(depth), np.nan, dtype=np.float32)
    return (np.asarray(depth, dtype=np.float32) * np.float32(scale)).astype(np.float32)


__all__ = [
    "GARG_CROP",
    "METRIC_NAMES",
    "apply_scale",
    "choose_scale",
    "constant_baseline",
    "eigen_metrics",
    "flight_scale",
    "garg_crop_mask",
    "ground_plane_scale",
    "kitti_mask",
    "mean_metrics",
    "median_scale",
    "pool_depth_bins",
    "valid_mask",
]
