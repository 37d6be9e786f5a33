"""The torch-free runtime on real ONNX Runtime / OpenVINO sessions of exported models."""

import numpy as np
import pytest

from flights.common.errors import UserError
from perception import DepthResult, ModelCard, list_models, load_estimator
from perception.registry import cached_onnx_path, get_card

from .conftest import SMALL

UNTRAINED = "rtsmono-s"  # a built-in that ships no weights: exported from its seeded definition on first use


@pytest.fixture(scope="module")
def est():
    return load_estimator(UNTRAINED, input_size=SMALL, backend="onnxruntime", threads=2)


def camera_image(w=240, h=135, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.random((h, w, 3)) * 255).astype(np.uint8)


def test_untrained_builtin_is_exported_into_the_cache_and_labelled(est):
    assert isinstance(est.card, ModelCard)
    assert est.card.weights_status == "untrained" and est.card.input_size == SMALL
    assert cached_onnx_path(est.card).exists()
    assert est.card.output_kind == "disparity" and est.card.min_depth == 0.1 and est.card.max_depth == 100.0


def test_infer_gives_depth_at_camera_resolution(est):
    res = est.infer(camera_image())
    assert isinstance(res, DepthResult)
    assert res.depth_m.shape == (135, 240) and res.depth_m.dtype == np.float32
    assert res.relative is True
    finite = res.depth_m[np.isfinite(res.depth_m)]
    lo, hi = est.card.min_depth, est.card.max_depth
    assert finite.size == res.depth_m.size and (finite >= lo).all() and (finite <= hi).all()
    assert set(res.latency_ms) == {"pre", "infer", "post", "total"}
    assert res.latency_ms["total"] >= res.latency_ms["infer"] > 0


def test_batch_matches_single(est):
    imgs = [camera_image(seed=i) for i in range(3)]
    batch = est.infer_batch(imgs, batch_size=2)
    assert len(batch) == 3
    for img, r in zip(imgs, batch):
        np.testing.assert_allclose(r.depth_m, est.infer(img).depth_m, rtol=1e-4)


def test_unknown_model_lists_known_names():
    with pytest.raises(UserError) as err:
        load_estimator("rtsmono-xxl")
    msg = str(err.value)
    assert "unknown model 'rtsmono-xxl'" in msg and "rtsmono-xs" in msg and "litemono-8m" in msg


def test_every_builtin_is_listed_trained_exactly_when_it_ships_weights():
    names = [c.name for c in list_models()]
    for n in (
        "rtsmono-xs",
        "rtsmono-s",
        "litemono-tiny",
        "litemono-small",
        "litemono",
        "litemono-8m",
        "resnet18",
        "posenet",
    ):
        assert n in names
        card = get_card(n)
        assert card.weights_status == ("trained" if card.weights.onnx else "untrained")
    assert get_card(UNTRAINED).weights_status == "untrained"


@pytest.mark.parametrize("bad", [np.zeros((64, 64, 3), np.float32), np.zeros((64, 64), np.uint8), [[1, 2, 3]]])
def test_bad_image_is_one_clear_message(est, bad):
    with pytest.raises(UserError, match="expected"):
        est.infer(bad)


def test_openvino_backend_agrees_with_onnxruntime(est):
    pytest.importorskip("openvino")
    img = camera_image(seed=3)
    ref = est.infer(img).depth_m
    f32 = load_estimator(UNTRAINED, input_size=SMALL, backend="openvino", precision="fp32", threads=2)
    assert f32.backend_label == "openvino:CPU:fp32"
    np.testing.assert_allclose(f32.infer(img).depth_m, ref, rtol=1e-4)
    # a batch runs one frame per request on parallel streams (threads=2) or as one static batch (threads=1):
    # either way each frame's depth is its own, in the input's order
    frames = [img, *(camera_image(seed=s) for s in (4, 5, 6, 7))]
    singles = [f32.infer(f).depth_m for f in frames]
    one_thread = load_estimator(UNTRAINED, input_size=SMALL, backend="openvino", precision="fp32", threads=1)
    for runner in (f32, one_thread):
        batch = runner.infer_batch(frames, batch_size=4)  # a full batch of 4, then a batch of 1
        assert len(batch) == len(frames)
        for got, want in zip(batch, singles):
            np.testing.assert_allclose(got.depth_m, want, rtol=1e-4)
    assert f32.backend._queue is not None and one_thread.backend._queue is None
    # distinct frames differ far beyond the tolerance (~3 % here), so a reordering would show
    assert all(np.nanmax(np.abs(a - b) / b) > 100 * 1e-4 for a, b in zip(singles, singles[1:]))
    auto = load_estimator(UNTRAINED, input_size=SMALL, backend="auto", threads=2)
    assert auto.backend.name == "openvino"  # an x86 CPU with openvino installed and no GPU provider
    rel = np.nanmean(np.abs(auto.infer(img).depth_m - ref) / ref)
    assert rel < 0.02  # bf16 (where the CPU has it) changes depth by well under 2 %


