"""Model cards with NaN/inf numbers (in YAML or in the JSON embedded in an ONNX file) are refused, naming the key."""

import dataclasses
import math

import pytest

from flights.common.config import ConfigError
from perception.card import InputSpec, OutputSpec, card_from_dict, load_card

CARD = """\
name: my-depth
version: "1.0"
task: depth
description: a user model
params: 10
gflops: 0.001
input: {size: [64, 32], multiple: 16, std: [0.2, 0.2, 0.2]}
output: {kind: depth, min_depth: 0.5, max_depth: 50.0, relative: false}
weights: {status: user}
licence: Apache-2.0
training_data: my flights
"""


@pytest.mark.parametrize(
    "old, new, path",
    [
        ("std: [0.2, 0.2, 0.2]", "std: [0.2, .nan, 0.2]", "input.std[1]"),
        ("std: [0.2, 0.2, 0.2]", "std: [0.2, 0.2, .inf]", "input.std[2]"),
        ("min_depth: 0.5", "min_depth: .nan", "output.min_depth"),
        ("max_depth: 50.0", "max_depth: .inf", "output.max_depth"),
        ("gflops: 0.001", "gflops: .nan", "gflops"),
    ],
)
def test_non_finite_card_numbers_name_the_key(tmp_path, old, new, path):
    p = tmp_path / "card.yaml"
    p.write_text(CARD.replace(old, new))
    with pytest.raises(ConfigError) as err:
        load_card(p)
    assert err.value.path == path and "finite" in str(err.value)
    assert str(err.value).startswith(f"{p}:")


def test_embedded_json_card_with_nan_is_refused():
    import yaml

    data = yaml.safe_load(CARD)
    data["output"]["max_depth"] = math.nan
    with pytest.raises(ConfigError, match=r"x\.onnx \[card\]: output\.max_depth: expected a finite number"):
        card_from_dict(data, "x.onnx [card]")


def test_card_objects_refuse_non_finite_numbers_when_built_in_code():
    out = OutputSpec(kind="depth")
    with pytest.raises(ValueError, match="finite"):
        dataclasses.replace(out, min_depth=math.nan)
    with pytest.raises(ValueError, match="finite"):
        dataclasses.replace(out, max_depth=math.inf)
    with pytest.raises(ValueError, match="finite"):
        InputSpec(size=(64, 32), std=(0.2, math.nan, 0.2))
    with pytest.raises(ValueError, match="finite"):
        InputSpec(size=(64, 32), mean=(0.2, math.inf, 0.2))
