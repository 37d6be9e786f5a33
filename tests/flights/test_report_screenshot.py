"""docs/report_screenshot.py: the comparison report as headless Chromium draws it (docs/report.png is made so)."""

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from flights.compare import run_compare
from flights.synthetic import write_synthetic_record

SCRIPT = Path(__file__).resolve().parents[2] / "docs" / "report_screenshot.py"
sys.path.insert(0, str(SCRIPT.parent))
from report_screenshot import find_chromium  # noqa: E402


def _run(*args, env=None):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True, env=env)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("shot")
    rec = write_synthetic_record(d / "r.mcap", n_frames=6, models={"a": lambda t, r: t * 2.0})
    return run_compare(rec, out_dir=d / "rep", progress=False)[1]


@pytest.mark.skipif(find_chromium() is None, reason="no Chromium here (apt-get install chromium)")
def test_the_report_screenshots_whole_in_headless_chromium(report, tmp_path):
    out = tmp_path / "report.png"
    r = _run(report, "--out", out, "--width", "1000")
    assert r.returncode == 0, r.stderr
    img = cv2.imread(str(out))
    assert img.shape[1] == 1000 and 1500 < img.shape[0] < 12000  # the whole page, its blank rest cut off
    # drawn, not blank: dark text at the top (the title) and the contact sheet's colours near the bottom
    assert (img[:80] < 100).any()
    assert np.ptp(img[-400:].reshape(-1, 3), axis=0).max() > 100
    assert f"{out}: 1000 x {img.shape[0]} px" in r.stdout


def test_no_chromium_or_no_report_is_one_line(report, tmp_path):
    r = _run(report, "--out", tmp_path / "x.png", env={**os.environ, "CHROMIUM": str(tmp_path / "nosuch")})
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.png").exists()
    r = _run(tmp_path / "missing.html")
    assert r.returncode == 2 and "missing.html: no such report" in r.stderr
