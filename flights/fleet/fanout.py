"""Replay and compare over many records: one Ray task per record, the originals only ever read.

``replay_many`` writes each record's replay beside it (``NAME.replayed.mcap``,
as ``uavdepth replay`` does for one), skipping records already replayed, so a
second run after a failure replays only what is missing.  ``compare_many``
scores every flight (its replay when there is one, else its record) in the
flight's own ``report/`` folder and returns each flight's metrics for the
fleet report (:mod:`flights.fleet.report`).

Records may be local paths or fsspec URLs (``s3://bucket/prefix/``): a task
reads a remote record through a local copy and uploads its replay beside the
original (:mod:`flights.storage`).
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from flights.common.errors import UserError
from flights.replay import REPLAYED_SUFFIX, default_output

CHUNK_FRAMES = 2000  # a record longer than this (a ~7-minute flight at 5 Hz) is replayed as chunks on several tasks


@dataclass
class RecordResult:
    record: str
    status: str  # done | skipped (its output already there) | failed
    out: str | None = None
    wall_s: float = 0.0  # from submitting the records to this one's result
    task_s: float = 0.0  # time inside the task
    node_id: str | None = None
    error: str | None = None
    metrics: dict | None = None  # compare: the flight's metrics.json


def find_records(sources, include_replayed: bool = True) -> list[str]:
    """Every record under ``sources`` (files, folders, URLs), sorted; attempts and failed flights left out."""
    from flights import storage

    found = []
    for url in storage.list_records(*sources):
        name = url.rstrip("/").rsplit("/", 1)[-1]
        if "/.attempt-" in url or name.startswith("failed-") or (not include_replayed and name.endswith(REPLAYED_SUFFIX)):  # fmt: skip
            continue
        found.append(url)
    if not found:
        raise UserError(f"{' '.join(map(str, sources))}: no flight records (.mcap) there")
    return found


def flights_to_score(records: list[str]) -> list[str]:
    """One record per flight: its replay where there is one (it has every model's depth), else the record."""
    have = set(records)
    return [r for r in records if not (not r.endswith(REPLAYED_SUFFIX) and default_output(r) in have)]


def _replay_task(record: str, models: list[str], options: dict) -> dict:
    from flights import storage
    from flights.fleet.engine import node_info
    from flights.replay import replay

    t0 = time.monotonic()
    out_url = default_output(record)
    if storage.exists(out_url):
        return {"record": record, "status": "skipped", "out": out_url, "node_id": node_info()["node_id"]}
    with storage.local_copy(record) as local, tempfile.TemporaryDirectory(prefix="uavdepth-replay-") as tmp:
        if storage.is_remote(record):
            out = replay(local, models, Path(tmp) / "replayed.mcap", progress=False, **options)
            storage.upload(out, out_url)
        else:
            replay(local, models, out_url, progress=False, **options)
    return {"record": record, "status": "done", "out": out_url, "task_s": time.monotonic() - t0,
            "node_id": node_info()["node_id"]}  # fmt: skip


def _compare_task(record: str, reference: str, every: int, bench_s: float) -> dict:
    """Score one flight into ``report/`` beside its record (uploaded there when the record is remote)."""
    from flights import storage
    from flights.compare import run_compare
    from flights.fleet.engine import node_info

    t0 = time.monotonic()
    remote = storage.is_remote(record)
    report_url = storage.join(record.rsplit("/", 1)[0], "report") if remote else str(Path(record).parent / "report")
    with storage.local_copy(record) as local, tempfile.TemporaryDirectory(prefix="uavdepth-compare-") as tmp:
        report_dir = Path(tmp) / "report" if remote else Path(report_url)
        metrics_path, _ = run_compare(local, reference, every, report_dir, progress=False, bench_s=bench_s)
        metrics = json.loads(metrics_path.read_text())
        tags = _tags(local)
        if remote:
            for f in sorted(report_dir.iterdir()):
                storage.upload(f, storage.join(report_url, f.name))
    return {"record": record, "status": "done", "out": report_url, "task_s": time.monotonic() - t0,
            "node_id": node_info()["node_id"], "metrics": {"tags": tags, **metrics}}  # fmt: skip


def _tags(record) -> dict:
    """The record's ``tags`` (batch: sweep, flight key, overrides, node), values JSON-decoded where they are JSON."""
    from flights.record import RecordReader

    reader = RecordReader(record)
    return {k: reader.meta_json("tags", k) for k in reader.metadata.get("tags", {})}


def run_many(task, records: list[str], args: tuple, cpus: float, address: str | None, label: str,
             progress: bool = True) -> list[RecordResult]:  # fmt: skip
    """Run ``task(record, *args)`` for every record on Ray; a failed record is reported, the rest go on."""
    import ray

    from flights.fleet import engine
    from flights.progress import ProgressBar

    where = engine.connect(address)
    cpus = min(cpus, engine.largest_node_cpus())  # --threads 2 on one-CPU nodes: each task gets the one
    print(f"{label}: {len(records)} record(s) on {where}", flush=True)
    remote = ray.remote(task).options(num_cpus=cpus, max_retries=2, retry_exceptions=False)
    started = time.monotonic()
    refs = {remote.remote(r, *args): r for r in records}
    results: dict[str, RecordResult] = {}
    pending = list(refs)
    bar = ProgressBar(progress, len(records), label)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                record = refs[ref]
                try:
                    d = ray.get(ref)
                    results[record] = RecordResult(**{**d, "wall_s": time.monotonic() - started})
                except ray.exceptions.RayError as exc:
                    cause = str(exc).strip().splitlines()
                    results[record] = RecordResult(record, "failed", error=cause[-1] if cause else type(exc).__name__)
                bar.advance()
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref)
        raise
    finally:
        bar.close()
    return [results[r] for r in records]


