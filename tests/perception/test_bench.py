"""The deployment benchmark (perception/bench.py) on real ONNX Runtime and OpenVINO sessions: accuracy against truth
depth where the scenes have it, and which backend it calls best."""

import numpy as np
import pytest

from perception import bench
from perception.metrics import eigen_metrics
from perception.registry import get_card, resolve_onnx
from perception.runtime import Postprocessor, Preprocessor
from perception.runtime_backends import OrtBackend

from .conftest import SMALL

MODEL = "rtsmono-s"  # untrained, exported from its seeded definition: no checkpoint needed


def _scenes() -> bench.Scenes:
    """Two synthetic views with a truth depth that is not the network's (a slanted plane, sky at infinity)."""
    images = [bench.synthetic_scene(w=240, h=135, seed=i) for i in range(2)]
    rows = np.linspace(8.0, 60.0, 135, dtype=np.float32)[::-1, None]
    truth = np.repeat(rows, 240, axis=1)
    truth[:20] = np.inf
    return bench.Scenes(images=images, calibration=images, truth=[truth, truth * 1.5], source="test")


def _fp32_abs_rel(scenes: bench.Scenes) -> float:
    """The figure computed here, apart from the bench: ONNX Runtime fp32's Abs Rel against the truth."""
    card = get_card(MODEL).at_size(*SMALL)
    ort, pre, post = OrtBackend(resolve_onnx(card), 1), Preprocessor(card), Postprocessor(card)
    vals = []
    for img, truth in zip(scenes.images, scenes.truth):
        x, geo = pre(img)
        vals.append(eigen_metrics(post(ort.run(x[None])[0, 0], geo), truth)["abs_rel"])
    return float(np.mean(vals))


@pytest.fixture(scope="module")
def result():
    scenes = _scenes()
    row = bench.bench_model(MODEL, SMALL, threads=1, seconds=0.1, with_torch=False, scenes=scenes)
    return scenes, row


def test_every_backend_is_scored_against_the_truth_and_against_fp32(result):
    scenes, row = result
    assert row["fp32_abs_rel_vs_truth"] == pytest.approx(_fp32_abs_rel(scenes), abs=1e-5)
    ref = row["backends"]["onnxruntime-fp32"]
    assert ref["abs_rel_change_vs_truth"] == 0.0
    assert len(row["backends"]) >= 2  # OpenVINO is installed here: f32 (and bf16 where the CPU has it)
    for r in row["backends"].values():
        assert r["abs_rel_change_vs_truth"] == pytest.approx(r["abs_rel_vs_truth"] - ref["abs_rel_vs_truth"], abs=2e-5)
    # without int8 files there is no int8 row, and the summary says so rather than inventing one
    assert row["int8_fps"] is None and row["int8_abs_rel_change_vs_truth"] is None


@pytest.mark.parametrize("bound", [0.005, 1e-9])
def test_best_is_the_fastest_backend_whose_abs_rel_holds_against_the_truth(bound):
    scenes = _scenes()
    row = bench.bench_model(MODEL, SMALL, threads=1, seconds=0.1, with_torch=False, scenes=scenes,
                            max_change_vs_truth=bound)  # fmt: skip
    rows = row["backends"]
    best = rows[row["best_backend"]]
    assert best["abs_rel_change_vs_truth"] <= bound
    for r in rows.values():
        if r["fps"] > best["fps"]:
            assert r["abs_rel_change_vs_truth"] > bound  # a faster one was passed over only for its accuracy


def test_without_truth_the_output_difference_decides_and_the_table_says_which(result):
    plain = bench.bench_model(MODEL, SMALL, threads=1, seconds=0.1, with_torch=False)
    assert "fp32_abs_rel_vs_truth" not in plain
    assert all("abs_rel_vs_truth" not in r for r in plain["backends"].values())
    assert plain["backends"][plain["best_backend"]]["abs_rel_vs_fp32"] <= 0.02
    from rich.console import Console

    def rendered(res, scenes):
        out = {"models": {MODEL: res}, "size": "192x64", "threads": 1, "env": {"cpu": "test"},
               "scenes": {"truth": scenes}}  # fmt: skip
        console = Console(width=220, record=True)
        console.print(bench.table(out))
        return console.export_text()

    assert "Abs Rel vs truth" in rendered(result[1], True) and "Abs Rel vs truth" not in rendered(plain, False)
