"""Self-supervised losses and view synthesis: exact cases, and a short training run that exports as trained."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from perception import losses  # noqa: E402
from perception.bench import synthetic_scene  # noqa: E402


def _img(seed=0, h=32, w=96):
    return torch.from_numpy(synthetic_scene(w, h, seed).astype(np.float32) / 255).permute(2, 0, 1)[None]


def test_ssim_and_photometric_are_zero_for_identical_images():
    x = _img()
    assert float(losses.photometric_error(x, x).max()) == pytest.approx(0.0, abs=1e-6)
    assert float(losses.photometric_error(x, 1 - x).mean()) > 0.1


def test_warp_with_identity_pose_is_the_source_and_a_sideways_move_shifts_a_plane():
    h, w, f = 32, 96, 50.0
    src = _img(1, h, w)
    K = torch.tensor([[[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]]])
    depth = torch.full((1, 1, h, w), 10.0)
    same = losses.warp(src, depth, torch.eye(4)[None], K)
    assert torch.allclose(same, src, atol=1e-5)
    # source camera 0.8 m to the left: points move +f*0.8/10 = 4 px right in the source image
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = 0.8
    shifted = losses.warp(src, depth, T, K)
    assert torch.allclose(shifted[..., :, 10:80], src[..., :, 14:84], atol=1e-4)


def test_axis_angle_round_trip_and_inverse():
    pose = torch.tensor([[0.1, -0.2, 0.05, 0.3, 0.0, -0.1]])
    T, Ti = losses.pose_to_matrix(pose), losses.pose_to_matrix(pose, invert=True)
    assert torch.allclose(T @ Ti, torch.eye(4)[None], atol=1e-6)
    R = T[0, :3, :3]
    assert torch.allclose(R @ R.T, torch.eye(3), atol=1e-6)


def test_automask_ignores_a_static_camera():
    x = torch.rand(1, 3, 32, 96, generator=torch.Generator().manual_seed(0))  # texture everywhere: no ties
    loss, used = losses.min_reprojection(x, [torch.roll(x, 3, 3)], [x.clone()])
    assert abs(float(loss)) < 1e-4 and not bool(used.any())
    # a source that is a worse match than the warp: every pixel is used
    loss, used = losses.min_reprojection(x, [x.clone()], [torch.roll(x, 3, 3)])
    assert bool(used.all())


def test_smoothness_and_disp_to_depth():
    img = _img(3)
    assert float(losses.smoothness(torch.ones(1, 1, 32, 96), img)) == 0.0
    _, depth = losses.disp_to_depth(torch.tensor([0.0, 1.0]))
    assert torch.allclose(depth, torch.tensor([100.0, 0.1]))


def _plane_views(h=48, w=128, f=60.0, z0=12.0, C=(0.6, -0.3, 1.0)):
    """Target and source views of a textured fronto-parallel plane at depth z0, rendered analytically.

    The source camera sits at ``C`` (target optical frame, no rotation); returns
    (target, source, depth, T_source<-target, K) as torch tensors.
    """

    def texture(X, Y):  # smooth, non-periodic over the field of view
        return np.stack([0.5 + 0.25 * np.sin(1.3 * X) * np.cos(0.9 * Y), 0.5 + 0.25 * np.sin(0.7 * X + 1.1 * Y),
                         0.5 + 0.2 * np.cos(1.7 * Y - 0.4 * X)], 0)  # fmt: skip

    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    target = texture((u - cx) * z0 / f, (v - cy) * z0 / f)
    zs = z0 - C[2]
    source = texture(C[0] + (u - cx) * zs / f, C[1] + (v - cy) * zs / f)
    T = torch.eye(4)[None].clone()
    T[0, :3, 3] = -torch.tensor(C)
    K = torch.tensor([[[f, 0, cx], [0, f, cy], [0, 0, 1]]], dtype=torch.float32)
    as_t = lambda a: torch.from_numpy(a.astype(np.float32))[None]  # noqa: E731
    return as_t(target), as_t(source), torch.full((1, 1, h, w), z0), T, K


def test_warping_a_textured_scene_with_its_true_depth_and_pose_reconstructs_the_target():
    target, source, depth, T, K = _plane_views()
    warped = losses.warp(source, depth, T, K)
    inner = (slice(None), slice(None), slice(8, -8), slice(12, -12))  # away from the border the source does not see
    assert float((warped - target)[inner].abs().max()) < 0.01
    assert float(losses.photometric_error(warped, target)[inner].mean()) < 0.005
    # the wrong depth does not: the loss sees depth
    wrong = losses.warp(source, depth * 1.5, T, K)
    assert float((wrong - target)[inner].abs().mean()) > 10 * float((warped - target)[inner].abs().mean())


def test_a_mirrored_triplet_warps_with_mirrored_intrinsics_and_pose():
    from perception.data import FLIP_X

    target, source, depth, T, K = _plane_views()
    w = target.shape[-1]
    Kf = K.clone()
    Kf[0, 0, 2] = (w - 1) - K[0, 0, 2]
    Tf = torch.from_numpy(FLIP_X.astype(np.float32)) @ T @ torch.from_numpy(FLIP_X.astype(np.float32))
    warped = losses.warp(source.flip(3), depth, Tf, Kf)
    inner = (slice(None), slice(None), slice(8, -8), slice(12, -12))
    assert float((warped - target.flip(3))[inner].abs().max()) < 0.01


def test_cross_scale_consistency_is_zero_for_a_constant_network():
    x = _img(4)
    value = losses.cross_scale_consistency(lambda im: torch.full_like(im[:, :1], 0.3), x)
    assert float(value) == pytest.approx(0.0, abs=1e-6)


def _ramp_net(slope):
    """A 'network' whose disparity is a ramp across the image, whatever it shows: inconsistent across scales."""

    def disp_fn(im):
        w = im.shape[-1]
        ramp = 0.5 + slope * (torch.arange(w, dtype=im.dtype) / w - 0.5)
        return ramp.expand(im.shape[0], 1, im.shape[2], w).contiguous()

    return disp_fn


def test_cross_scale_consistency_grows_with_disagreement_and_is_the_sum_of_its_terms():
    x = _img(5, 48, 128)
    small = losses.cross_scale_consistency(_ramp_net(0.1), x, torch.Generator().manual_seed(1))
    large = losses.cross_scale_consistency(_ramp_net(0.6), x, torch.Generator().manual_seed(1))
    assert 0 < float(small) < float(large)
    total, lo, hi = losses.cross_scale_consistency(
        _ramp_net(0.6), x, torch.Generator().manual_seed(1), return_terms=True
    )
    assert float(lo) > 0 and float(hi) > 0
    assert float(total) == pytest.approx(float(lo) + float(hi), rel=1e-6)
    assert float(total) == pytest.approx(float(large), rel=1e-6)  # the same draw: the same value


def test_cross_scale_consistency_leaves_out_auto_masked_pixels():
    x = _img(6, 48, 128)
    gen = lambda: torch.Generator().manual_seed(2)  # noqa: E731
    none_used = torch.zeros(1, 1, 48, 128, dtype=torch.bool)
    assert float(losses.cross_scale_consistency(_ramp_net(0.6), x, gen(), mask=none_used)) == 0.0
    all_used = torch.ones(1, 1, 48, 128, dtype=torch.bool)
    assert float(losses.cross_scale_consistency(_ramp_net(0.6), x, gen(), mask=all_used)) == pytest.approx(
        float(losses.cross_scale_consistency(_ramp_net(0.6), x, gen()))
    )


def test_the_low_scale_canvas_is_image_content_not_black():
    x = _img(7, 48, 128)
    seen = []
    losses.cross_scale_consistency(
        lambda im: (seen.append(im.clone()), im[:, :1])[1], x, torch.Generator().manual_seed(3)
    )
    canvas = seen[1]  # mid, low, high in that order
    assert float(canvas.min()) > 0.0 and float((canvas == 0).float().mean()) < 0.01
    assert not torch.allclose(canvas, x)  # the shrunk frame is pasted in


def test_a_short_training_run_exports_as_trained(tmp_path):
    import onnx

    from perception.data import CacheWriter
    from perception.export import export_model
    from perception.registry import get_card
    from perception.train import TrainConfig, fit, intrinsics_matrix

    base = synthetic_scene(200, 80, seed=7)
    writer = CacheWriter(tmp_path / "cache", (96, 32), 6, with_truth=False)
    for i in range(6):  # a camera panning sideways, no poses: the PoseNet learns the motion
        writer.add(np.roll(base, 2 * i, axis=1), intrinsics_matrix(200, 80), 0, i)
    seen = []
    cfg = TrainConfig(steps=3, batch=2, lr=1e-3, threads=1, log_every=1)
    last = fit("litemono-tiny", writer.close(["pan"]), tmp_path / "run", cfg, log=seen.append)
    assert [s["step"] for s in seen] == [1, 2, 3] and np.isfinite(last["loss"])
    report = export_model(
        get_card("litemono-tiny").at_size(96, 32), tmp_path / "t.onnx", checkpoint=tmp_path / "run" / "weights.pt"
    )
    meta = {p.key: p.value for p in onnx.load(report["path"]).metadata_props}
    assert meta["weights"] == "trained" and report["max_abs_diff"] <= 1e-4
