"""Where records live — local paths or fsspec URLs (``s3://bucket/key``) — and staging them through local files.

This module owns every access to a record's *location*: finding records under a folder or prefix, checking they
exist, downloading one to read, uploading a finished one; the rest of uavdepth works on local files (the MCAP writer
needs a seekable local file, :class:`~flights.record.RecordReader` seeks).  Plain paths and ``file://`` URLs are
local; any other scheme goes through fsspec (``s3://`` through s3fs; other protocols once their package is there).

Reading: ``with local_copy(url) as path:`` downloads a remote record into a private temporary folder, removed on
exit.  Writing: write locally, then :func:`upload` — a local destination gets ``DEST.partial`` renamed over ``DEST``,
an S3 object is one atomic put — so no reader sees half a record.  :func:`list_records` skips ``*.partial`` and
temporary (``.``/``~``-prefixed) files.

Credentials and endpoint: the standard AWS variables, read by botocore (``AWS_ACCESS_KEY_ID``,
``AWS_SECRET_ACCESS_KEY``, ``AWS_SESSION_TOKEN``, ``AWS_PROFILE``, ``AWS_DEFAULT_REGION``) and ``AWS_ENDPOINT_URL``
for an S3-compatible server (MinIO, Ceph, moto).  botocore honours the latter itself; we pass it to s3fs as
``endpoint_url`` too, so fsspec's cached filesystems are keyed by it.  ``UAVDEPTH_STORAGE_OPTIONS`` (JSON) adds
fsspec storage options for remote URLs: one object for every protocol (``{"anon": true}``) or one per protocol
(``{"s3": {"requester_pays": true}}``).
"""

from __future__ import annotations

import json
import os
import posixpath
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from flights.common.errors import UserError

if TYPE_CHECKING:
    import fsspec

OPTIONS_ENV = "UAVDEPTH_STORAGE_OPTIONS"
RECORD_SUFFIX = ".mcap"


def _protocol(path: str | os.PathLike) -> str:
    return os.fspath(path).split("://", 1)[0].lower() if "://" in os.fspath(path) else "file"


def is_remote(path: str | os.PathLike) -> bool:
    """True for a URL with a scheme other than ``file://``; plain paths and ``file://`` URLs are local."""
    return _protocol(path) not in ("file", "local")


def _local(path: str | os.PathLike) -> Path:
    return Path(os.fspath(path).split("://", 1)[-1])


def _options(protocol: str) -> dict:
    raw = os.environ.get(OPTIONS_ENV, "").strip()
    try:
        opts = json.loads(raw) if raw else {}
    except json.JSONDecodeError as e:
        raise UserError(f"{OPTIONS_ENV} is not valid JSON ({e}); give an object such as '{{\"anon\": true}}'") from e
    if not isinstance(opts, dict):
        raise UserError(f"{OPTIONS_ENV} must be a JSON object, not {raw!r}")
    if isinstance(opts.get(protocol), dict):
        opts = opts[protocol]
    opts = dict(opts)
    if protocol in ("s3", "s3a") and os.environ.get("AWS_ENDPOINT_URL"):
        opts.setdefault("endpoint_url", os.environ["AWS_ENDPOINT_URL"])
    opts.setdefault("use_listings_cache", False)  # another worker's upload must show at once
    return opts


def _fs(url: str | os.PathLike) -> tuple[fsspec.AbstractFileSystem, str]:
    """The remote filesystem for ``url`` and the path within it."""
    try:
        import fsspec  # the `fleet` extra: a local path needs none of it
    except ImportError:
        raise UserError(f"{os.fspath(url)}: URLs need fsspec and s3fs: pip install -e '.[fleet]'") from None
    return fsspec.core.url_to_fs(os.fspath(url), **_options(_protocol(url)))


@contextmanager
def _named(url: str | os.PathLike, what: str) -> Iterator[None]:
    """fsspec's and the OS's errors as one-line UserErrors naming ``url``."""
    try:
        yield
    except FileNotFoundError as e:
        raise UserError(f"{os.fspath(url)}: no such record, file or folder ({what})") from e
    except PermissionError as e:
        raise UserError(f"{os.fspath(url)}: access denied ({what}); check the credentials (AWS_* variables)") from e


