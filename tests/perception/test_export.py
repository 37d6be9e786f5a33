"""ONNX export: parity with PyTorch for every model, folded positional encoding, metadata, fp16/int8."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from flights.common.errors import UserError  # noqa: E402
from perception.card import CARD_METADATA_KEY  # noqa: E402
from perception.export import deploy_module, export_model, sample_input  # noqa: E402
from perception.registry import BUILTIN_NAMES, get_card  # noqa: E402

from .conftest import SMALL  # noqa: E402


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("onnx")
    out = {}
    for name in BUILTIN_NAMES:
        card = get_card(name).at_size(*SMALL)
        out[name] = (card, export_model(card, root / f"{name}.onnx"))
    return out


def _ort(path, x):
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return sess.run(None, {"image": x})[0]


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_onnx_matches_pytorch(exported, name):
    card, report = exported[name]
    assert report["max_abs_diff"] <= 1e-4
    # an independent input, batch 2 (the batch axis is dynamic)
    x = sample_input(card, batch=2, seed=7)
    with torch.no_grad():
        ref = deploy_module(card)(torch.from_numpy(x)).numpy()
    got = _ort(report["path"], x)
    assert got.shape == ref.shape
    assert np.max(np.abs(got - ref)) <= 1e-4


def test_metadata_opset_and_folded_positional_encoding(exported):
    card, report = exported["rtsmono-xs"]
    model = onnx.load(report["path"])
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    meta = {p.key: p.value for p in model.metadata_props}
    for key in ("name", "version", "input_size", "normalisation", "output_kind", "min_depth", "max_depth"):
        assert key in meta
    assert meta["input_size"] == "192x64" and meta["output_kind"] == "disparity"
    assert meta["weights"] == card.weights.status  # a trained built-in exports its shipped weights, labelled so
    assert json.loads(meta["normalisation"])["mean"] == [0.45, 0.45, 0.45]
    assert json.loads(meta[CARD_METADATA_KEY])["name"] == "rtsmono-xs"
    assert "training_data" in meta and "licence" in meta
    ops = {n.op_type for n in model.graph.node}
    assert not ops & {"CumSum", "Sin", "Cos"}, "the positional encoding must be folded to a constant"
    assert "LayerNormalization" in ops


@pytest.mark.slow
def test_headline_model_at_640x192(tmp_path):
    card = get_card("rtsmono-xs")
    report = export_model(card, tmp_path / "xs.onnx")
    x = sample_input(card, seed=3)
    with torch.no_grad():
        ref = deploy_module(card)(torch.from_numpy(x)).numpy()
    assert np.max(np.abs(_ort(report["path"], x) - ref)) <= 1e-4


def test_fp16_and_int8_variants(tmp_path):
    import cv2

    from perception.bench import synthetic_scene

    card = get_card("litemono-tiny").at_size(*SMALL)
    r16 = export_model(card, tmp_path / "t16.onnx", fp16=True)
    assert r16["precision"] == "fp16" and r16["max_abs_diff"] < 0.05
    m16 = onnx.load(r16["path"])
    assert any(t.data_type == onnx.TensorProto.FLOAT16 for t in m16.graph.initializer)
    calib = tmp_path / "calib"
    calib.mkdir()
    for i in range(4):
        cv2.imwrite(str(calib / f"{i}.png"), synthetic_scene(seed=i))
    r8 = export_model(card, tmp_path / "t8.onnx", int8=True, calibrate=calib)
    assert r8["precision"] == "int8" and r8["max_abs_diff"] < 0.1
    assert "QuantizeLinear" in {n.op_type for n in onnx.load(r8["path"]).graph.node}


def test_int8_by_nncf_and_by_onnxruntime_both_run_near_fp32(tmp_path):
    """Each quantiser writes QDQ ONNX that says which tool made it, and its depth stays near fp32's."""
    import cv2

    from perception.bench import synthetic_scene
    from perception.export import int8_quantizer, nncf_installed

    card = get_card("litemono-tiny").at_size(*SMALL)  # attention blocks, as RTS-Mono has; the smallest
    calib = tmp_path / "calib"
    calib.mkdir()
    for i in range(6):
        cv2.imwrite(str(calib / f"{i}.png"), synthetic_scene(*SMALL, seed=i))
    x = sample_input(card)
    ref = _ort(export_model(card, tmp_path / "f32.onnx")["path"], x)
    tools = ["onnxruntime"] + (["nncf"] if nncf_installed() else [])
    for tool in tools:
        r = export_model(card, tmp_path / f"{tool}.onnx", int8=True, calibrate=calib, quantizer=tool)
        model = onnx.load(r["path"])
        meta = {p.key: p.value for p in model.metadata_props}
        assert r["quantizer"] == tool and meta["quantizer"] == tool and meta["precision"] == "int8"
        assert "QuantizeLinear" in {n.op_type for n in model.graph.node}
        out = _ort(r["path"], x)
        assert np.mean(np.abs(out - ref) / np.abs(ref)) < 0.1, tool  # int8 disparity within 10 % of fp32's
    assert int8_quantizer("auto") == ("nncf" if nncf_installed() else "onnxruntime")
    with pytest.raises(UserError, match="--quantizer 'tflite'"):
        int8_quantizer("tflite")
