"""replay: new record with the new depth and everything else; the original untouched; resumable."""

import hashlib

import numpy as np
import pytest

from flights.common.errors import UserError
from flights.compare import compare
from flights.record import RecordReader
from flights.record.codecs import DEPTH_MAX_REL_ERROR
from flights.replay import load_estimators, replay
from flights.synthetic import write_synthetic_record
from perception.registry import get_card

MODEL = "rtsmono-xs"


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


class Counting:
    """The real estimator, counting the frames it is asked for."""

    def __init__(self, est):
        self.est, self.card, self.frames = est, est.card, 0

    def infer_batch(self, images, batch_size=8):
        self.frames += len(images)
        return self.est.infer_batch(images, batch_size=batch_size)


@pytest.fixture(scope="module")
def estimator():
    return load_estimators([MODEL])[MODEL]


@pytest.fixture
def source(tmp_path):
    return write_synthetic_record(tmp_path / "flight.mcap", n_frames=10, models={"old": lambda d, r: d * 0.5})


def test_replay_adds_depth_and_carries_everything_over(source, estimator, tmp_path):
    before = _sha(source)
    est = Counting(estimator)
    out = replay(source, [MODEL], tmp_path / "new.mcap", batch=4, progress=False, estimators={MODEL: est})
    assert _sha(source) == before  # the original is byte-identical
    assert est.frames == 10
    src, new = RecordReader(source), RecordReader(out)
    assert new.complete
    for topic, n in src.topics.items():
        assert new.topics[topic] == n, topic
    assert new.topics[f"/depth/{MODEL}"] == 10 and new.topics[f"/depth/{MODEL}/stats"] == 10
    assert set(new.models) == {"old", MODEL}
    card = get_card(MODEL)
    assert new.meta_json(f"model/{MODEL}", "card")["weights"]["status"] == card.weights.status
    assert new.metadata[f"model/{MODEL}"]["input_size"] == "{}x{}".format(*card.input.size)  # none was asked for
    assert new.metadata["camera"] == src.metadata["camera"]
    frames = list(new.frames())
    w, h = card.input.size  # a model's depth is stored at the size its network saw the camera at
    assert all(MODEL in f.depths and f.depths[MODEL].shape == (h, w) for f in frames)
    assert all(np.isfinite(f.depths[MODEL]).all() for f in frames)
    res = compare(out, progress=False)  # metrics for each model against truth
    assert set(res.models) == {"old", MODEL}
    # 0.5×truth, median-scaled: exact but for the log16 codec's rounding of both (each within DEPTH_MAX_REL_ERROR)
    assert res.models["old"].overall["abs_rel"] == pytest.approx(0.0, abs=4 * DEPTH_MAX_REL_ERROR)
    assert res.models[MODEL].untrained is (get_card(MODEL).weights.status == "untrained")


def test_the_stored_network_size_map_scores_as_the_camera_size_depth_would(source, estimator, tmp_path):
    """Storing a model's map at its network's size loses nothing: compare scores it as it scored camera-size depth."""
    from perception.metrics import eigen_metrics

    out = replay(source, [MODEL], tmp_path / "new.mcap", batch=4, progress=False, estimators={MODEL: estimator})
    frames = list(RecordReader(out).frames())
    for f in frames:  # the stored map is the runtime's native_m, within the codec's bound
        want = estimator.infer(f.image).native_m
        np.testing.assert_allclose(f.depths[MODEL], want, rtol=DEPTH_MAX_REL_ERROR * 1.01, atol=0)
    by_frame = []
    for f in frames:  # what the record held before: the runtime's depth at camera resolution
        depth = estimator.infer(f.image).depth_m
        assert depth.shape == f.truth_depth.shape != f.depths[MODEL].shape
        by_frame.append(eigen_metrics(depth, f.truth_depth)["abs_rel"])  # median-scaled, 80 m cap, as compare
    scored = compare(out, progress=False).models[MODEL].overall["abs_rel"]
    assert scored == pytest.approx(float(np.mean(by_frame)), rel=0.01)


