"""``uavdepth repair``: give a cut record (SIGKILL, power loss, full disk) its index and footer back.

A flight killed mid-write leaves an MCAP file without summary, index or footer.
The stock ``mcap`` reader seeks to the footer first and fails on such a file
(``RecordLengthLimitExceeded`` and the like); only a non-seeking reader gets the
data out.  :class:`~flights.record.RecordReader` is one, so repair is a copy of
everything it can read into a new, finalized record beside the original (which
is kept, byte for byte).  :func:`cut_note` is the one line ``replay`` and
``compare`` print for such a record, so half a flight is never scored silently.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flights.common.errors import UserError
from flights.record import RecordReader, recover


def default_repaired(src: Path) -> Path:
    return src.with_name(f"{src.stem}.repaired.mcap")


def cut_note(reader: RecordReader) -> str | None:
    """``record was cut at T s; N frames readable`` for an unfinished record, None for a complete one."""
    if reader.complete:
        return None
    span = (reader.end_ns - reader.start_ns) / 1e9 if reader.start_ns is not None else 0.0
    note = f"{reader.path}: record was cut at {span:.1f} s; {reader.frame_count} frames readable"
    return note + f" ({reader.damage})" if reader.damage else note


@dataclass
class RepairResult:
    source: Path
    out: Path | None  # None: the record was complete, nothing written
    frames: int
    messages: int
    cut_at_s: float | None


def repair(src: str | Path, out: str | Path | None = None, force: bool = False) -> RepairResult:
    """Write ``out`` (default ``SRC.repaired.mcap``) holding every readable message and metadata of ``src``."""
    src = Path(src)
    reader = RecordReader(src)
    if reader.complete:
        return RepairResult(src, None, reader.frame_count, sum(reader.topics.values()), None)
    out = Path(out) if out is not None else default_repaired(src)
    if out.resolve() == src.resolve():
        raise UserError(f"--out {out}: is the record being repaired; the original is always kept, choose another")
    if out.exists() and not force:
        raise UserError(f"{out}: already exists; choose another --out, or --force to replace it")
    partial = out.with_name(out.name + ".partial")
    recover(src, partial)
    partial.replace(out)  # only a finished copy takes the name
    span = (reader.end_ns - reader.start_ns) / 1e9 if reader.start_ns is not None else 0.0
    return RepairResult(src, out, reader.frame_count, sum(reader.topics.values()), span)
