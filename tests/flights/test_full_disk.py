"""A disk that fills up mid-flight or mid-replay: the command ends within seconds with one message, never hangs.

The full disk is real: a small tmpfs mounted for the test (root only; skipped with the reason elsewhere).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from flights.record import RecordReader
from flights.synthetic import write_synthetic_record
from tests.flights.test_fly import SHORT_SPEC, _children, _gone
from tests.helpers import wait_for


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of a given size at tmp_path/disk-N, unmounted afterwards."""
    mounted = []

    def mount(size_kb: int):
        where = tmp_path / f"disk-{len(mounted)}"
        where.mkdir()
        if os.geteuid() != 0:
            pytest.skip("mounting a small tmpfs (a real full disk) needs root")
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(where)],
                           capture_output=True, text=True)  # fmt: skip
        if r.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
        mounted.append(where)
        return where

    yield mount
    for where in mounted:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


@pytest.mark.slow
def test_a_disk_that_fills_mid_flight_ends_the_flight_with_one_message(small_disk, tmp_path):
    disk = small_disk(1024)
    spec = tmp_path / "s.yaml"
    spec.write_text(SHORT_SPEC.format(connect="udpin://127.0.0.1:14540", timeout=30, sim="{speed: 2, seed: 5}",
                                      camera="sim").replace("width: 160", "width: 480").replace("height: 96", "height: 270"))  # fmt: skip
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "flights", "fly", str(spec), "--sim", "--out", str(disk / "f"),
                             "--models", "none", "--timeout", "240"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    try:
        wait_for(lambda: proc.poll() is not None or _children(proc.pid), 30, "the sim child to start", poll_s=0.1)
        sims = _children(proc.pid)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    took = time.monotonic() - t0
    assert proc.returncode == 2, (out, err)
    assert "Traceback" not in err and "PanicException" not in err
    assert "MB free on the disk" in err  # warned before the flight
    errors = [line for line in err.splitlines() if line.startswith("uavdepth fly: error:")]
    assert len(errors) == 1 and "writing the record failed (no space left on the disk" in errors[0]
    assert took < 90, f"took {took:.0f} s"  # a 1 MB disk fills in seconds; the flight must end then, not at --timeout
    assert all(_gone(p) for p in sims)
    # what reached the disk before it filled is still a record (our reader, or `uavdepth repair`, reads it)
    assert RecordReader(disk / "f" / "record.mcap").metadata["uavdepth"]["kind"] == "fly"


def test_a_disk_that_fills_mid_replay_ends_it_within_seconds(cli, small_disk, tmp_path):
    src = write_synthetic_record(tmp_path / "src.mcap", n_frames=60, size=(320, 192))
    disk = small_disk(256)
    t0 = time.monotonic()
    r = cli("replay", str(src), "--models", "rtsmono-xs", "--out", str(disk / "new.mcap"), timeout=120)
    took = time.monotonic() - t0
    assert r.returncode == 2, r.stderr
    errors = [line for line in r.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and "writing the record failed" in errors[0] and "no space left" in errors[0]
    assert "Traceback" not in r.stderr
    assert took < 60, f"took {took:.0f} s"
    assert src.exists() and RecordReader(src).frame_count == 60  # the source is untouched


def test_the_mcap_sinks_per_message_failure_warnings_stay_quiet_and_others_show(tmp_path, caplog):
    # On a full disk foxglove warns once per message it could not write, before the writer's own flush reports the
    # failure; whether any such message falls before that flush is a race, so the filter is tested directly here.
    import logging

    from flights.record import RecordWriter
    from flights.record.failures import FOXGLOVE_SINK_LOGGER

    with RecordWriter(tmp_path / "r.mcap"):
        pass
    sink = logging.getLogger(FOXGLOVE_SINK_LOGGER)
    with caplog.at_level(logging.WARNING):
        sink.warning('error logging message: McapError(Io(Os { code: 28, message: "No space left on device" }))')
        sink.warning("error logging message: a live-view client went away")
    assert [r.getMessage() for r in caplog.records] == ["error logging message: a live-view client went away"]