def test_interrupted_replay_resumes_without_redoing_frames(source, estimator, tmp_path, capfd):
    out = tmp_path / "new.mcap"
    first = Counting(estimator)
    partial = replay(source, [MODEL], out, batch=2, progress=False, estimators={MODEL: first}, stop_after=4)
    assert partial.name == "new.mcap.partial" and not out.exists()
    # Simulate a crash as well: cut the partial file's tail off.
    data = partial.read_bytes()
    partial.write_bytes(data[: len(data) - 200])
    second = Counting(estimator)
    replay(source, [MODEL], out, batch=2, progress=False, estimators={MODEL: second})
    assert first.frames == 4 and 0 < second.frames < 10  # frames kept from the partial file were not inferred again
    # and it says so, with the frame it goes on from
    kept = 10 - second.frames
    assert (
        f"resuming {partial}: {kept} of 10 frames already have their depth; going on from frame {kept + 1}"
        in capfd.readouterr().err
    )
    new = RecordReader(out)
    assert new.complete and not partial.exists()
    assert new.topics["/camera/image"] == 10 and new.topics[f"/depth/{MODEL}"] == 10
    assert [f.t_ns for f in new.frames()] == [f.t_ns for f in RecordReader(source).frames()]


def test_a_partial_replay_of_another_record_is_not_resumed(source, estimator, tmp_path):
    """replay A --out X, interrupted, then replay B --out X: X must not end up with A's frames labelled as B."""
    other = write_synthetic_record(tmp_path / "other.mcap", n_frames=12)
    out = tmp_path / "new.mcap"
    partial = replay(source, [MODEL], out, batch=2, progress=False, estimators={MODEL: estimator}, stop_after=4)
    before = _sha(partial)
    with pytest.raises(UserError, match=r"is a replay of .*flight\.mcap with rtsmono-xs, not of .*other\.mcap"):
        replay(other, [MODEL], out, batch=2, progress=False, estimators={MODEL: estimator})
    assert _sha(partial) == before and not out.exists()  # refused, and nothing lost
    with pytest.raises(UserError, match="not of .*flight\\.mcap with old"):  # same record, other models
        replay(source, ["old"], out, progress=False, estimators={"old": estimator})
    replay(source, [MODEL], out, batch=2, progress=False, estimators={MODEL: estimator})  # the right one resumes
    assert RecordReader(out).topics[f"/depth/{MODEL}"] == 10


def test_a_resume_after_a_cut_between_depth_and_stats_keeps_every_stats_message(source, estimator, tmp_path):
    """SIGKILL can fall between a frame's depth and its stats; the resumed record must still have both for each."""
    from flights.record import RecordWriter

    out = tmp_path / "new.mcap"
    partial = replay(source, [MODEL], out, batch=2, progress=False, estimators={MODEL: estimator}, stop_after=4)
    reader = RecordReader(partial)
    raws = list(reader.sorted_raw_messages())
    last_stats = max(i for i, r in enumerate(raws) if r.topic == f"/depth/{MODEL}/stats")
    cut = tmp_path / "cut.mcap"
    with RecordWriter(cut, block_when_full=True) as w:  # the same partial, its last stats message never written
        for name, values in reader.metadata.items():
            w.write_metadata(name, values)
        for r in raws[:last_stats]:
            w.log_raw(r)
    cut.replace(partial)
    replay(source, [MODEL], out, batch=2, progress=False, estimators={MODEL: estimator})
    new = RecordReader(out)
    assert new.topics[f"/depth/{MODEL}"] == 10 and new.topics[f"/depth/{MODEL}/stats"] == 10
    stats_t = [m.log_time_ns for m in new.raw_messages([f"/depth/{MODEL}/stats"])]
    assert stats_t == [f.t_ns for f in RecordReader(source).frames()]


def test_bad_input(source, tmp_path):
    with pytest.raises(UserError, match="is the source record"):
        replay(source, [MODEL], source, progress=False)
    with pytest.raises(UserError, match="nosuchmodel"):
        replay(source, ["nosuchmodel"], tmp_path / "x.mcap", progress=False)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"nope")
    with pytest.raises(UserError, match="not an MCAP"):
        replay(bad, [MODEL], tmp_path / "y.mcap", progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_ctrl_c_or_sigterm_then_the_same_command_resumes(tmp_path, sig):
    import signal
    import subprocess
    import sys
    import time

    src = write_synthetic_record(tmp_path / "f.mcap", n_frames=30, size=(160, 96))
    out = tmp_path / "new.mcap"
    cmd = [sys.executable, "-m", "flights", "replay", str(src), "--models", MODEL, "--out", str(out), "--batch", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = tmp_path / "new.mcap.partial"
    deadline = time.time() + 60
    while time.time() < deadline and not (partial.exists() and partial.stat().st_size > 60_000):
        time.sleep(0.1)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == {"SIGINT": 130, "SIGTERM": 143}[sig], err
    assert "run the same command again to resume" in err and "Traceback" not in err
    assert partial.exists() and not out.exists()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    new = RecordReader(out)
    assert new.topics["/camera/image"] == 30 and new.topics[f"/depth/{MODEL}"] == 30
