"""flights.storage against a real S3-compatible server (moto, loopback): records staged up to S3 and back."""

from __future__ import annotations

import hashlib
import os

import fsspec
import pytest

from flights import storage
from flights.common.errors import UserError
from flights.record import RecordReader
from flights.synthetic import write_synthetic_record


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """A short real record: 6 frames with truth depth and one model's depth."""
    return write_synthetic_record(
        tmp_path_factory.mktemp("rec") / "flight.mcap", n_frames=6, models={"half": lambda d, r: d * 0.5}
    )


def _sha(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def test_is_remote_and_join():
    assert storage.is_remote("s3://b/k.mcap") and storage.is_remote("gs://b/k")
    assert not storage.is_remote("/tmp/x.mcap") and not storage.is_remote("file:///tmp/x.mcap")
    assert not storage.is_remote("rel/x.mcap")
    assert storage.join("s3://b/runs/", "a", "r.mcap") == "s3://b/runs/a/r.mcap"
    assert storage.join("s3://b", "r.mcap") == "s3://b/r.mcap"
    assert storage.join("/data/runs", "a", "r.mcap") == os.path.join("/data/runs", "a", "r.mcap")


def test_a_record_goes_up_to_s3_and_back_byte_identical_and_reads(s3_server, record, tmp_path):
    url = s3_server.url("flights/2026/flight.mcap")
    before = storage.fingerprint(record)
    storage.upload(record, url)
    assert storage.exists(url) and storage.size(url) == record.stat().st_size
    assert storage.fingerprint(url)[0] == before[0]
    assert storage.fingerprint(record) == before  # the original is untouched
    with storage.local_copy(url) as local:
        assert local.is_file() and local.name == "flight.mcap"
        assert _sha(local) == _sha(record)
        reader = RecordReader(local)
        assert reader.frame_count == 6 and reader.models == ["half"]
        assert len(list(reader.frames())) == 6
        storage.upload(local, tmp_path / "out" / "back.mcap")  # and down to a local folder
    assert _sha(tmp_path / "out" / "back.mcap") == _sha(record)
    stamp = storage.fingerprint(url)
    storage.upload(tmp_path / "out" / "back.mcap", url)  # the same bytes again: the same ETag
    assert storage.fingerprint(url) == stamp
    (tmp_path / "other.mcap").write_bytes(record.read_bytes()[:-1] + b"x")
    storage.upload(tmp_path / "other.mcap", url)  # a changed object: another fingerprint
    assert storage.fingerprint(url) != stamp


def test_local_copy_removes_its_temporary_folder(s3_server, record):
    url = s3_server.url("r.mcap")
    storage.upload(record, url)
    with storage.local_copy(url) as local:
        folder = local.parent
        assert folder.is_dir() and folder != record.parent
    assert not folder.exists()
    with pytest.raises(RuntimeError), storage.local_copy(url) as local:  # also when the reader fails
        folder = local.parent
        raise RuntimeError("reader failed")
    assert not folder.exists()
    with storage.local_copy(record) as local:  # a local record is read where it is
        assert local == record
    assert record.exists()


def test_list_records_walks_an_s3_prefix_and_leaves_out_unfinished_files(s3_server, record):
    fs = fsspec.filesystem("s3", endpoint_url=s3_server.endpoint, skip_instance_cache=True)
    data = record.read_bytes()
    for key in ["runs/a.mcap", "runs/day1/b.mcap", "runs/day1/deep/c.mcap", "runs/day2/d.mcap.partial",
                "runs/day2/.e.mcap", "runs/notes.txt", "other/z.mcap"]:  # fmt: skip
        fs.pipe(f"{s3_server.bucket}/{key}", data)
    want = [s3_server.url(k) for k in ["runs/a.mcap", "runs/day1/b.mcap", "runs/day1/deep/c.mcap"]]
    assert storage.list_records(s3_server.url("runs")) == want
    assert storage.list_records(s3_server.url("runs/")) == want
    assert storage.list_records(s3_server.url("other/z.mcap"), s3_server.url("runs/day1")) == sorted(
        [s3_server.url("other/z.mcap"), *want[1:]]
    )
    assert len(storage.list_records(s3_server.url(""))) == 4  # the whole bucket


def test_list_records_on_a_local_folder(tmp_path, record):
    (tmp_path / "x" / "y").mkdir(parents=True)
    for name in ["x/a.mcap", "x/y/b.mcap", "x/y/b.mcap.partial", "x/y/b.mcap.partial.old", "x/.tmp.mcap"]:
        (tmp_path / name).write_bytes(b"m")
    assert storage.list_records(tmp_path / "x") == [str(tmp_path / "x/a.mcap"), str(tmp_path / "x/y/b.mcap")]
    assert storage.list_records(f"file://{tmp_path}/x/a.mcap") == [str(tmp_path / "x/a.mcap")]
    assert storage.list_records(f"file://{tmp_path}/x/y", tmp_path / "x/a.mcap") == storage.list_records(tmp_path / "x")


def test_a_missing_source_is_a_user_error_naming_it(s3_server, tmp_path):
    for missing in [s3_server.url("nope/"), s3_server.url("nope.mcap"), "s3://uavdepth-no-such-bucket/x.mcap",
                    str(tmp_path / "nope.mcap")]:  # fmt: skip
        with pytest.raises(UserError, match=missing.replace("/", ".")):
            storage.list_records(missing)
        assert not storage.exists(missing)
    url = s3_server.url("gone.mcap")
    with pytest.raises(UserError, match="gone.mcap"), storage.local_copy(url):
        pass
    with pytest.raises(UserError, match="gone.mcap"):
        storage.size(url)
    with pytest.raises(UserError, match="not a record"):
        (tmp_path / "notes.txt").write_text("x")
        storage.list_records(tmp_path / "notes.txt")


def test_local_upload_never_shows_half_a_file_under_the_final_name(tmp_path, record, monkeypatch):
    dest = tmp_path / "out" / "final.mcap"
    seen = []
    real_replace = os.replace

    def replace(src, dst):  # what is on disk at the moment of the rename
        seen.append((str(src), str(dst), os.path.exists(dst), _sha(src)))
        return real_replace(src, dst)

    monkeypatch.setattr(storage.os, "replace", replace)
    storage.upload(record, dest)
    assert seen == [(str(dest) + ".partial", str(dest), False, _sha(record))]
    assert _sha(dest) == _sha(record) and not (tmp_path / "out" / "final.mcap.partial").exists()
    assert storage.fingerprint(dest)[0] == record.stat().st_size


def test_a_failed_local_upload_leaves_neither_file(tmp_path, record, monkeypatch):
    dest = tmp_path / "final.mcap"

    def broken_copy(src, dst):
        open(dst, "wb").write(b"half")
        raise OSError("disk full")

    monkeypatch.setattr(storage.shutil, "copyfile", broken_copy)
    with pytest.raises(OSError, match="disk full"):
        storage.upload(record, dest)
    assert list(tmp_path.iterdir()) == []


def test_storage_options_come_from_the_environment(s3_server, monkeypatch, record):
    monkeypatch.setenv("UAVDEPTH_STORAGE_OPTIONS", '{"s3": {"config_kwargs": {"retries": {"max_attempts": 2}}}}')
    storage.upload(record, s3_server.url("opt.mcap"))
    assert storage.list_records(s3_server.url("opt.mcap")) == [s3_server.url("opt.mcap")]
    monkeypatch.setenv("UAVDEPTH_STORAGE_OPTIONS", "{not json")
    with pytest.raises(UserError, match="UAVDEPTH_STORAGE_OPTIONS"):
        storage.exists(s3_server.url("opt.mcap"))
