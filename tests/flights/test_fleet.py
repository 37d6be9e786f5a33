"""Fleets on real Ray: a sweep across a two-node cluster, a killed worker, Ctrl-C and --resume, replay/compare fan-out.

Every test drives ``uavdepth`` as a user would (a subprocess); Ray is real, on
this machine: embedded, or a head and a second node started with ``ray start``
on loopback.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flights import storage
from flights.fleet.local_cluster import LocalCluster
from flights.record import RecordReader
from flights.synthetic import write_synthetic_record
from tests.conftest import ROOT
from tests.helpers import wait_for

pytestmark = pytest.mark.slow

BASE = """
name: fleet-short
mission:
  home: {lat: 47.397742, lon: 8.545594, alt: 488.0}
  cruise_speed: 8.0
  route:
    - {type: takeoff, alt: 10}
    - {type: waypoint, north: 25, east: 0, alt: 10}
    - {type: land}
vehicle:
  sim: {speed: 8, seed: 1}
camera: {source: sim, width: 160, height: 96, rate_hz: 4}
perception: {models: []}
"""


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _write_sweep(tmp_path, body: str) -> Path:
    (tmp_path / "base.yaml").write_text(BASE)
    path = tmp_path / "sweep.yaml"
    path.write_text(body)
    return path


def _tags(record) -> dict:
    return RecordReader(record).metadata.get("tags", {})


@pytest.fixture
def two_node_cluster(tmp_path):
    """A Ray head and a second node on loopback (127.0.0.2, 127.0.0.3), one CPU each; yields the head's address.

    While it runs, this process's environment holds the cluster's token (see LocalCluster), and so does every
    ``uavdepth`` the test starts.
    """
    with LocalCluster(cpus_per_node=1, log_dir=tmp_path) as cluster:
        cluster.add_node()
        yield cluster.address


def test_a_sweep_runs_on_both_nodes_of_a_cluster_and_the_fleet_report_aggregates_it(cli, tmp_path, two_node_cluster):
    sweep = _write_sweep(
        tmp_path,
        """
name: two-nodes
base: base.yaml
fly: {cpus: 1, lockstep: false, timeout: 180}
grid:
  vehicle.sim.wind: ["0@0", "3@270"]
  mission.route.*.alt: [10, 14]
""",
    )
    out = tmp_path / "flights"
    import ray

    if tuple(int(v) for v in ray.__version__.split(".")[:2]) >= (2, 52):  # Rays with token authentication
        # a client without the cluster's token is refused, clearly, before it flies anything
        r = cli("batch", str(sweep), "--out", str(out), "--address", two_node_cluster, env={"RAY_AUTH_TOKEN": "0" * 64})
        assert r.returncode != 0 and "cannot join a Ray cluster there" in r.stderr and "token" in r.stderr, r.stderr
        assert not list(out.glob("*/record.mcap"))
    r = cli("batch", str(sweep), "--out", str(out), "--address", two_node_cluster, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 flown, 0 complete before, 0 failed" in r.stdout
    records = sorted(out.glob("*/record.mcap"))
    assert len(records) == 4
    tags = [_tags(rec) for rec in records]
    assert len({t["node_id"] for t in tags}) == 2, tags  # flights ran on both nodes, each record says which
    assert {t["sweep"] for t in tags} == {"two-nodes"}
    assert {t["node_ip"] for t in tags} == {"127.0.0.2", "127.0.0.3"}  # on loopback, both
    winds = {json.loads(t["overrides"])["vehicle.sim.wind"] for t in tags}
    assert winds == {"0@0", "3@270"}
    assert all(RecordReader(rec).metadata["summary"]["end"] == "complete" for rec in records)

    r = cli("replay", str(out), "--models", "rtsmono-xs", "--address", two_node_cluster, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert len(list(out.glob("*/record.replayed.mcap"))) == 4
    r = cli("compare", str(out), "--address", two_node_cluster, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    metrics = json.loads((out / "fleet-report" / "metrics.json").read_text())
    assert {row["flight"] for row in metrics["flights"]} == {rec.parent.name for rec in records}
    overall = metrics["overall"]["rtsmono-xs"]["abs_rel"]
    assert overall["n"] == 4 and overall["ci95"][0] <= overall["mean"] <= overall["ci95"][1]
    # the sweep's factors, each broken down by value: the wind and the altitude of every route item
    assert set(metrics["by_factor"]) == {"vehicle.sim.wind", "mission.route.*.alt"}
    assert set(metrics["by_factor"]["vehicle.sim.wind"]) == {'"0@0"', '"3@270"'}
    assert all(v["rtsmono-xs"]["n"] == 2 for v in metrics["by_factor"]["vehicle.sim.wind"].values())
    assert (out / "fleet-report" / "abs_rel_by_vehicle_sim_wind.png").stat().st_size > 1000
    assert all((rec.parent / "report" / "metrics.json").is_file() for rec in records)  # each flight's own report


def _complete(out: Path) -> dict[str, float]:
    done = {}
    for f in out.glob("*/flight.json"):
        info = json.loads(f.read_text())
        if info.get("status") == "complete":
            done[f.parent.name] = (f.parent / "record.mcap").stat().st_mtime_ns
    return done


def test_a_killed_worker_is_retried_a_failed_flight_reported_and_resume_after_ctrl_c_flies_only_the_rest(tmp_path):
    sweep = _write_sweep(
        tmp_path,
        """
