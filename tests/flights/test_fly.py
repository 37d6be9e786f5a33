"""uavdepth fly: the end-to-end simulated flight, and the ways a flight ends badly but cleanly."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from flights.common.net import free_port
from flights.poses import PoseBuffer
from flights.record import RecordReader
from tests.helpers import LiveViewer, free_tcp_port, wait_for

SHORT_SPEC = """
name: e2e-short
mission:
  home: {{lat: 47.397742, lon: 8.545594, alt: 488.0}}
  cruise_speed: 8.0
  route:
    - {{type: takeoff, alt: 12}}
    - {{type: waypoint, north: 40, east: 0, alt: 12}}
    - {{type: waypoint, north: 0, east: 10, alt: 12}}
    - {{type: land}}
vehicle:
  connect: {connect}
  connect_timeout: {timeout}
  sim: {sim}
camera:
  source: {camera}
  width: 160
  height: 96
  rate_hz: 10
perception:
  models: [rtsmono-xs]
record:
  out: out/e2e
"""


def _video(path, n=40):
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (160, 96))
    for i in range(n):
        out.write(np.full((96, 160, 3), (i * 6) % 255, np.uint8))
    out.release()
    return path


def test_unknown_model_fails_before_anything_starts(cli, tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text(SHORT_SPEC.format(connect="udpin://127.0.0.1:9", timeout=1, sim="null", camera="0"))
    r = cli("fly", str(spec), "--models", "nosuchmodel", "--out", str(tmp_path / "o"), timeout=120)
    assert r.returncode == 2, r.stderr
    assert "unknown model 'nosuchmodel'" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "record.mcap").exists()


def test_no_autopilot_ends_in_one_message_and_keeps_the_record(cli, tmp_path):
    """A dead link (nobody on the port): exit 2, one line, and the frames already recorded are kept."""
    video = _video(tmp_path / "cam.avi")
    port = free_port()
    spec = tmp_path / "s.yaml"
    spec.write_text(SHORT_SPEC.format(connect=f"udpin://127.0.0.1:{port}", timeout=2, sim="null", camera=video)
                    + "  compression: zstd\n")  # fmt: skip
    r = cli("fly", str(spec), "--models", "none", "--out", str(tmp_path / "o"), timeout=120)
    assert r.returncode == 2, r.stderr
    assert "no heartbeat" in r.stderr and f"127.0.0.1:{port}" in r.stderr
    assert "Traceback" not in r.stderr
    rec = RecordReader(tmp_path / "o" / "record.mcap")
    assert rec.complete
    assert rec.metadata["uavdepth"]["kind"] == "fly"
    assert "e2e-short" in rec.metadata["spec"]["yaml"]
    assert rec.frame_count > 0  # the camera ran while we waited for the autopilot
    assert rec.metadata["summary"]["end_reason"].startswith("failed")
    assert _chunk_compressions(tmp_path / "o" / "record.mcap") == {"zstd"}  # record.compression was honoured
    # The same command again: the failed flight's record is in the way, and says what it holds; --force replaces it
    first_written = (tmp_path / "o" / "record.mcap").stat().st_mtime_ns
    again = cli("fly", str(spec), "--models", "none", "--out", str(tmp_path / "o"), timeout=120)
    assert again.returncode == 2 and "Traceback" not in again.stderr
    assert f"{rec.frame_count} frames that ended 'failed" in again.stderr and "--force" in again.stderr
    forced = cli("fly", str(spec), "--models", "none", "--out", str(tmp_path / "o"), "--force", timeout=120)
    assert forced.returncode == 2 and "no heartbeat" in forced.stderr  # still nobody there, but it flew again
    assert (tmp_path / "o" / "record.mcap").stat().st_mtime_ns > first_written
    assert RecordReader(tmp_path / "o" / "record.mcap").complete


def _chunk_compressions(path) -> set[str]:
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        return {r.compression for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)}


@pytest.mark.slow
def test_the_same_spec_flies_an_ardupilot_flavoured_sim(cli, tmp_path):
    """vehicle.sim.flavour: ardupilot — the flight goes through the same driver to a vehicle that shows as ArduCopter."""
    spec = tmp_path / "s.yaml"
    sim = "{speed: 4, seed: 3, flavour: ardupilot}"
    spec.write_text(SHORT_SPEC.format(connect="udpin://127.0.0.1:14540", timeout=30, sim=sim, camera="sim"))
    out = tmp_path / "o"
    # This flight also streams live: a WebSocket client speaking the Foxglove SDK protocol watches it.
    port = free_tcp_port()
    viewer = LiveViewer(port)
    viewer.start()
    r = cli("fly", str(spec), "--sim", "--models", "none", "--out", str(out), "--timeout", "80",
            "--live", "--live-port", str(port), timeout=150)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    viewer.join(30)
    # every channel the flight advertised reached the client: camera, truth, poses, /tf, telemetry, events, GPS
    assert viewer.error is None, viewer.error
    assert {"/camera/image", "/pose", "/tf", "/telemetry", "/mission/events", "/gps"} <= set(viewer.advertised)
    missing = set(viewer.advertised) - set(viewer.received)
    assert not missing, f"advertised but never received: {missing}; received {viewer.received}"
    # the live view had the images at most at --live-rate's default 5 Hz of wall time; the record has them all
    rec_images = RecordReader(out / "record.mcap").topics["/camera/image"]
    assert viewer.received["/camera/image"] < rec_images, (viewer.received, rec_images)
    rec = RecordReader(out / "record.mcap")
    assert rec.complete and rec.metadata["summary"]["end_reason"] == "mission complete, landed"
    events = [m.decoded for m in rec.messages(["/mission/events"])]
    reached = [e["route_index"] for e in events if e["kind"] == "item_reached" and e.get("route_index") is not None]
    # takeoff, cruise speed, both waypoints and the land item, by the route's own numbering (ArduPilot's home item 0
    # not counted: it is no route item)
    assert reached == [0, 1, 2, 3, 4], events
    assert any(e["text"] == "mode MISSION" for e in events)


@pytest.mark.slow
def test_end_to_end_simulated_flight(cli, tmp_path):
    spec = tmp_path / "s.yaml"
    # The estimator's origin 35 m north and 20 m west of home, as on a real PX4 powered on away from where it
    # arms: the record's poses must still be local NED at home, where the sim's truth is.
    sim = '{speed: 4, seed: 3, estimator_origin: "35,-20"}'
    spec.write_text(SHORT_SPEC.format(connect="udpin://127.0.0.1:14540", timeout=30, sim=sim, camera="sim"))
    out = tmp_path / "o"
    r = cli("fly", str(spec), "--sim", "--out", str(out), "--timeout", "55", timeout=100)
    assert r.returncode == 0, r.stdout + r.stderr
    # the live status line (a plain line every few seconds when stdout is not a terminal)
    status = [line for line in r.stdout.splitlines() if line.startswith("status: ")]
    assert status and all(k in status[-1] for k in ("height", "frames", "depth", "FPS", "dropped")), r.stdout
    assert any(line.startswith(("status: MISSION", "status: TAKEOFF", "status: HOLD")) for line in status), status
    rec = RecordReader(out / "record.mcap")
    assert rec.complete
    for topic in ("/camera/image", "/camera/calibration", "/tf", "/pose", "/gps", "/telemetry",
                  "/depth/rtsmono-xs", "/depth/rtsmono-xs/stats", "/depth/rtsmono-xs/preview", "/truth/depth",
                  "/truth/depth/preview", "/truth/pose", "/mission/events", "/mission/route"):  # fmt: skip
        assert rec.topics.get(topic, 0) > 0, topic
    assert {"uavdepth", "spec", "software", "camera", "model/rtsmono-xs", "summary"} <= set(rec.metadata)
    assert rec.meta_json("world_frame", "frame") == "local NED at home"
    # base_link -> camera carries the spec's mount (camera.mount defaults: 0.15 m forward, 0.05 m down)
    cam_tf = next(m.decoded for m in rec.messages(["/tf"]) if m.decoded.child_frame_id == "camera")
    t = cam_tf.translation
    assert (t.x, t.y, t.z) == pytest.approx((0.15, 0.0, 0.05)), t
    # log times are wall-clock epoch nanoseconds of the flight (sim time moved to when the sim started)
    assert abs(rec.start_ns - time.time_ns()) < 86_400 * 10**9 and rec.end_ns - rec.start_ns < 600 * 10**9
    assert np.allclose(rec.meta_json("world_frame", "estimator_origin_ned_m"), [35.0, -20.0, 0.0], atol=0.05)
    frames = list(rec.frames(truth=False))
    # The camera starts before the autopilot link does (frames are recorded while MAVSDK connects), so the
    # first frames have no pose; how many depends on how fast this machine brings the link up.  From the
    # first telemetry sample on, every frame must carry a pose.
    first_posed = next(i for i, f in enumerate(frames) if f.pose is not None)
    assert first_posed < len(frames) // 2, f"telemetry only began at frame {first_posed} of {len(frames)}"
    # /pose and /truth/pose: same world frame (local NED at home), stamped with the frame's capture time
    with_both = [f for f in frames[first_posed:] if f.pose is not None and f.truth_pose is not None]
    assert len(with_both) >= 0.99 * len(frames[first_posed:])
    err = np.array([np.linalg.norm(f.pose[0] - f.truth_pose[0]) for f in with_both])
    # The target: within 1 m p95 with the sim's default sensor noise.  What is left is the sim
    # estimator's own error (GPS wander, 0.5-0.75 m p95 in flight); the timing is checked exactly below.
    print(f"p95 pose error {np.percentile(err, 95):.3f} m over {len(err)} frames")
    assert np.percentile(err, 95) < 1.0, f"p95 pose error {np.percentile(err, 95):.2f} m"
    # Stamped with the frame's capture time: every /pose and /truth/pose message carries its image's time.
    image_times = {f.t_ns for f in frames}
    for m in rec.messages(["/pose", "/truth/pose"]):
        stamp = m.decoded.timestamp.seconds * 1_000_000_000 + m.decoded.timestamp.nanos
        assert stamp == m.log_time_ns and m.log_time_ns in image_times
    # interpolation adds no error of its own: truth itself, sampled every other frame (5 Hz), through the
    # same pose buffer, reproduces the frames in between.  At 5 Hz the chord of a real trajectory (gusts,
    # braking: ~5 m/s² p95) is a few cm; flight telemetry comes at 30-50 Hz, 40-100x less again.
    buf = PoseBuffer(horizon_s=1e9)
    for f in with_both[::2]:
        buf.add(f.t_ns, *f.truth_pose)
    between = [
        f for a, f, b in zip(with_both[0::2], with_both[1::2], with_both[2::2]) if b.t_ns - a.t_ns <= 250_000_000
    ]
    assert len(between) >= 20  # how many frames come 100 ms apart depends on the load (a busy CI host drops some)
    ierr = np.array([np.linalg.norm(buf.at(f.t_ns).position_ned - f.truth_pose[0]) for f in between])
    assert np.percentile(ierr, 95) < 0.1 and np.median(ierr) < 0.03, (np.median(ierr), np.percentile(ierr, 95))
    # drops are counted and add up
    s = rec.metadata["summary"]
    n_frames, n_inf, n_drop = int(s["frames"]), int(s["frames_inferred"]), int(s["frames_dropped"])
    assert n_frames == rec.frame_count == n_inf + n_drop
    assert sum(json.loads(s["poses"]).values()) == n_frames  # each frame: interpolated, extrapolated or none
    assert rec.topics["/depth/rtsmono-xs"] == n_inf
    last = [f.stats["rtsmono-xs"] for f in frames if "rtsmono-xs" in f.stats][-1]
    assert last["frames_inferred"] == n_inf and last["frames_in"] == n_frames
    _layout_matches_the_record(rec)
    # the planned route for Foxglove's 3D panel: the path's corners in the world frame, labelled by item
    from flights.spec import load_spec
    from mission import route_from_spec

    path = route_from_spec(load_spec(spec).mission).path()
    drawn = [m.decoded.entities[0] for m in rec.messages(["/mission/route"])]
    assert drawn and all(e.frame_id == "world" and e.id == "route" for e in drawn)
    got = np.array([[p.x, p.y, p.z] for p in drawn[-1].lines[0].points])
    np.testing.assert_allclose(got, [v.ned for v in path], atol=1e-6)
    assert [t.text for t in drawn[-1].texts][:2] == ["home", "0 takeoff"]


def _layout_matches_the_record(rec) -> None:
    """docs/foxglove/uavdepth.json opens this record: every topic, message path and frame it names is in it."""
    from pathlib import Path

    layout = json.loads((Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "uavdepth.json").read_text())
    topics, paths, frames = set(), set(), set()
    for cfg in layout["configById"].values():
        mode = cfg.get("imageMode", {})
        topics |= {mode[k] for k in ("imageTopic", "calibrationTopic") if k in mode}
        topics |= set(cfg.get("topics", {})) | ({cfg["topicPath"]} if "topicPath" in cfg else set())
        paths |= {p["value"] for p in cfg.get("paths", [])}
        frames |= {cfg["followTf"]} if "followTf" in cfg else set()
        frames |= {layer["frameId"] for layer in cfg.get("layers", {}).values() if "frameId" in layer}
    topics |= {p.split(".")[0] for p in paths}
    assert topics <= set(rec.topics), topics - set(rec.topics)
    telemetry = [m.decoded for m in rec.messages(["/telemetry"])]
    for p in paths:
        key = p.split(".", 1)[1]
        assert any(key in t for t in telemetry), f"{p}: no /telemetry message has {key!r}"
    tf = {(m.decoded.parent_frame_id, m.decoded.child_frame_id) for m in rec.messages(["/tf"])}
    assert ("map", "world") in tf and ("world", "base_link") in tf and ("base_link", "camera") in tf
    assert frames <= {f for pair in tf for f in pair}
    # map is ENU: the vehicle's height above home is +z in map, where Foxglove draws it above the grid
    q = next(m.decoded.rotation for m in rec.messages(["/tf"]) if m.decoded.child_frame_id == "world")
    from flights.common.frames import quat_rotate

    up = quat_rotate((q.w, q.x, q.y, q.z), np.array([0.0, 0.0, -10.0]))  # 10 m up in NED
    assert np.allclose(up, [0.0, 0.0, 10.0])


def _start_fly(tmp_path, *extra):
    import os

    spec = tmp_path / "s.yaml"
    spec.write_text(SHORT_SPEC.format(connect="udpin://127.0.0.1:14540", timeout=30, sim="{speed: 2, seed: 5}", camera="sim"))  # fmt: skip
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "flights", "fly", str(spec), "--sim", "--out", str(out), "--models", "none", *extra],  # fmt: skip
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    return proc, out / "record.mcap"


def _wait_for_frames(proc, path, n=20, timeout=60.0):
    """Read the record while it is being written (an unfinished file) until it holds ``n`` posed frames."""

    def posed_record():
        assert proc.poll() is None, proc.communicate()
        if path.exists():
            try:
                r = RecordReader(path)
                if r.topics.get("/pose", 0) >= n:
                    return r
            except Exception:
                pass
        return None

    return wait_for(posed_record, timeout, f"{n} posed frames in the record", poll_s=0.5)


def _children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


def _gone(pid):
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split()[2] == "Z"


def test_a_lockstep_flight_gives_every_frame_depth_however_fast_the_sim_is_asked_to_run(cli, tmp_path):
    """At 16x a 10 Hz camera wants 160 depth maps a second; in lockstep the sim waits for the worker instead."""
    spec = tmp_path / "s.yaml"
    spec.write_text(SHORT_SPEC.format(connect="udpin://127.0.0.1:14540", timeout=30, sim="{speed: 16, seed: 3}",
                                      camera="sim"))  # fmt: skip
    out = tmp_path / "o"
    r = cli("fly", str(spec), "--sim", "--lockstep", "--out", str(out), "--timeout", "90", timeout=150)
    assert r.returncode == 0, r.stdout + r.stderr
    rec = RecordReader(out / "record.mcap")
    s = rec.metadata["summary"]
    assert int(s["frames"]) > 100 and int(s["frames_dropped"]) == 0 and int(s["frames_inferred"]) == int(s["frames"])
    assert rec.topics["/depth/rtsmono-xs"] == rec.frame_count == int(s["frames"])
    # and the camera skipped none: one frame every 100 ms of sim time, from the first to the last
    t = np.array([f.t_ns for f in rec.frames(truth=False)])
    assert (np.diff(t) == 100_000_000).all(), np.unique(np.diff(t))
    # the speed it ran at is said, as the sim's clock against the wall's: never more than was asked
    speed = float(s["sim_speed"])
    assert 0 < speed <= 16 * 1.05 and f"sim speed: {speed:.2f}x real time (asked 16x)" in r.stdout, r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_ctrl_c_or_sigterm_ends_the_flight_cleanly(tmp_path, sig):
    """SIGTERM is what systemd, docker and kill send: the same clean end as Ctrl-C, exit 128 + 15."""
    import signal

    from mcap.reader import make_reader

    proc, path = _start_fly(tmp_path)
    try:
        _wait_for_frames(proc, path)
        sims = _children(proc.pid)
        proc.send_signal(getattr(signal, sig))
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    reason = {"SIGINT": "interrupted", "SIGTERM": "terminated"}[sig]
    assert proc.returncode == {"SIGINT": 130, "SIGTERM": 143}[sig], err
    assert reason in out and "Traceback" not in err
    rec = RecordReader(path)
    assert rec.complete and rec.frame_count > 0
    assert rec.meta_json("summary", "end_reason").startswith(reason)
    with open(path, "rb") as f:  # the stock reader, which seeks to the index: footer, summary and index are there
        stock = make_reader(f)
        assert stock.get_summary().statistics.channel_message_counts
        assert sum(1 for _ in stock.iter_messages(topics=["/camera/image"])) == rec.frame_count
    assert "/depth/rtsmono-xs" not in rec.topics  # --models none: frames only
    assert all(_gone(p) for p in sims)


@pytest.mark.slow
def test_lost_link_ends_the_flight_with_the_record_closed(tmp_path):
    import os
    import signal

    proc, path = _start_fly(tmp_path)
    try:
        _wait_for_frames(proc, path)
        sims = _children(proc.pid)
        assert sims
        for pid in sims:
            os.kill(pid, signal.SIGSTOP)  # the vehicle goes silent
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 1, err
    assert "link lost" in out and "Traceback" not in err
    rec = RecordReader(path)
    assert rec.complete
    kinds = [m.decoded["kind"] for m in rec.messages(["/mission/events"])]
    assert "end" in kinds
    assert all(_gone(p) for p in sims)


@pytest.mark.slow
def test_sigkilled_flight_leaves_a_readable_record_and_no_sim(tmp_path):
    import signal
    import time

    proc, path = _start_fly(tmp_path)
    try:
        seen = _wait_for_frames(proc, path).frame_count
        sims = _children(proc.pid)
        time.sleep(1.0)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        proc.kill()
    rec = RecordReader(path)
    assert not rec.complete
    assert rec.frame_count >= seen  # everything already flushed is still there, and readable
    assert rec.metadata["uavdepth"]["kind"] == "fly"
    wait_for(lambda: all(_gone(p) for p in sims), 10, "the sim child to exit after a SIGKILLed fly", poll_s=0.2)


@pytest.mark.slow
def test_failsafe_is_recorded_and_ends_the_flight_cleanly(cli, tmp_path):
    """A battery failsafe mid-route: the autopilot returns home on its own; fly records it and ends landed."""
    spec = tmp_path / "s.yaml"
    # Below BAT_LOW_THR once the vehicle is on its way.  (The sim sends a heartbeat at once on every mode
    # change, so the failsafe's RTL is seen at any speed; speed 2 keeps the flight short and unhurried.)
    sim = '{speed: 2, seed: 2, faults: ["battery-drop@12"]}'
    spec.write_text(SHORT_SPEC.format(connect="udpin://127.0.0.1:14540", timeout=30, sim=sim, camera="sim"))
    out = tmp_path / "o"
    r = cli("fly", str(spec), "--sim", "--out", str(out), "--models", "none", "--timeout", "90", timeout=150)
    assert r.returncode == 0, r.stdout + r.stderr
    rec = RecordReader(out / "record.mcap")
    assert rec.complete and rec.frame_count > 0
    events = [m.decoded for m in rec.messages(["/mission/events"])]
    failsafes = [e for e in events if e["kind"] == "failsafe"]
    assert failsafes and "RETURN_TO_LAUNCH" in failsafes[0]["text"], "\n".join(map(str, events))
    assert rec.metadata["summary"]["end_reason"] == "landed and disarmed"
    assert not any(e["kind"] == "mission" and e["text"] == "mission complete" for e in events)
