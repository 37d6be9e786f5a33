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


def test_cross_scale_consistency_is_zero_for_a_constant_network():
    x = _img(4)
    value = losses.cross_scale_consistency(lambda im: torch.full_like(im[:, :1], 0.3), x)
    assert float(value) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.slow
def test_short_training_run_exports_as_trained(tmp_path):
    import onnx

    from perception.export import export_model
    from perception.registry import get_card
    from perception.train import TrainConfig, intrinsics_matrix, train

    base = synthetic_scene(200, 80, seed=7)
    frames = [np.roll(base, 2 * i, axis=1) for i in range(6)]  # a camera panning sideways
    seen = []
    last = train(
        "litemono-tiny",
        frames,
        intrinsics_matrix(200, 80),
        size=(96, 32),
        config=TrainConfig(steps=3, batch=2, lr=1e-3, threads=1),
        out=tmp_path / "ckpt.pt",
        log=seen.append,
    )
    assert [s["step"] for s in seen] == [1, 2, 3] and np.isfinite(last["loss"])
    report = export_model(
        get_card("litemono-tiny").at_size(96, 32), tmp_path / "t.onnx", checkpoint=tmp_path / "ckpt.pt"
    )
    meta = {p.key: p.value for p in onnx.load(report["path"]).metadata_props}
    assert meta["weights"] == "trained" and report["max_abs_diff"] <= 1e-4
