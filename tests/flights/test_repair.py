"""uavdepth repair: a cut record (SIGKILL, power loss) gets its index back; replay and compare say it was cut."""

from __future__ import annotations

import hashlib
import json

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader

from flights.record import RecordReader, RecordWriter
from flights.synthetic import write_synthetic_record


def _chunked(src, dst, every=5):
    """``src`` rewritten the way a flight writes: a chunk closed every few frames (the writer's periodic flush)."""
    reader = RecordReader(src)
    with RecordWriter(dst, block_when_full=True) as w:
        for name, values in reader.metadata.items():
            w.write_metadata(name, values)
        n = 0
        for raw in reader.sorted_raw_messages():
            w.log_raw(raw)
            if raw.topic == "/camera/image":
                n += 1
                if n % every == 0:
                    w.flush()
    return dst


@pytest.fixture
def cut_record(tmp_path):
    """A 40-frame flight cut half-way through its bytes, as SIGKILL leaves it: no summary, index or footer."""
    full = _chunked(
        write_synthetic_record(tmp_path / "raw.mcap", n_frames=40, models={"half": lambda d, r: d * 0.5}),
        tmp_path / "full.mcap",
    )
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    return cut


def _stock_frames(path):
    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages(topics=["/camera/image"]))


def test_the_stock_reader_fails_on_a_cut_record_and_reads_the_repaired_copy(cli, cut_record):
    with pytest.raises(McapError):  # what a user's own tools see today
        _stock_frames(cut_record)
    readable = RecordReader(cut_record).frame_count
    assert 5 <= readable < 40
    before = hashlib.sha256(cut_record.read_bytes()).hexdigest()
    r = cli("repair", str(cut_record))
    assert r.returncode == 0, r.stderr
    out = cut_record.with_name("cut.repaired.mcap")
    assert "record was cut at" in r.stdout and f"{readable} frames" in r.stdout and str(out) in r.stdout
    assert hashlib.sha256(cut_record.read_bytes()).hexdigest() == before  # the original is kept as it was
    assert _stock_frames(out) == readable
    repaired = RecordReader(out)
    assert repaired.complete and repaired.metadata == RecordReader(cut_record).metadata
    # a second repair does not overwrite the first without --force
    r = cli("repair", str(cut_record))
    assert r.returncode == 2 and "already exists" in r.stderr and "Traceback" not in r.stderr
    assert cli("repair", str(cut_record), "--force").returncode == 0


def test_a_complete_record_needs_no_repair(cli, tmp_path):
    rec = write_synthetic_record(tmp_path / "ok.mcap", n_frames=5)
    r = cli("repair", str(rec))
    assert r.returncode == 0 and "nothing to repair" in r.stdout
    assert not (tmp_path / "ok.repaired.mcap").exists()


def test_replay_and_compare_say_the_record_was_cut(cli, cut_record, tmp_path):
    readable = RecordReader(cut_record).frame_count
    r = cli("compare", str(cut_record), "--out", str(tmp_path / "report"))
    assert r.returncode == 0, r.stderr
    assert "record was cut at" in r.stderr and f"{readable} frames readable" in r.stderr
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert metrics["record_complete"] is False and "cut at" in metrics["record_cut"]
    r = cli("replay", str(cut_record), "--models", "rtsmono-xs", "--out", str(tmp_path / "new.mcap"))
    assert r.returncode == 0, r.stderr
    assert f"{readable} frames readable" in r.stderr
    assert RecordReader(tmp_path / "new.mcap").topics["/depth/rtsmono-xs"] == readable
