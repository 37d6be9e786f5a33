"""uavdepth demo: never touches files it did not write, refuses to replace its own without --force, stops on Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from flights.record import RecordReader
from tests.helpers import wait_for


def _previous_demo(out):
    """A folder holding a previous demo's outputs and a user's own files beside them."""
    (out / "report").mkdir(parents=True)
    for name in ("record.mcap", "replayed.mcap", "report/report.html", "report/metrics.json"):
        (out / name).write_text("from a previous demo")
    (out / "notes.txt").write_text("mine")
    (out / "report" / "figure-for-my-paper.png").write_bytes(b"mine")


def test_demo_refuses_to_replace_a_previous_demo_without_force(cli, tmp_path):
    out = tmp_path / "demo"
    _previous_demo(out)
    r = cli("demo", "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "previous demo's files (record.mcap, replayed.mcap, report/report.html, report/metrics.json)" in r.stderr
    assert "--force" in r.stderr
    assert (out / "record.mcap").read_text() == "from a previous demo"  # nothing was touched


@pytest.mark.slow
def test_demo_force_replaces_only_its_own_files_and_ctrl_c_stops_it_before_the_replay(tmp_path):
    out = tmp_path / "demo"
    _previous_demo(out)
    proc = subprocess.Popen([sys.executable, "-m", "flights", "demo", "--out", str(out), "--force", "--speed", "4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    record = out / "record.mcap"

    def flying():
        assert proc.poll() is None, proc.communicate()
        try:
            return RecordReader(record).frame_count >= 5
        except Exception:
            return False  # still the old file, or a new one with nothing readable yet

    try:
        wait_for(flying, 120, "the demo's flight to record frames", poll_s=0.5)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=90)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "demo stopped" in stdout and "[2/3]" not in stdout and "Traceback" not in stderr
    assert RecordReader(record).complete  # the new flight's record, closed
    assert not (out / "replayed.mcap").exists() and not (out / "report" / "report.html").exists()
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "report" / "figure-for-my-paper.png").read_bytes() == b"mine"
