"""Recovering a cut record: copy everything readable of an unfinished file into a finalized one.

``uavdepth repair`` (:mod:`flights.repair`) is built on :func:`recover`.
"""

from __future__ import annotations

from pathlib import Path

from flights.record.reader import RecordReader
from flights.record.writer import RecordWriter


def recover(src: str | Path, dst: str | Path) -> RecordReader:
    """Copy every readable message and metadata of ``src`` into a finalized record ``dst``."""
    reader = RecordReader(src)
    with RecordWriter(dst, block_when_full=True) as w:
        for name, values in reader.metadata.items():
            w.write_metadata(name, values)
        for raw in reader.raw_messages():
            w.log_raw(raw)
    return reader


__all__ = ["recover"]
