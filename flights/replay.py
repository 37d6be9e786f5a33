"""Replay: re-run depth models on a record's frames and write a new record (the original is only read).

The new record holds everything the source had — frames, poses, telemetry,
truth, events, other models' depth, metadata — plus ``/depth/<model>`` and
``/depth/<model>/stats`` for each replayed model (replacing that model's
channels if the source had them).  Messages are written in log-time order,
each frame's depth right after the frame's own messages.

Frames go through ``infer_batch`` in batches (``batch``), which is where the
throughput is; decoding and writing overlap with inference on the writer's
thread.

Resumable: the output is written as ``NEW.partial`` and renamed when done.
If a run is interrupted (Ctrl-C, a crash, SIGKILL), running the same command
again reads what the partial file holds (recovering an unfinished file), keeps
every frame that already has all the new depths, and infers only the rest.
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from flights.common.errors import UserError
from flights.common.paths import writable_file
from flights.depth_stats import DepthStats, depth_scale
from flights.progress import ProgressBar
from flights.provenance import estimator_metadata, software_versions, utc_now
from flights.record import (
    DEPTH_PREVIEW_HZ,
    TOPIC_IMAGE,
    TOPIC_POSE,
    MessageDecoder,
    RecordReader,
    RecordWriter,
    decode_image,
    depth_topic,
    pose_from_msg,
    preview_topic,
    stats_topic,
)
from flights.repair import cut_note

REPLAYED_SUFFIX = ".replayed.mcap"


def default_output(src: str | Path) -> str | Path:
    """``NAME.replayed.mcap`` beside ``src``: a Path for a Path, a string for a string (a URL too)."""
    out = os.path.splitext(os.fspath(src))[0] + REPLAYED_SUFFIX
    return Path(out) if isinstance(src, Path) else out


def _partial_path(out: Path) -> Path:
    return out.with_name(out.name + ".partial")


def parse_models(text: str) -> list[str]:
    names = [m.strip() for m in text.split(",") if m.strip()]
    if not names:
        raise UserError("--models: give one or more model names separated by commas (see `uavdepth models`)")
    if len(set(names)) != len(names):
        raise UserError(f"--models {text}: a model is named twice")
    return names


def load_estimators(models: Iterable[str], input_size=None, backend="auto", threads=2, precision="auto") -> dict:
    """Each model's estimator, at ``input_size`` or (None) its card's own; unknown names are a UserError."""
    from perception import load_estimator

    size = tuple(input_size) if input_size is not None else None
    return {
        m: load_estimator(m, input_size=size, backend=backend, threads=threads, precision=precision) for m in models
    }


def replay(
    src: str | Path,
    models: list[str],
    out: str | Path | None = None,
    *,
    batch: int = 8,
    progress: bool = True,
    input_size=None,  # None: each model at its card's input size
    backend: str = "auto",
    threads: int = 2,
    estimators: dict | None = None,
    stop_after: int | None = None,
    time_range: tuple[int, int] | None = None,
    frames_before: int = 0,
) -> Path:
    """Write ``out`` (default ``SRC.replayed.mcap``) with ``models``' depth for every frame of ``src``.

    ``stop_after`` (frames) stops early leaving a resumable partial file — for tests of resuming.
    ``time_range`` (log times ``[start, end)`` ns) replays one chunk of ``src``: only its messages, with
    ``frames_before`` frames counted ahead of it (:mod:`flights.fleet.chunks` joins the chunks).
    """
    src = Path(src)
    out = Path(out) if out is not None else default_output(src)
    if out.resolve() == src.resolve():
        raise UserError(f"--out {out}: is the source record; replay never modifies a record, choose another name")
    if out.exists():
        raise UserError(f"{out}: already exists; choose another --out or remove it")
    reader = RecordReader(src)
    reader.require_frames("replay")
    cut = cut_note(reader)
    if cut:
        print(f"warning: {cut}; replaying what is readable", file=sys.stderr)
    if batch < 1:
        raise UserError(f"--batch {batch}: must be at least 1")
    if not 1 <= threads <= 256:
        raise UserError(f"--threads {threads}: must be 1..256")
    writable_file(out, "--out")
    estimators = estimators or load_estimators(models, input_size, backend, threads)

    partial = _partial_path(out)
    resume_t, resumed = None, 0
    previous = None
    source_id = source_fingerprint(src)
    if partial.exists():
        _check_partial_belongs(partial, src, source_id, models)
        previous = partial.with_name(partial.name + ".old")
        os.replace(partial, previous)
        try:
            previous_reader = RecordReader(previous)
            resume_t, resumed = _done_until(previous_reader, models)
        except UserError:
            resume_t = None  # nothing usable in it: start over
        if resume_t is not None:
            print(f"resuming {partial}: {resumed} of {reader.frame_count} frames already have their depth; "
                  f"going on from frame {resumed + 1}", file=sys.stderr, flush=True)  # fmt: skip
        else:
            print(f"{partial} holds no finished frame; starting over", file=sys.stderr, flush=True)
    replaced = {t for m in models for t in (depth_topic(m), stats_topic(m), preview_topic(depth_topic(m)))}

    bar = ProgressBar(progress, reader.frame_count, f"replay {', '.join(models)}")
    w = RecordWriter(partial, block_when_full=True, queue_size=64, depth_preview_hz=DEPTH_PREVIEW_HZ)
    decode_pool = ThreadPoolExecutor(1, thread_name_prefix="replay-decode")
    infer_pool = ThreadPoolExecutor(1, thread_name_prefix="replay-infer")
    done = 0
    unreadable: list[int] = []  # capture times of frames whose image did not decode
    interrupted = 0  # the exit code once interrupted
    try:
        for name, values in reader.metadata.items():
            if not any(name == f"model/{m}" for m in models):
                w.write_metadata(name, values)
        for m, est in estimators.items():
            w.write_metadata(f"model/{m}", estimator_metadata(m, est))
        w.write_metadata("replay", {"source": str(src), "source_id": source_id, "models": models, "batch": batch,
                                    "created": utc_now(), "software": software_versions(),
                                    "source_complete": reader.complete})  # fmt: skip
        if resume_t is not None:
            for raw in previous_reader.sorted_raw_messages():
                if raw.log_time_ns <= resume_t:
                    w.log_raw(raw)
            for _ in range(resumed):
                bar.advance()
            done = resumed

        pending: list = []  # RawMessage, or ("slot", t) where a frame's new depth goes
        frames: list[tuple[int, bytes]] = []
        open_slot = None
        n_in = resumed + frames_before

        def infer(batch_frames):
            # A frame whose JPEG does not decode (a torn write, a bad sector) gets no depth and is counted;
            # it must not end the replay of every other frame.
            images = {t: fut.result() for t, fut in batch_frames}
            good = [t for t, img in images.items() if img is not None]
            by_model = {m: est.infer_batch([images[t] for t in good], batch_size=batch) if good else []
                        for m, est in estimators.items()}  # fmt: skip
            return {t: {m: by_model[m][k] for m in estimators} for k, t in enumerate(good)}

        # One batch is inferred on infer_pool while the main thread reads and decodes the next
        # (ONNX Runtime and OpenVINO release the GIL): reading the record no longer waits for
        # inference, nor inference for reading.  A batch is written out when the next one is handed
        # over (or at the end), so the new record keeps the original's message order.
        in_flight = None  # (pending, frames, future of by_model)

        def write_out():
            nonlocal in_flight, done
            if in_flight is None:
                return
            done_pending, done_frames, fut = in_flight
            in_flight = None
            results = fut.result()
            for item in done_pending:
                if isinstance(item, tuple):
                    t = item[1]
                    pose = poses.pop(t, None)  # taken for every frame, so a frame with no depth leaves none behind
                    if t not in results:
                        unreadable.append(t)
                        bar.advance()
                        continue
                    for m, res in results[t].items():
                        w.log_depth(m, t, res.native_m)
                        DepthStats(latency_ms=res.latency_ms, relative=bool(res.relative), frames_in=n_done_at[t],
                                   frames_inferred=n_done_at[t], frames_dropped=0, replay=True,
                                   scale=depth_scale(res.native_m, res.relative, intr, pose, mount)).write(w, m, t)  # fmt: skip
                    bar.advance()
                    done += 1
                else:
                    w.log_raw(item)

        def flush(last: bool = False):
            nonlocal pending, frames, in_flight
            write_out()
            if frames:
                in_flight = (pending, frames, infer_pool.submit(infer, frames))
            else:
                for item in pending:
                    w.log_raw(item)
            pending, frames = [], []
            if last:
                write_out()

        n_done_at: dict[int, int] = {}
        poses: dict[int, tuple] = {}  # capture time -> the frame's /pose, until its depth is written
        intr, mount = reader.camera()
        any_relative = any(est.card.output.relative for est in estimators.values())
        decoder = MessageDecoder()
        for raw in reader.sorted_raw_messages():
            if resume_t is not None and raw.log_time_ns <= resume_t:
                continue
            if time_range is not None and not time_range[0] <= raw.log_time_ns < time_range[1]:
                continue
            if raw.topic in replaced:
                continue
            if open_slot is not None and raw.log_time_ns > open_slot:
                pending.append(("slot", open_slot))
                open_slot = None
                if len(frames) >= batch:
                    flush()
                    if stop_after is not None and done + (len(in_flight[1]) if in_flight else 0) >= stop_after:
                        write_out()
                        break
            pending.append(raw)
            if raw.topic == TOPIC_POSE and any_relative:  # for the ground-plane scale of relative models
                poses[raw.log_time_ns] = pose_from_msg(decoder.decode(raw))
            if raw.topic == TOPIC_IMAGE:
                img = decoder.decode(raw)
                # JPEG decoding runs on its own thread (OpenCV releases the GIL), overlapping inference.
                frames.append((raw.log_time_ns, decode_pool.submit(_decode_or_none, bytes(img.data))))
                n_in += 1
                n_done_at[raw.log_time_ns] = n_in
                open_slot = raw.log_time_ns
        else:
            if open_slot is not None:
                pending.append(("slot", open_slot))
            flush(last=True)
            stop_after = None
        w.write_metadata("replay_summary", {"frames": done, "frames_unreadable": len(unreadable)})
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (flights.common.errors.Terminated)
        interrupted = getattr(exc, "exit_code", 130)
    finally:
        decode_pool.shutdown(wait=True, cancel_futures=True)
        infer_pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
        w.close()  # even on Ctrl-C: the partial file is finalized and resumable
        if previous is not None:
            previous.unlink(missing_ok=True)
    if interrupted:
        raise UserError(
            f"interrupted after {done} of {reader.frame_count} frames; run the same command again to resume "
            f"from {partial}",
            exit_code=interrupted,
        )
    if unreadable:
        print(f"warning: {len(unreadable)} of {reader.frame_count} frames of {src} could not be decoded and have "
              f"no depth (first at t={unreadable[0] / 1e9:.2f} s)", file=sys.stderr)  # fmt: skip
    if stop_after is not None:
        return partial
    os.replace(partial, out)
    return out


def _decode_or_none(data: bytes):
    try:
        return decode_image(data)
    except ValueError:
        return None


def source_fingerprint(path: Path) -> str:
    """A cheap identity of a record file: its size and a hash of its first and last MiB.

    Enough to tell two flights apart (their headers carry different metadata and their ends different
    summaries), without reading gigabytes to resume a replay.
    """
    size = path.stat().st_size
    h = hashlib.sha256(str(size).encode())
    with open(path, "rb") as f:
        h.update(f.read(1 << 20))
        if size > 2 << 20:
            f.seek(-(1 << 20), os.SEEK_END)
            h.update(f.read())
    return h.hexdigest()[:16]


def _check_partial_belongs(partial: Path, src: Path, source_id: str, models: list[str]) -> None:
    """Refuse to resume a partial replay of another record, or of the same record with other models."""
    try:
        prev = RecordReader(partial)
    except UserError:
        return  # nothing readable in it: it is started over, and that loses nothing
    was_id, was_models = prev.meta_json("replay", "source_id"), prev.meta_json("replay", "models")
    if was_id == source_id and list(was_models or []) == list(models):
        return
    what = f"a replay of {prev.meta_json('replay', 'source', '?')} with {', '.join(was_models or ['?'])}"
    if was_id is None:
        what += " (written before replays recorded their source's identity)"
    raise UserError(
        f"{partial} is {what}, not of {src} with {', '.join(models)}; it is left as it is: remove it to start "
        f"over, or choose another --out"
    )


def _done_until(prev: RecordReader, models: list[str]) -> tuple[int | None, int]:
    """The last capture time up to which ``prev`` (a partial replay) holds every model's depth, and its frame count."""
    # A frame counts as done only when every model's depth *and* its stats message made it to disk: a SIGKILL
    # can fall between the two, and resuming at the depth alone would lose that frame's stats for good.
    last: dict[str, int] = {}
    image_times: list[int] = []
    topics = [*(depth_topic(m) for m in models), *(stats_topic(m) for m in models)]
    for raw in prev.raw_messages([*topics, TOPIC_IMAGE]):  # one pass over the file
        if raw.topic == TOPIC_IMAGE:
            image_times.append(raw.log_time_ns)
        else:
            last[raw.topic] = max(last.get(raw.topic, raw.log_time_ns), raw.log_time_ns)
    if set(last) != set(topics):
        return None, 0
    t_done = min(last.values())
    return t_done, sum(1 for t in image_times if t <= t_done)