def test_crop_policy_marks_outside_as_unknown(est):
    import dataclasses

    from perception.runtime import DepthEstimator

    card = dataclasses.replace(est.card, input=dataclasses.replace(est.card.input, resize="crop"))
    crop = DepthEstimator(est.path, card, backend="onnxruntime", threads=1)
    img = camera_image(240, 180)  # 4:3 camera, 3:1 network: a centre band of 240x80 is used
    res = crop.infer(img)
    depth = res.depth_m
    assert depth.shape == (180, 240)
    rows = np.isfinite(depth).all(axis=1)
    assert rows.sum() == 80 and rows[50:130].all() and not rows[:50].any() and not rows[130:].any()
    # at the network's scale: the whole 4:3 view, the network's own rows in its centre band and nan around them
    w, h = SMALL
    assert res.native_m.shape == (round(180 * w / 240), w)
    rows = np.isfinite(res.native_m).all(axis=1)
    assert rows.sum() == h and not np.isfinite(res.native_m[~rows]).any()
    np.testing.assert_array_equal(res.native_m[rows], crop.post.to_depth(res.network_output.squeeze()))


def test_native_depth_is_the_networks_own_and_resizes_to_the_camera_depth(est):
    """What records store (``native_m``) is the network's output as depth; ``depth_m`` is it at camera size."""
    import cv2

    img = camera_image(seed=3)
    res = est.infer(img)
    assert res.native_m.shape == (SMALL[1], SMALL[0])
    np.testing.assert_array_equal(res.native_m, est.post.to_depth(res.network_output.squeeze()))
    want = cv2.resize(res.native_m, (240, 135), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(res.depth_m, want)
    assert res.depth_m is res.depth_m  # made once


def test_bgr_input_is_swapped_to_the_cards_order(est):
    from perception.runtime import DepthEstimator

    img = camera_image(seed=9)
    bgr = DepthEstimator(est.path, est.card, backend="onnxruntime", threads=1, color="bgr")
    np.testing.assert_allclose(bgr.infer(img[:, :, ::-1].copy()).depth_m, est.infer(img).depth_m, rtol=1e-5)


def test_pose_network_is_not_a_depth_estimator():
    with pytest.raises(UserError, match="posenet is a pose network"):
        load_estimator("posenet", input_size=SMALL)


def test_unknown_backend_and_precision():
    with pytest.raises(UserError, match="choose one of auto, onnxruntime, openvino, cuda, tensorrt"):
        load_estimator("rtsmono-xs", input_size=SMALL, backend="tensorflow")
    with pytest.raises(UserError, match="bf16 needs --backend openvino"):
        load_estimator("rtsmono-xs", input_size=SMALL, backend="onnxruntime", precision="bf16")


def test_gpu_backends_say_what_this_onnxruntime_lacks_and_fp16_is_tensorrts():
    """No GPU is lent to this project: the CUDA/TensorRT paths are tested for their messages and options only."""
    import onnxruntime as ort

    from perception.runtime_backends import GPU_BACKENDS

    have = ort.get_available_providers()
    for backend, providers in GPU_BACKENDS.items():
        if providers[0] in have:
            continue  # this machine has it: nothing to refuse
        with pytest.raises(UserError, match=rf"backend {backend}: this ONNX Runtime .* has no {providers[0]} .* "
                           r"install onnxruntime-gpu"):  # fmt: skip
            load_estimator("rtsmono-xs", input_size=SMALL, backend=backend)
    with pytest.raises(UserError, match=r"precision fp16 needs --backend tensorrt"):
        load_estimator("rtsmono-xs", input_size=SMALL, backend="onnxruntime", precision="fp16")
    with pytest.raises(UserError, match=r"precision fp16 with backend cuda: fp16 engines are TensorRT's"):
        load_estimator("rtsmono-xs", input_size=SMALL, backend="cuda", precision="fp16")


def test_tensorrt_and_cuda_provider_options(tmp_path, monkeypatch):
    from perception.runtime_backends import provider_options

    monkeypatch.setenv("UAVDEPTH_TRT_CACHE", str(tmp_path / "trt"))
    trt, cuda, cpu = provider_options(
        ["TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"], "fp16"
    )
    assert trt["trt_fp16_enable"] == "True" and trt["trt_engine_cache_enable"] == "True"
    assert trt["trt_engine_cache_path"] == trt["trt_timing_cache_path"] == str(tmp_path / "trt")
    assert provider_options(["TensorrtExecutionProvider"], "fp32")[0]["trt_fp16_enable"] == "False"
    assert cuda["device_id"] == "0" and cpu == {}
    assert all(isinstance(v, str) for v in (*trt.values(), *cuda.values()))  # ONNX Runtime takes strings


def test_models_bench_with_a_gpu_backend_this_machine_lacks_is_one_message(cli):
    import onnxruntime as ort

    if "TensorrtExecutionProvider" in ort.get_available_providers():
        pytest.skip("this machine has TensorRT")
    r = cli("models", "bench", "--models", "rtsmono-xs", "--backend", "tensorrt", "--no-torch", timeout=120)
    assert r.returncode == 2 and "has no TensorrtExecutionProvider" in r.stderr and "Traceback" not in r.stderr
