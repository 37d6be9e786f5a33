"""One long record replayed as several Ray tasks: frame chunks replayed apart, then joined into one record.

A record of more than ``chunk_frames`` frames is cut at frame boundaries into
consecutive log-time ranges; each range is one task, which replays just that
range's messages (``flights.replay.replay(time_range=…)``) with its frames
counted from the chunk's first frame on, so the depth stats carry the same
counters as a replay in one piece.  The chunks come back to the driver as
files and are joined in order — disjoint ranges, each sorted, so joined they
are the whole record in log-time order — under the first chunk's metadata,
with one ``replay_summary`` for all.  The original is only read.  The 2 Hz depth
previews run on each chunk's own clock: a joined record may have one more
preview per chunk boundary than a replay in one piece.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

END_OF_TIME = 2**63 - 1


def frame_times(record) -> list[int]:
    from flights.record import RecordReader
    from flights.record.schema import TOPIC_IMAGE

    return sorted(raw.log_time_ns for raw in RecordReader(record).raw_messages([TOPIC_IMAGE]))


def chunk_ranges(times: list[int], chunk_frames: int) -> list[tuple[int, int, int]]:
    """``(start_ns, end_ns, frames_before)`` of each chunk; together they cover every log time."""
    starts = list(range(0, len(times), chunk_frames))
    return [(times[i] if k else 0, times[starts[k + 1]] if k + 1 < len(starts) else END_OF_TIME, i)
            for k, i in enumerate(starts)]  # fmt: skip


def _chunk_task(record: str, models: list[str], span: tuple[int, int, int], options: dict) -> bytes:
    """Replay one chunk; its record's bytes (a chunk of a replay is a few MB)."""
    from flights import storage
    from flights.replay import replay

    with storage.local_copy(record) as local, tempfile.TemporaryDirectory(prefix="uavdepth-chunk-") as tmp:
        out = replay(local, models, Path(tmp) / "chunk.mcap", progress=False, time_range=span[:2],
                     frames_before=span[2], **options)  # fmt: skip
        return out.read_bytes()


def join_chunks(chunks: list[Path], out: Path) -> Path:
    """One record of ``chunks`` (consecutive, each in log-time order) at ``out``, written via ``out.partial``."""
    from flights.record import RecordReader, RecordWriter
    from flights.record.schema import DEPTH_PREVIEW_HZ

    readers = [RecordReader(c) for c in chunks]
    partial = out.with_name(out.name + ".partial")
    w = RecordWriter(partial, block_when_full=True, queue_size=64, depth_preview_hz=DEPTH_PREVIEW_HZ)
    try:
        for name, values in readers[0].metadata.items():
            if name != "replay_summary":
                w.write_metadata(name, values)
        summary = {"frames": 0, "frames_unreadable": 0}
        for r in readers:
            part = r.metadata.get("replay_summary", {})
            for k in summary:
                summary[k] += int(part.get(k, 0))
            for raw in r.sorted_raw_messages():
                w.log_raw(raw)
        w.write_metadata("replay_summary", {**summary, "chunks": len(chunks)})
    finally:
        w.close()
    os.replace(partial, out)
    return out


def replay_chunked(record: str, models: list[str], chunk_frames: int, options: dict) -> dict:
    """Replay ``record`` as chunks of ``chunk_frames`` frames on Ray, joined beside it; the fan-out's result dict."""
    import ray

    from flights import storage
    from flights.replay import default_output

    t0 = time.monotonic()
    out_url = default_output(record)
    if storage.exists(out_url):
        return {"record": record, "status": "skipped", "out": out_url}
    with storage.local_copy(record) as local:
        spans = chunk_ranges(frame_times(local), chunk_frames)
    task = ray.remote(_chunk_task).options(num_cpus=float(options.get("threads", 2)), max_retries=2)
    refs = [task.remote(record, models, span, options) for span in spans]
    with tempfile.TemporaryDirectory(prefix="uavdepth-join-") as tmp:
        paths = []
        for k, ref in enumerate(refs):  # in order: each chunk is written out as soon as it and those before are in
            p = Path(tmp) / f"chunk-{k:04d}.mcap"
            p.write_bytes(ray.get(ref))
            paths.append(p)
        if storage.is_remote(out_url):
            storage.upload(join_chunks(paths, Path(tmp) / "replayed.mcap"), out_url)
        else:
            join_chunks(paths, Path(out_url))
    return {"record": record, "status": "done", "out": out_url, "task_s": time.monotonic() - t0, "chunks": len(spans)}
