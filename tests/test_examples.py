"""The scripts in examples/ run as a user runs them (a subprocess from the repository root) against the sim.

Each in its ``--quick`` form: a small camera, a short route and the sim at 5x.  What each must produce is what
its docstring promises: a complete record with depth along the flown path, and a table of scores whose
replayed models came from a new file while the original record stayed as it was.
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flights.record import RecordReader, depth_topic
from mission import load_route

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def run_example(name: str, *args: str, timeout_s: float = 400) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name), *args],
        cwd=ROOT, capture_output=True, text=True, timeout=timeout_s,
    )  # fmt: skip
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def poses_ned(record: Path) -> np.ndarray:
    return np.array([f.pose[0] for f in RecordReader(record).frames() if f.pose is not None], float)


def test_survey_in_sim_plans_flies_and_records_the_area(tmp_path):
    out = tmp_path / "survey"
    run_example("survey_in_sim.py", "--quick", "--out", str(out))

    route = load_route(out / "survey.plan")  # the plan it saved reads back as a route QGroundControl opens
    assert len(route.items) >= 4
    rec = RecordReader(out / "record.mcap")
    assert rec.complete and rec.models == ["rtsmono-xs"]
    assert rec.topics[depth_topic("rtsmono-xs")] > 10
    p = poses_ned(out / "record.mcap")
    # --quick surveys 30 x 30 m centred 5 m N, 10 m E of home at 30 m: the lines must cover it
    assert p[:, 0].min() < 5 - 12 and p[:, 0].max() > 5 + 12
    assert p[:, 1].min() < 10 - 8 and p[:, 1].max() > 10 + 8
    assert -p[:, 2].max() < 2.0 and 27.0 < -p[:, 2].min() < 33.0  # from the ground to the survey altitude


def test_custom_behaviour_orbits_with_depth_and_replay_and_compare_scores_its_record(tmp_path):
    flights = tmp_path / "flights"
    run_example("custom_behaviour.py", "--quick", "--out", str(flights / "orbit"))
    record = flights / "orbit" / "record.mcap"
    rec = RecordReader(record)
    assert rec.complete and rec.frame_count >= 10
    assert rec.topics[depth_topic("rtsmono-xs")] == rec.frame_count  # recorded only while orbiting, all with depth
    p = poses_ned(record)
    radius = np.hypot(p[:, 0] - 5.0, p[:, 1] - 10.0)  # --centre 5,10 --radius 15 at 20 m
    assert np.median(np.abs(radius - 15.0)) < 1.5, radius.round(1)
    assert np.all(np.abs(-p[:, 2] - 20.0) < 2.0)
    swept = np.unwrap(np.arctan2(p[:, 1] - 10.0, p[:, 0] - 5.0))
    assert abs(swept[-1] - swept[0]) > math.pi / 2  # --quick flies half a lap; at least a quarter is recorded

    before = hashlib.sha256(record.read_bytes()).hexdigest()
    out = tmp_path / "compare"
    proc = run_example("replay_and_compare.py", str(flights), "--models", "litemono", "--out", str(out), "--quick")
    assert hashlib.sha256(record.read_bytes()).hexdigest() == before  # the original is only read
    rows = json.loads((out / "summary.json").read_text())
    by_model = {r["model"]: r for r in rows}
    assert set(by_model) == {"rtsmono-xs", "litemono"}
    assert by_model["rtsmono-xs"]["measured_in"] == "flight" and by_model["litemono"]["measured_in"] == "replay"
    for r in rows:
        assert r["reference"] == "truth" and r["frames_scored"] > 0
        assert 0 < r["abs_rel"] < 5 and 0 <= r["a1"] <= 1
        assert Path(r["report"]).is_file()
    replayed = RecordReader(out / "orbit-record" / "replayed.mcap")
    assert set(replayed.models) == {"rtsmono-xs", "litemono"} and replayed.frame_count == rec.frame_count
    if by_model["litemono"]["untrained"]:  # untrained weights are marked in the table
        assert "litemono †" in proc.stdout


def test_replay_and_compare_refuses_a_folder_without_records(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "replay_and_compare.py"), str(tmp_path), "--out", str(tmp_path / "o")],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: no .mcap records in {tmp_path}"
    assert not (tmp_path / "o" / "summary.json").exists()
