"""``uavdepth batch``: every flight of a sweep as one Ray task, each writing its record where ``--out`` says.

A flight task runs ``uavdepth fly --sim`` as a child process (the flight has
its own sim child, signals and event loop; a process keeps flights apart),
tagged with the sweep, the flight's key and overrides and the Ray node it ran
on (the record's ``tags`` metadata), and passes the child's status lines to
the progress board.  Each attempt writes into its own ``.attempt-ID`` folder;
only a flight that ended complete moves its record to ``NAME/record.mcap``
and writes ``NAME/flight.json`` with ``status: complete`` — the mark that
``--resume`` trusts.

Failures:

* a flight that fails (its record's summary does not say ``complete``: a timeout,
  a failsafe it could not finish, a crash of the flight) is reported with its log
  and the rest go on; its record is kept as ``NAME/failed-ATTEMPT.mcap``;
* a worker that dies mid-flight (killed, out of memory, its node lost) is
  retried by Ray, at most ``retries`` times; the dead worker's ``fly`` child
  gets SIGTERM from the kernel (``PR_SET_PDEATHSIG``) and closes its record;
* Ctrl-C cancels what runs (each flight is ended like ``fly`` ends one on
  Ctrl-C), keeps every complete flight, and ``--resume`` flies only the rest.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path

from flights.common.errors import UserError
from flights.common.paths import writable_dir
from flights.fleet.sweep import FlightJob, Sweep
from flights.sim_process import die_with_parent

PHASE_EVERY_S = 0.5  # most often a flight tells the board its phase
CANCEL_GRACE_S = 30.0  # a cancelled flight's time to land its record before it is killed


@dataclass
class FlightResult:
    key: str
    name: str
    status: str  # complete | failed | skipped (complete before: --resume) | interrupted
    record: str | None = None
    node_id: str | None = None
    wall_s: float | None = None
    attempts: int = 0
    error: str | None = None  # the last lines of a failed flight's log, or the engine's error
    overrides: dict = field(default_factory=dict)


def complete_flight_at(out: str, name: str) -> dict | None:
    """:func:`complete_flight` for ``out/name``, ``out`` a folder or a URL."""
    from flights import storage

    if not storage.is_remote(out):
        return complete_flight(Path(out) / name)
    mark = storage.join(out, name, "flight.json")
    if not storage.exists(mark) or not storage.exists(storage.join(out, name, "record.mcap")):
        return None
    with storage.local_copy(mark) as local:
        info = json.loads(local.read_text())
    return info if info.get("status") == "complete" else None


def _put_text(url: str, text: str) -> None:
    """A small file at ``url`` (a path or a URL), whole or not at all."""
    from flights import storage

    with tempfile.TemporaryDirectory(prefix="uavdepth-batch-") as tmp:
        local = Path(tmp) / "file"
        local.write_text(text)
        storage.upload(local, url)


def complete_flight(folder: Path) -> dict | None:
    """What is known of a flight whose complete record is in ``folder`` (its ``flight.json``), else None.

    A record without ``flight.json`` (flown by ``uavdepth fly`` or ``flights.training_data`` into the same
    layout) counts when its own summary says the flight completed.
    """
    record = folder / "record.mcap"
    try:
        info = json.loads((folder / "flight.json").read_text())
    except (OSError, ValueError):
        info = None
    if info is not None:
        return info if info.get("status") == "complete" and record.is_file() else None
    if _how_it_ended(record)[0] == "complete":
        return {"name": folder.name, "status": "complete", "record": str(record)}
    return None


def fly_command(job: FlightJob, spec_path: Path, out: Path, tags: dict) -> list[str]:
    f = job.fly
    cmd = [sys.executable, "-m", "flights.cli", "fly", str(spec_path), "--sim", "--out", str(out)]
    if f.get("models") is not None:
        cmd += ["--models", ",".join(f["models"]) or "none"]
    if f.get("lockstep"):
        cmd.append("--lockstep")
    if f.get("speed"):
        cmd += ["--speed", str(f["speed"])]
    if f.get("timeout"):
        cmd += ["--timeout", str(f["timeout"])]
    for k, v in tags.items():
        cmd += ["--tag", f"{k}={v if isinstance(v, str) else json.dumps(v)}"]
    return cmd


def fly_one(job: FlightJob, sweep_name: str, out: str, board) -> dict:
    """The Ray task of one flight (``board`` None: no progress reports).

    ``out`` a URL (``s3://…``): the flight is flown into a local staging folder on the node, then its files are
    uploaded to ``out/NAME/``, ``flight.json`` last, so a complete mark never precedes its record.
    """
    from flights import storage

    if not storage.is_remote(out):
        return _fly_into(job, sweep_name, Path(out), board)
    with tempfile.TemporaryDirectory(prefix="uavdepth-batch-") as stage:
        result = _fly_into(job, sweep_name, Path(stage), board)
        folder, dest = Path(stage) / job.name, storage.join(out, job.name)
        for f in sorted(folder.iterdir(), key=lambda f: f.name == "flight.json"):
            if f.is_file():
                storage.upload(f, storage.join(dest, f.name))
        if result.get("record"):
            result["record"] = storage.join(dest, Path(result["record"]).name)
        return result


def _fly_into(job: FlightJob, sweep_name: str, out: Path, board) -> dict:
    from flights.fleet.engine import node_info

    node = node_info()
    folder = out / job.name
    attempt = uuid.uuid4().hex[:8]
    work = folder / f".attempt-{attempt}"
    work.mkdir(parents=True, exist_ok=True)
    spec_path = folder / "spec.yaml"
    spec_path.write_text(job.spec_yaml)
    tags = {"sweep": sweep_name, "flight_key": job.key, "overrides": job.factors, "node_id": node["node_id"],
            "node_ip": node["node_ip"], "host": node["host"], "attempt": attempt}  # fmt: skip
    (work / "worker.json").write_text(json.dumps(node))  # who flies this attempt (a test kills that worker)
    report = (lambda phase: board.report.remote(job.key, phase, node["node_id"][:8])) if board else (lambda p: None)
    report("starting")
    t0 = time.monotonic()
    log_path = folder / f"fly-{attempt}.log"
    proc = subprocess.Popen(fly_command(job, spec_path, work, tags), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, errors="replace",
                            preexec_fn=functools.partial(die_with_parent, signal.SIGTERM))  # fmt: skip
    tail: list[str] = []
    try:
        with open(log_path, "w") as log:
            last = 0.0
            for line in proc.stdout:
                log.write(line)
                text = line.strip().removeprefix("status: ")
                if text:
                    tail = (tail + [text])[-20:]
                    if time.monotonic() - last > PHASE_EVERY_S:
                        report(text[:80])
                        last = time.monotonic()
        rc = proc.wait()
    except BaseException:  # cancelled (Ctrl-C on the driver): end the flight as fly ends one on Ctrl-C
        _stop(proc)
        raise
    wall = time.monotonic() - t0
    attempts = len(list(folder.glob("fly-*.log")))
    result = {"key": job.key, "name": job.name, "node_id": node["node_id"], "wall_s": wall, "attempts": attempts,
              "overrides": job.overrides}  # fmt: skip
    record = work / "record.mcap"
    end, reason = _how_it_ended(record)
    if rc == 0 and end == "complete":
        os.replace(record, folder / "record.mcap")
        info = {**result, "status": "complete", "sweep": sweep_name, "fly": job.fly, "node": node,
                "attempt": attempt, "finished": time.time()}  # fmt: skip
        _put_text(
            str(folder / "flight.json"), json.dumps(info, indent=2, default=str)
        )  # last: the mark --resume trusts
        for stale in folder.glob(".attempt-*"):
            shutil.rmtree(stale, ignore_errors=True)
        report("complete")
        return {**result, "status": "complete", "record": str(folder / "record.mcap")}
    kept = None
    if record.is_file():
        kept = folder / f"failed-{attempt}.mcap"
        os.replace(record, kept)
    shutil.rmtree(work, ignore_errors=True)
    _put_text(str(folder / "flight.json"), json.dumps({**result, "status": "failed", "exit_code": rc,
                                                      "log": str(log_path), "tail": tail}, indent=2, default=str))  # fmt: skip
    report(f"failed (exit {rc})")
    why = f"the flight ended {end}: {reason}" if rc == 0 else f"fly exited {rc}: " + " | ".join(tail[-3:])
    return {**result, "status": "failed", "record": str(kept) if kept else None, "error": why}


def _how_it_ended(record: Path) -> tuple[str | None, str]:
    """The record's own verdict (its ``summary``): fly exits 0 on --timeout too, which is no complete flight."""
    from flights.record import RecordReader

    if not record.is_file():
        return None, "no record"
    try:
        summary = RecordReader(record).metadata.get("summary", {})
    except Exception as exc:  # a record cut short: whatever it is, it is not complete
        return None, f"its record is unreadable ({exc})"
    return summary.get("end"), summary.get("end_reason", "")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(CANCEL_GRACE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_batch(sweep: Sweep, out: str | Path, address: str | None = None, resume: bool = False, retries: int = 2,
              dashboard: bool = False, progress: bool = True, dashboard_host: str = "127.0.0.1") -> list[FlightResult]:  # fmt: skip
    """Fly every flight of ``sweep`` not already complete in ``out``; returns one result per flight."""
    import ray

    from flights import storage
    from flights.fleet import engine
    from flights.fleet.view import BatchView

    out = str(out)
    if not storage.is_remote(out):
        writable_dir(out, "--out")
    done = {j.key: complete_flight_at(out, j.name) for j in sweep.jobs}
    done = {k: v for k, v in done.items() if v}
    if done and not resume:
        raise UserError(f"{out} holds {len(done)} complete flight(s) of this sweep; pass --resume to keep them and fly "
                        f"only the rest, or choose another --out")  # fmt: skip
    _put_text(storage.join(out, "sweep.json"), json.dumps({"name": sweep.name, "source": sweep.source, "flights": [
        {"key": j.key, "name": j.name, "overrides": j.overrides} for j in sweep.jobs]}, indent=2, default=str))  # fmt: skip
    results = {k: FlightResult(k, v["name"], "skipped", storage.join(out, v["name"], "record.mcap"),
                               v.get("node_id"), v.get("wall_s"), v.get("attempts", 1), None, v.get("overrides", {}))
               for k, v in done.items()}  # fmt: skip
    todo = [j for j in sweep.jobs if j.key not in done]
    where = engine.connect(address, dashboard=dashboard, dashboard_host=dashboard_host)
    largest = engine.largest_node_cpus()
    too_big = sorted({float(j.fly["cpus"]) for j in todo if float(j.fly["cpus"]) > largest})
    if too_big:
        raise UserError(f"fly.cpus {too_big[-1]:g}: no node of this cluster has that many CPUs (the largest has "
                        f"{largest:g}); set fly.cpus to at most {largest:g} in the sweep")  # fmt: skip
    view = BatchView(sweep, todo, where, live=progress and sys.stdout.isatty())
    task = ray.remote(fly_one)
    board = engine.board()
    refs = {task.options(num_cpus=float(j.fly["cpus"]), max_retries=retries, retry_exceptions=False,
                         name=f"fly {j.name}").remote(j, sweep.name, out, board): j for j in todo}  # fmt: skip
    pending = list(refs)
    try:
        with view:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1, timeout=0.5)
                for ref in ready:
                    job = refs[ref]
                    try:
                        r = FlightResult(**{k: v for k, v in ray.get(ref).items() if k in FlightResult.__dataclass_fields__})  # fmt: skip
                    except ray.exceptions.RayError as exc:  # the worker died more often than it is retried
                        r = FlightResult(job.key, job.name, "failed", error=_first_line(exc), overrides=job.overrides)
                    results[job.key] = r
                    view.finished(r)
                view.update(ray.get(board.snapshot.remote()))
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref)  # KeyboardInterrupt in the task: its flight ends and closes its record
        ray.wait(pending, num_returns=len(pending), timeout=CANCEL_GRACE_S + 5)
        for ref in pending:
            job = refs[ref]
            results[job.key] = FlightResult(job.key, job.name, "interrupted", overrides=job.overrides)
        _write_summary(out, sweep, results)
        raise
    _write_summary(out, sweep, results)
    return [results[j.key] for j in sweep.jobs]


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"


def _write_summary(out: str, sweep: Sweep, results: dict) -> None:
    from flights import storage

    rows = [asdict(results[j.key]) for j in sweep.jobs if j.key in results]
    _put_text(
        storage.join(out, "batch.json"), json.dumps({"sweep": sweep.name, "flights": rows}, indent=2, default=str)
    )