def replay_many(sources, models: list[str], address: str | None = None, progress: bool = True,
                chunk_frames: int = CHUNK_FRAMES, **options) -> list[RecordResult]:  # fmt: skip
    """One task per record; a local record of more than ``chunk_frames`` frames as one task per chunk of it."""
    from flights import storage
    from flights.fleet import engine
    from flights.fleet.chunks import replay_chunked
    from flights.record import RecordReader

    records = find_records(sources, include_replayed=False)
    long = set()
    if chunk_frames:
        for r in records:  # remote records are replayed whole: counting their frames would mean fetching them
            try:
                if not storage.is_remote(r) and RecordReader(r).frame_count > chunk_frames:
                    long.add(r)
            except Exception:  # a broken record: its own task reports it
                pass
    engine.connect(address)
    whole = [r for r in records if r not in long]
    threads = options.get("threads", 2)
    results = {}
    if whole:
        for res in run_many(_replay_task, whole, (models, options), float(threads), address, "replaying", progress):
            results[res.record] = res
    chunk_options = {**options, "threads": max(1, min(threads, int(engine.largest_node_cpus())))}
    for r in sorted(long):
        t0 = time.monotonic()
        try:
            d = replay_chunked(r, models, chunk_frames, chunk_options)
            results[r] = RecordResult(d["record"], d["status"], d["out"], time.monotonic() - t0, d.get("task_s", 0.0))
        except Exception as exc:  # the rest go on
            results[r] = RecordResult(r, "failed", error=str(exc).strip().splitlines()[-1] if str(exc) else repr(exc))
    return [results[r] for r in records]


def compare_many(sources, reference: str = "auto", every: int = 1, address: str | None = None, bench_s: float = 0.0,
                 progress: bool = True) -> list[RecordResult]:  # fmt: skip
    records = flights_to_score(find_records(sources))
    return run_many(_compare_task, records, (reference, every, bench_s), 1.0, address, "comparing", progress)
