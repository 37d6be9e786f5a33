"""The shipped trained models: their cards' held-out numbers reproduce with `uavdepth eval` on the held-out world."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from perception.registry import get_card

WEIGHTS = Path(__file__).resolve().parents[2] / "perception" / "weights"
SHIPPED = [n for n in ("rtsmono-xs", "litemono") if get_card(n).weights.status == "trained"]


@pytest.fixture(scope="module")
def heldout_record(tmp_path_factory):
    """World 7 rendered at the shipped held-out camera poses (flights.heldout), as a record with truth."""
    from flights.heldout import render_record

    return render_record(tmp_path_factory.mktemp("heldout") / "heldout.mcap")


def test_every_trained_card_has_its_held_out_report_and_beats_the_constant_baseline():
    assert SHIPPED, "no built-in ships trained weights"
    for name in SHIPPED:
        card = get_card(name)
        report = json.loads((WEIGHTS / f"{name}.heldout.json").read_text())
        pooled = report["pooled"]["metrics"]
        assert card.heldout_metrics.abs_rel == pytest.approx(pooled["abs_rel"], abs=1e-4)
        assert card.heldout_metrics.a1 == pytest.approx(pooled["a1"], abs=1e-4)
        assert card.heldout_metrics.frames == report["pooled"]["frames"]
        # a trained model must beat "no information" (one median-scaled depth everywhere) on the held-out world
        constant = report["pooled"]["constant_baseline"]
        assert pooled["abs_rel"] < constant["abs_rel"] and pooled["a1"] > constant["a1"]


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_eval_on_the_held_out_world_reproduces_the_card(name, heldout_record):
    from flights.evaluate import evaluate

    card = get_card(name)
    got = evaluate(name, str(heldout_record), backend="onnxruntime", progress=False)
    assert got["weights"] == "trained" and got["frames"] == card.heldout_metrics.frames
    for key in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
        assert got["metrics"][key] == pytest.approx(getattr(card.heldout_metrics, key), abs=0.002), key
