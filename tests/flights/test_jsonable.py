"""flights.common.jsonable: every non-finite number becomes null, numpy values become plain JSON."""

from __future__ import annotations

import json
import math

import numpy as np

from flights.common import jsonable


def test_non_finite_numbers_become_none_wherever_they_are():
    value = {
        "nan": float("nan"),
        "inf": -math.inf,
        "np_nan": np.float64("nan"),
        "np32": np.float32(np.inf),
        "list": [1.0, float("nan")],
        "tuple": (np.nan, 2),
        "array": np.array([[1.5, np.nan], [np.inf, 0.0]]),
        "nested": {"x": [{"y": float("inf")}]},
    }
    assert jsonable(value) == {
        "nan": None,
        "inf": None,
        "np_nan": None,
        "np32": None,
        "list": [1.0, None],
        "tuple": [None, 2],
        "array": [[1.5, None], [None, 0.0]],
        "nested": {"x": [{"y": None}]},
    }
    json.dumps(jsonable(value), allow_nan=False)  # strict JSON: no NaN token left


def test_plain_values_and_numpy_scalars():
    out = jsonable({1: np.int64(3), "b": np.bool_(True), "s": "text", "n": None, "f": np.float32(0.5)})
    assert out == {"1": 3, "b": True, "s": "text", "n": None, "f": 0.5}
    assert type(out["1"]) is int and type(out["b"]) is bool and type(out["f"]) is float