def exists(url: str | os.PathLike) -> bool:
    """Whether a file or folder/prefix is at ``url``."""
    if not is_remote(url):
        return _local(url).exists()
    fs, path = _fs(url)
    return fs.exists(path)


def join(base: str | os.PathLike, *names: str) -> str:
    """``base`` with ``names`` appended: ``/`` for URLs (``s3://b/x`` + ``y`` = ``s3://b/x/y``), the OS's otherwise."""
    if "://" not in os.fspath(base):
        return os.path.join(os.fspath(base), *names)
    return posixpath.join(os.fspath(base).rstrip("/") + "/", *(n.strip("/") for n in names))


def _stat(url: str | os.PathLike) -> tuple[int, str]:
    with _named(url, "looking it up"):
        if not is_remote(url):
            st = _local(url).stat()
            return st.st_size, f"mtime_ns={st.st_mtime_ns}"
        fs, path = _fs(url)
        info = fs.info(path)
    if info.get("type") == "directory":
        raise UserError(f"{os.fspath(url)} is a folder/prefix, not a file")
    return int(info["size"]), f"etag={info.get('ETag') or info.get('LastModified') or info.get('mtime')}"


def size(url: str | os.PathLike) -> int:
    """Bytes in the file at ``url``."""
    return _stat(url)[0]


def fingerprint(url: str | os.PathLike) -> tuple[int, str]:
    """``(size, mtime or ETag)`` of the file at ``url``: equal before and after means the file was not touched."""
    return _stat(url)


def _is_record(name: str) -> bool:
    base = posixpath.basename(name)
    return base.endswith(RECORD_SUFFIX) and not base.startswith((".", "~")) and ".partial" not in base


def list_records(*sources: str | os.PathLike) -> list[str]:
    """The ``.mcap`` records in ``sources``, sorted: each a record, or a folder/prefix searched recursively.

    Unfinished (``*.partial``) and temporary files are left out; a source that does not exist is a UserError.
    """
    found: set[str] = set()
    for source in map(os.fspath, sources):
        if not is_remote(source):
            p = _local(source)
            is_dir, is_file = p.is_dir(), p.is_file()
            files = [str(f) for f in p.rglob("*") if f.is_file()] if is_dir else [str(p)]
        else:
            fs, path = _fs(source)
            with _named(source, "listing records"):
                is_dir = fs.isdir(path)
                is_file = not is_dir and fs.isfile(path)
                files = [fs.unstrip_protocol(f) for f in fs.find(path)] if is_dir else [source]
        if not (is_dir or is_file):
            raise UserError(f"{source}: no such record, folder or prefix")
        if is_file and not source.endswith(RECORD_SUFFIX):
            raise UserError(f"{source} is not a record (an .mcap file) nor a folder of them")
        found.update(f for f in files if _is_record(f) or not is_dir)
    return sorted(found)


@contextmanager
def local_copy(url: str | os.PathLike) -> Iterator[Path]:
    """A local path to read ``url`` from: the path itself when local, else a download removed on exit."""
    if not is_remote(url):
        path = _local(url)
        if not path.is_file():
            raise UserError(f"{os.fspath(url)}: no such record or file")
        yield path
        return
    fs, remote = _fs(url)
    with tempfile.TemporaryDirectory(prefix="uavdepth-stage-") as tmp:
        local = Path(tmp) / (posixpath.basename(remote.rstrip("/")) or "record.mcap")
        with _named(url, "downloading it"):
            fs.get_file(remote, str(local))
        yield local


def upload(local_path: str | os.PathLike, url: str | os.PathLike) -> None:
    """Copy the finished file ``local_path`` to ``url``, never leaving half a file under ``url``'s name."""
    src = Path(local_path)
    if not src.is_file():
        raise UserError(f"{src}: no such file to upload")
    if not is_remote(url):
        dest = _local(url)
        dest.parent.mkdir(parents=True, exist_ok=True)
        partial = dest.with_name(dest.name + ".partial")
        try:
            shutil.copyfile(src, partial)
            os.replace(partial, dest)
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
        return
    fs, remote = _fs(url)
    with _named(url, "uploading it"):
        fs.put_file(str(src), remote)  # one PUT (or multipart upload): the object appears whole or not at all
