"""uavdepth train on real sim records: the CLI's contract, resuming, and a short run that learns depth."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml

pytest.importorskip("torch")

from flights.training_data import flight_spec  # noqa: E402

SHORT_FLIGHT = {  # a quarter orbit over the home park of world 1: ~150 frames at 5 Hz
    "name": "test-orbit",
    "pitch_deg": -25.0,
    "wind": "1@270",
    "seed": 3,
    "route": [{"type": "orbit", "north": 0.0, "east": 0.0, "alt": 30.0, "radius": 60.0, "laps": 0.3, "speed": 8.0}],
}


@pytest.fixture(scope="module")
def sim_record(tmp_path_factory):
    """A real lockstep sim flight of world 1 with frames, poses and truth depth (no depth model)."""
    from tests.conftest import run_cli

    out = tmp_path_factory.mktemp("flight")
    spec = out / "spec.yaml"
    doc = flight_spec(1, SHORT_FLIGHT, out)
    doc["camera"].update(width=240, height=136)
    spec.write_text(yaml.safe_dump(doc))
    r = run_cli("fly", str(spec), "--sim", "--models", "none", "--lockstep", "--out", str(out), timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return out / "record.mcap"


def test_train_needs_model_and_data_and_says_so(cli, tmp_path):
    r = cli("train", "--model", "rtsmono-xs")
    assert r.returncode == 2 and "needs --model and --data" in r.stderr and "Traceback" not in r.stderr
    r = cli("train", "--model", "rtsmono-xs", "--data", str(tmp_path / "nothing.mcap"))
    assert r.returncode == 2 and "no such file or folder" in r.stderr
    r = cli("train", "--resume", str(tmp_path))
    assert r.returncode == 2 and "no run.json" in r.stderr
    r = cli("train", "--model", "rtsmono-xs", "--data", str(tmp_path), "--depth-range", "10,1")
    assert r.returncode == 2 and "--depth-range" in r.stderr


def test_train_from_a_record_writes_logs_and_resumes(cli, sim_record, tmp_path):
    run = tmp_path / "run"
    common = ["--cache", str(tmp_path / "cache"), "--threads", "1"]
    r = cli("train", "--model", "litemono-tiny", "--data", str(sim_record), "--val", str(sim_record), "--size",
            "96x32", "--steps", "3", "--batch", "2", "--poses", "record", "--val-every", "3", "--out", str(run),
            *common, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert "trained litemono-tiny for 3 steps" in r.stdout and "validation Abs Rel" in r.stdout
    for name in ("checkpoint.pt", "weights.pt", "train.csv", "val.csv", "run.json"):
        assert (run / name).exists(), name
    assert list((run / "tb").glob("events.out.tfevents.*")), "no TensorBoard scalars"
    val = list(csv.DictReader(open(run / "val.csv")))
    assert float(val[-1]["abs_rel"]) > 0 and float(val[-1]["constant_abs_rel"]) > 0
    # resume with more steps: it continues at step 3, on the data and settings it started with
    r = cli("train", "--resume", str(run), "--steps", "5", *common, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    steps = [int(row["step"]) for row in csv.DictReader(open(run / "train.csv"))]
    assert steps == [3, 5]  # each session logs its last step; the resumed one carries on from 3
    assert json.loads((run / "run.json").read_text())["args"]["size"] == [96, 32]


@pytest.mark.slow
def test_a_hundred_cpu_steps_on_a_sim_record_lower_the_validation_abs_rel(cli, sim_record, tmp_path):
    # Through the CLI, in a process of its own, as a user runs it: pytest's process holds every earlier test's
    # native libraries (Mesa's LLVM once made torch's Triton import crash there; see sim.render.create_gl_context).
    # A native crash fails this test with its stack (PYTHONFAULTHANDLER) instead of taking the whole suite down.
    run = tmp_path / "run"
    # 100 steps: Abs Rel 0.797x the constant baseline, measured (0.168 vs 0.211 on 200 frames; ~50 s here)
    r = cli("train", "--model", "rtsmono-xs", "--data", str(sim_record), "--val", str(sim_record), "--size", "128x48",
            "--steps", "100", "--batch", "4", "--lr", "2e-4", "--poses", "record", "--consistency-batch", "2",
            "--val-every", "100", "--threads", "2", "--depth-range", "1,1000", "--cache", str(tmp_path / "cache"),
            "--out", str(run), timeout=600, env={"PYTHONFAULTHANDLER": "1"})  # fmt: skip
    assert r.returncode == 0, r.stderr[-4000:]
    val = list(csv.DictReader(open(run / "val.csv")))[-1]
    abs_rel, constant = float(val["abs_rel"]), float(val["constant_abs_rel"])
    # the untrained network predicts one depth everywhere, i.e. the constant baseline; training must beat it
    assert int(val["step"]) == 100 and int(val["frames"]) >= 30, val
    assert np.isfinite(abs_rel) and abs_rel < 0.9 * constant, val
