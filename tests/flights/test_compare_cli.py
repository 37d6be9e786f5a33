"""The replay / compare / import commands as a user runs them: outputs, exit codes, one-line errors."""

import json

import pytest

from flights.synthetic import write_synthetic_record
from perception.registry import get_card


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    return write_synthetic_record(tmp_path_factory.mktemp("cli") / "f.mcap", n_frames=6,
                                  models={"a": lambda d, r: d * 2.0})  # fmt: skip


def test_compare_writes_report_and_metrics(cli, record, tmp_path):
    r = cli("compare", str(record), "--out", str(tmp_path / "rep"), "--every", "2")
    assert r.returncode == 0, r.stderr
    assert "report.html" in r.stdout
    data = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert data["reference"] == "truth" and data["models"]["a"]["frames_scored"] == 3
    assert (tmp_path / "rep" / "report.html").stat().st_size > 10_000
    # the summary table on the terminal: the model's row with its Abs Rel as metrics.json has it
    row = next(line for line in r.stdout.splitlines() if line.strip("│ ").startswith("a "))
    assert f"{data['models']['a']['overall']['abs_rel']:.3f}" in row and "Abs Rel" in r.stdout


def test_replay_then_compare(cli, record, tmp_path):
    out = tmp_path / "new.mcap"
    r = cli("replay", str(record), "--models", "rtsmono-xs,rtsmono-s", "--out", str(out), "--batch", "3")
    assert r.returncode == 0, r.stderr
    r = cli("compare", str(out), "--out", str(tmp_path / "rep"), "--bench", "0.2")
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert set(data["models"]) == {"a", "rtsmono-xs", "rtsmono-s"}
    # the bench timed the two built-ins here and left out the record's own synthetic "a", saying why
    assert data["models"]["rtsmono-xs"]["bench"]["fps"] > 0 and data["models"]["rtsmono-s"]["bench"]["fps"] > 0
    assert data["models"]["a"]["bench"]["fps"] is None and "'a'" in data["models"]["a"]["bench"]["skipped"]
    assert "FPS (bench)" in r.stdout
    for name in ("rtsmono-xs", "rtsmono-s"):  # the shipped default, and a built-in with no weights
        assert data["models"][name]["untrained"] is (get_card(name).weights.status == "untrained")
    assert data["models"]["rtsmono-s"]["untrained"] is True
    assert "untrained" in (tmp_path / "rep" / "report.html").read_text()


@pytest.mark.parametrize(
    "content, message",
    [
        (b"not an mcap at all", "not an MCAP flight record"),
        (b"\x89MCAP0\r\n\x01\x02\x03garbage-garbage-garbage", "bad.mcap"),
    ],
)
def test_corrupt_records_end_in_one_clear_message(cli, tmp_path, content, message):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    for args in (
        ("compare", str(bad)),
        ("replay", str(bad), "--models", "rtsmono-xs", "--out", str(tmp_path / "o.mcap")),
    ):
        r = cli(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert message in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


def test_truncated_record_is_compared_up_to_where_it_breaks(cli, record, tmp_path):
    data = record.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    r = cli("compare", str(cut), "--out", str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    assert "unfinished" in (tmp_path / "rep" / "report.html").read_text()


def test_unknown_model_and_bad_reference(cli, record, tmp_path):
    r = cli("replay", str(record), "--models", "rtsmono-xs,nosuch", "--out", str(tmp_path / "o.mcap"))
    assert r.returncode == 2 and "unknown model 'nosuch'" in r.stderr
    assert not (tmp_path / "o.mcap").exists()
    r = cli("compare", str(record), "--reference", "zzz", "--out", str(tmp_path / "rep"))
    assert r.returncode == 2 and "--reference 'zzz'" in r.stderr


def test_import_kitti_cli(cli, tmp_path):
    from tests.flights.test_import import write_kitti

    drive = write_kitti(tmp_path / "kitti")
    r = cli("import", str(drive), "--out", str(tmp_path / "k.mcap"))
    assert r.returncode == 0, r.stderr
    assert "imported 4 frames" in r.stdout
    r = cli("import", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.mcap"))
    assert r.returncode == 2 and "no such file or folder" in r.stderr


def test_compare_bench_seconds_zero_skips_it_and_a_bad_value_is_one_message(cli, record, tmp_path):
    r = cli("compare", str(record), "--bench", "0", "--out", str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "rep" / "metrics.json").read_text())["bench"] is None
    assert "FPS (bench)" not in r.stdout
    r = cli("compare", str(record), "--bench", "-1", "--out", str(tmp_path / "rep2"))
    assert r.returncode == 2 and "--bench -1" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "rep2").exists()