name: kill-and-resume
base: base.yaml
fly: {cpus: 1, lockstep: false, timeout: 180}
flights:
  - {vehicle.sim.seed: 1}
  - {vehicle.sim.seed: 2}
  - {vehicle.sim.seed: 3}
  - {vehicle.sim.seed: 4, fly.timeout: 3}   # ended by its timeout before it lands: a failed flight
""",
    )
    out = tmp_path / "flights"
    cmd = [sys.executable, "-m", "flights", "batch", str(sweep), "--out", str(out)]
    log = open(tmp_path / "batch.log", "w")
    batch = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    try:
        # a flight in the air: its attempt folder has the worker that runs it, and its record is being written
        def flying():
            for w in out.glob("*/.attempt-*/worker.json"):
                if (w.parent / "record.mcap").exists() and "timeout" not in (w.parent.parent / "spec.yaml").read_text():
                    return w
            return None

        worker = wait_for(flying, 180, "a flight in the air")
        killed = worker.parent.parent
        os.kill(json.loads(worker.read_text())["pid"], signal.SIGKILL)
        wait_for(lambda: len(_complete(out)) >= 2, 400, "two complete flights")
        batch.send_signal(signal.SIGINT)
        assert batch.wait(120) == 130, (tmp_path / "batch.log").read_text()
    finally:
        if batch.poll() is None:
            batch.kill()
        log.close()
    before = _complete(out)
    assert len(before) >= 2

    r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr  # the timed-out flight fails again; the rest complete
    assert f"{len(before)} complete before" in r.stdout and "1 failed" in r.stdout
    after = _complete(out)
    assert {k: after[k] for k in before} == before  # complete flights were kept, not flown again
    assert len(after) == 3 and killed.name in after
    assert len(list(killed.glob("fly-*.log"))) >= 2  # the killed attempt and its retry
    assert _tags(killed / "record.mcap")["attempt"] != worker.parent.name.removeprefix(".attempt-")
    failed = next(p for p in out.iterdir() if p.is_dir() and p.name not in after)
    info = json.loads((failed / "flight.json").read_text())
    assert info["status"] == "failed"  # fly exits 0 on --timeout; the record says the flight did not complete
    assert f"failed: {failed.name}: the flight ended timeout" in r.stdout  # reported, with why
    assert list(failed.glob("failed-*.mcap"))  # its record kept
    again = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)  # no --resume: refused
    assert again.returncode == 2 and "pass --resume" in again.stderr and _complete(out) == after
    summary = json.loads((out / "batch.json").read_text())
    assert {f["status"] for f in summary["flights"]} <= {"complete", "skipped", "failed"} and len(
        summary["flights"]
    ) == 4


def test_a_flight_asking_for_more_cpus_than_any_node_has_is_refused_before_it_waits_forever(cli, tmp_path):
    sweep = _write_sweep(tmp_path, "base: base.yaml\nfly: {cpus: 64}\n")
    r = cli("batch", str(sweep), "--out", str(tmp_path / "o"), timeout=120)
    assert r.returncode == 2 and "fly.cpus 64: no node of this cluster has that many CPUs" in r.stderr, r.stderr
    assert not list((tmp_path / "o").glob("*/record.mcap"))


def test_replay_and_compare_fan_out_over_a_folder_and_a_broken_record_is_reported(cli, tmp_path):
    fleet = tmp_path / "fleet"
    originals = [write_synthetic_record(fleet / name / "record.mcap", n_frames=8, size=(128, 64)) for name in "abc"]
    (fleet / "d").mkdir()
    (fleet / "d" / "record.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(4000))  # not a record
    shas = {p: _sha(p) for p in originals}
    r = cli("replay", str(fleet), "--models", "rtsmono-xs", timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "replayed 3 of 4 record(s)" in r.stdout and f"failed: {fleet / 'd' / 'record.mcap'}" in r.stdout
    assert all(p.with_name("record.replayed.mcap").is_file() for p in originals)
    assert all(_sha(p) == sha for p, sha in shas.items())  # originals only read
    r = cli("replay", str(fleet / "a"), str(fleet / "b"), "--models", "rtsmono-xs", timeout=300)
    assert r.returncode == 0 and r.stdout.count("skipped:") == 2, r.stdout + r.stderr  # already replayed

    r = cli("compare", str(fleet), "--out", str(tmp_path / "report"), timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr  # d cannot be scored
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert sorted(row["flight"] for row in metrics["flights"]) == ["a", "b", "c"]  # each flight once: its replay
    assert [f["record"] for f in metrics["failed"]] == [str(fleet / "d" / "record.mcap")]
    per_flight = [row["abs_rel"] for row in metrics["flights"]]
    overall = metrics["overall"]["rtsmono-xs"]["abs_rel"]
    assert overall["mean"] == pytest.approx(sum(per_flight) / 3)  # a flight counts once, whatever its length
    assert "fleet: 3 flights scored" in r.stdout


def test_a_replay_through_an_s3_server_leaves_the_originals_byte_identical(cli, tmp_path, s3_server):
    local = [write_synthetic_record(tmp_path / f"{n}.mcap", n_frames=6, size=(128, 64)) for n in ("one", "two")]
    urls = [s3_server.url(f"fleet/{p.stem}/record.mcap") for p in local]
    for p, url in zip(local, urls):
        storage.upload(p, url)
    before = {u: storage.fingerprint(u) for u in urls}
    r = cli("replay", s3_server.url("fleet/"), "--models", "rtsmono-xs", timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    for p, url in zip(local, urls):
        assert storage.fingerprint(url) == before[url]
        with storage.local_copy(url) as copy:
            assert _sha(copy) == _sha(p)
        with storage.local_copy(url.replace("record.mcap", "record.replayed.mcap")) as replayed:
            assert "/depth/rtsmono-xs" in RecordReader(replayed).topics
    r = cli("compare", s3_server.url("fleet/"), "--out", str(tmp_path / "report"), timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert len(metrics["flights"]) == 2
    assert all(storage.exists(u.replace("record.mcap", "report/metrics.json")) for u in urls)  # reports beside them
    assert set(storage.list_records(s3_server.url("fleet/"))) == {*urls, *(u.replace(".mcap", ".replayed.mcap") for u in urls)}  # fmt: skip


def test_a_batch_writes_its_flights_to_s3_and_resumes_from_there(cli, tmp_path, s3_server):
    sweep = _write_sweep(tmp_path, "name: to-s3\nbase: base.yaml\nfly: {cpus: 1, lockstep: false, timeout: 180}\n")
    out = s3_server.url("batches/to-s3")
    r = cli("batch", str(sweep), "--out", out, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    [flight] = [u for u in storage.list_records(out)]
    assert flight.endswith("/record.mcap") and storage.exists(flight.replace("record.mcap", "flight.json"))
    with storage.local_copy(flight) as local:
        assert RecordReader(local).metadata["summary"]["end"] == "complete" and _tags(local)["sweep"] == "to-s3"
    assert storage.exists(storage.join(out, "batch.json"))
    r = cli("batch", str(sweep), "--out", out, "--resume", timeout=300)
    assert r.returncode == 0 and "0 flown, 1 complete before" in r.stdout, r.stdout + r.stderr


def test_a_long_record_is_replayed_as_chunks_and_joined_into_the_same_record_as_a_replay_in_one_piece(cli, tmp_path):
    from flights.record.schema import depth_topic, preview_topic, stats_topic

    src = write_synthetic_record(tmp_path / "long" / "record.mcap", n_frames=30, size=(128, 64), depth_preview_hz=2.0)
    whole = tmp_path / "whole.mcap"
    r = cli("replay", str(src), "--models", "rtsmono-xs", "--out", str(whole), timeout=300)  # one piece, no Ray
    assert r.returncode == 0, r.stdout + r.stderr
    sha = _sha(src)
    r = cli("replay", str(src.parent), "--models", "rtsmono-xs", "--chunk-frames", "12", timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert _sha(src) == sha
    joined, one = RecordReader(src.with_name("record.replayed.mcap")), RecordReader(whole)
    assert joined.metadata["replay_summary"]["chunks"] == "3" and joined.metadata["replay_summary"]["frames"] == "30"
    previews = preview_topic(depth_topic("rtsmono-xs"))
    assert {k: v for k, v in joined.topics.items() if k != previews} == {
        k: v for k, v in one.topics.items() if k != previews
    }  # every message, once
    # the 2 Hz depth previews run on each chunk's own clock: at most one more per chunk boundary
    assert one.topics[previews] <= joined.topics[previews] <= one.topics[previews] + 2
    depth = sorted(raw.log_time_ns for raw in joined.raw_messages([depth_topic("rtsmono-xs")]))
    assert depth == sorted(raw.log_time_ns for raw in one.raw_messages([depth_topic("rtsmono-xs")]))  # every frame
    for a, b in zip(joined.frames(["rtsmono-xs"], truth=False), one.frames(["rtsmono-xs"], truth=False)):
        # the same network on the same frames (batched otherwise: within the depth codec's 0.1 % and float noise)
        np.testing.assert_allclose(a.depths["rtsmono-xs"], b.depths["rtsmono-xs"], rtol=0.01)
    times = [raw.log_time_ns for raw in joined.raw_messages()]
    assert times == sorted(times)  # the chunks joined in log-time order
    stats = [json.loads(m.raw.data) for m in joined.messages([stats_topic("rtsmono-xs")])]
    assert [s["frames_in"] for s in stats] == list(range(1, 31))  # counted on across the chunks
