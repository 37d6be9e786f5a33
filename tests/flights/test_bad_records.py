"""Records with a bad part: one torn JPEG is skipped and counted, a camera channel of the wrong kind is one line."""

from __future__ import annotations

import json

import foxglove

from flights.record import RecordReader
from flights.synthetic import write_synthetic_record
from tests.helpers import tear_image


def test_a_torn_jpeg_is_skipped_and_counted_by_replay_and_compare(cli, tmp_path):
    src = write_synthetic_record(tmp_path / "s.mcap", n_frames=10, models={"half": lambda d, r: d * 0.5})
    torn = tear_image(src, tmp_path / "torn.mcap", index=2)
    out = tmp_path / "new.mcap"
    r = cli("replay", str(torn), "--models", "rtsmono-xs", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "1 of 10 frames" in r.stderr and "could not be decoded" in r.stderr and "Traceback" not in r.stderr
    new = RecordReader(out)
    assert new.topics["/camera/image"] == 10 and new.topics["/depth/rtsmono-xs"] == 9  # the other nine all scored
    assert json.loads(new.metadata["replay_summary"]["frames_unreadable"]) == 1
    r = cli("compare", str(out), "--out", str(tmp_path / "report"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "report" / "report.html").exists()


def test_a_camera_channel_that_is_not_an_image_is_one_line(cli, tmp_path):
    path = tmp_path / "json.mcap"
    writer = foxglove.open_mcap(str(path))
    channel = foxglove.Channel("/camera/image", message_encoding="json")
    for i in range(3):
        channel.log({"frame": i}, log_time=i * 100_000_000)
    writer.close()
    for argv in (["replay", str(path), "--models", "rtsmono-xs", "--out", str(tmp_path / "n.mcap")],
                 ["eval", "--data", str(path), "--model", "rtsmono-xs"]):  # fmt: skip
        r = cli(*argv)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "/camera/image has schema" in r.stderr and "not foxglove.CompressedImage" in r.stderr
