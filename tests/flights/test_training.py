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
    info = json.loads((run / "run.json").read_text())
    assert info["args"]["size"] == [96, 32]
    # each session records where it ran and in which precision, for the model card (flights.model_release)
    from flights.common.machine import cpu_model
    from perception.train import cpu_has_bf16

    expect = {"cpu": cpu_model(), "gpu": None, "precision": "bf16" if cpu_has_bf16() else "fp32"}
    for hw in (info["hardware"], info["sessions"][-1]["hardware"]):
        assert {k: hw[k] for k in expect} == expect and hw["cores"] >= 1
    assert info["sessions"][-1]["resumed_at_step"] == 3


def test_the_card_says_where_each_range_of_steps_trained():
    from flights.model_release import hardware_text, precision_text

    xeon = {"cpu": "Intel(R) Xeon(R) Processor", "cores": 2, "gpu": None, "precision": "bf16"}
    epyc = {"cpu": "AMD EPYC", "cores": 2, "gpu": None, "precision": "fp32"}
    one = {"hardware": epyc, "sessions": [{"resumed_at_step": 500, "hardware": epyc}]}
    assert hardware_text(one, 1000) == "2 cores of AMD EPYC, no GPU, fp32" and precision_text(one, 1000) == "fp32"
    # sessions on the same machine merge; a session killed before its first step (two starts at 1,500) is left out
    info = {"hardware": xeon, "sessions": [{"resumed_at_step": 700, "hardware": xeon},
                                           {"resumed_at_step": 1500, "hardware": epyc},
                                           {"resumed_at_step": 1500, "hardware": {**epyc, "precision": "bf16"}}]}  # fmt: skip
    assert hardware_text(info, 3000) == (
        "steps 1-1500: 2 cores of Intel(R) Xeon(R) Processor, no GPU, bf16 autocast; "
        "steps 1501-3000: 2 cores of AMD EPYC, no GPU, bf16 autocast"
    )
    assert precision_text(info, 3000) == "bf16 autocast"
    # records that differ only in how they were made (one backfilled by hand) read, and merge, as the same machine
    backfilled = {**epyc, "source": "backfilled from docs/training.md"}
    mixed = {"hardware": backfilled, "sessions": [{"resumed_at_step": 400, "hardware": epyc}]}
    assert hardware_text(mixed, 800) == "2 cores of AMD EPYC, no GPU, fp32" and precision_text(mixed, 800) == "fp32"
    # a run from before run.json kept the hardware says so instead of naming the machine that released it
    old = {"sessions": [{"resumed_at_step": 100}, {"resumed_at_step": 200, "hardware": epyc}]}
    assert hardware_text(old, 300) == "steps 1-200: not recorded; steps 201-300: 2 cores of AMD EPYC, no GPU, fp32"
    assert precision_text(old, 300) == "not recorded (steps 1-200), fp32 (steps 201-300)"
    # the recipe's triplet spacing, where a resumed session changed --min-baseline
    from flights.model_release import baseline_text

    spaced = {"args": {"min_baseline": 1.0}, "sessions": [{"resumed_at_step": 600, "args": {"min_baseline": 4.0}},
                                                          {"resumed_at_step": 900, "args": {"min_baseline": 4.0}},
                                                          {"resumed_at_step": 1200, "args": {"min_baseline": 2.5}}]}  # fmt: skip
    assert baseline_text(spaced, 2000) == (
        "triplets at least 1 m apart (steps 1-600), 4 m apart (steps 601-1200), 2.5 m apart (steps 1201-2000)"
    )
    assert baseline_text({"args": {"min_baseline": 4.0}}, 10) == "triplets at least 4 m apart"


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
