"""Bad input ends in one clear message: corrupt .onnx, wrong input rank, card missing a field, wrong image."""

import shutil
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from flights.common.config import ConfigError
from flights.common.errors import UserError
from perception import load_estimator
from perception.card import load_card
from perception.registry import CARDS_DIR, import_model, user_models_dir


def user_card(tmp_path: Path, size=(64, 32), drop: str | None = None) -> Path:
    text = f"""\
name: my-depth
version: "1.0"
task: depth
description: a user model
params: 10
gflops: 0.001
input: {{size: [{size[0]}, {size[1]}], multiple: 16}}
output: {{kind: depth, min_depth: 0.5, max_depth: 50.0, relative: false}}
weights: {{status: user}}
licence: Apache-2.0
training_data: my flights
"""
    if drop:
        text = "\n".join(line for line in text.splitlines() if not line.startswith(drop + ":")) + "\n"
    p = tmp_path / "card.yaml"
    p.write_text(text)
    return p


def tiny_onnx(path: Path, in_shape, out_shape, op="Identity-ish"):
    """A real ONNX graph: depth = 2 + mean over channels of the input (rank as given)."""
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, in_shape)
    y = helper.make_tensor_value_info("depth", TensorProto.FLOAT, out_shape)
    nodes = [
        helper.make_node("ReduceMean", ["image", "axes"], ["m"], keepdims=1),
        helper.make_node("Abs", ["m"], ["a"]),
        helper.make_node("Add", ["a", "two"], ["depth"]),
    ]
    inits = [
        helper.make_tensor("axes", TensorProto.INT64, [1], [1 if len(in_shape) == 4 else 0]),
        helper.make_tensor("two", TensorProto.FLOAT, [], [2.0]),
    ]
    graph = helper.make_graph(nodes, "g", [x], [y], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    onnx.save(model, str(path))
    return path


def test_corrupt_onnx(tmp_path):
    bad = tmp_path / "broken.onnx"
    bad.write_bytes(b"\x08\x07garbage that is not a protobuf" * 10)
    with pytest.raises(UserError, match=r"broken.onnx: not a readable ONNX file"):
        load_estimator(bad)
    with pytest.raises(UserError, match=r"broken.onnx: ONNX Runtime cannot load it"):
        load_estimator(bad, card=user_card(tmp_path), backend="onnxruntime")


def test_user_model_with_wrong_input_rank(tmp_path):
    path = tiny_onnx(tmp_path / "rank3.onnx", [3, 32, 64], [1, 32, 64])
    with pytest.raises(UserError, match=r"rank3.onnx: input 'image' must have rank 4"):
        import_model(path, user_card(tmp_path))
    assert not (user_models_dir() / "my-depth").exists()


def test_user_model_with_wrong_size_is_named(tmp_path):
    path = tiny_onnx(tmp_path / "m.onnx", [1, 3, 48, 64], [1, 1, 48, 64])
    with pytest.raises(UserError, match=r"card says \(N, 3, 32, 64\)"):
        import_model(path, user_card(tmp_path))


def test_card_missing_a_field(tmp_path):
    p = user_card(tmp_path, drop="output")
    with pytest.raises(ConfigError, match=r"card.yaml:\d+: output: required key is missing"):
        load_card(p)
    assert isinstance(ConfigError("a", "b", 1, "c"), UserError)


def test_builtin_cards_reject_bad_sizes(tmp_path):
    text = (CARDS_DIR / "litemono-small.yaml").read_text().replace("size: [640, 192]", "size: [640, 190]")
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(ConfigError, match="divisible by 16"):
        load_card(tmp_path / "c.yaml")


def test_good_user_model_imports_and_runs_metric(tmp_path):
    path = tiny_onnx(tmp_path / "ok.onnx", ["N", 3, 32, 64], ["N", 1, 32, 64])
    card = import_model(path, user_card(tmp_path), name="my-metric")
    assert card.weights_status == "user" and card.name == "my-metric"
    est = load_estimator("my-metric", backend="onnxruntime", threads=1)
    res = est.infer(np.full((90, 160, 3), 128, np.uint8))
    assert res.relative is False and res.depth_m.shape == (90, 160)
    # depth = 2 + |mean of the normalised image|: the runtime normalised with the card's defaults
    expected = 2 + abs((128 / 255 - 0.45) / 0.225)
    np.testing.assert_allclose(res.depth_m, expected, rtol=1e-5)
    shutil.rmtree(user_models_dir() / "my-metric")


def test_image_of_wrong_dtype_from_the_runtime(tmp_path):
    path = tiny_onnx(tmp_path / "ok.onnx", ["N", 3, 32, 64], ["N", 1, 32, 64])
    est = load_estimator(path, card=user_card(tmp_path), backend="onnxruntime")
    with pytest.raises(UserError, match=r"expected dtype uint8 \(0-255\), got float64"):
        est.infer(np.zeros((90, 160, 3)))
