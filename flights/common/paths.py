"""Output paths checked before any work starts: a flight must not fly (or a replay run) for nothing.

``/proc/x``, a path through an existing file, a read-only mount: each is one message naming the option,
not a ``FileNotFoundError`` once the sim is up and the first frame is about to be written.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from flights.common.errors import UserError


def writable_dir(path: str | Path, what: str) -> Path:
    """Create ``path`` (a folder) if needed and prove a file can be written in it; else a UserError."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"{what} {path}: is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".uavdepth-write-check-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UserError(f"{what} {path}: cannot write there ({exc.strerror or exc})") from None
    return path


def writable_file(path: str | Path, what: str) -> Path:
    """``path`` is a file we may create: its folder is writable and it is not a folder itself."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{what} {path}: is a folder; give a file name")
    writable_dir(path.parent, f"{what} {path}: its folder")
    return path
