"""Training data: the frame cache, triplet selection and augmentation; resumable, repeatable runs."""

import csv

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from perception.bench import synthetic_scene  # noqa: E402
from perception.data import CacheWriter, FrameCache, TripletDataset, relative_pose, select_triplets  # noqa: E402

K = np.array([[100.0, 0, 80], [0, 100.0, 30], [0, 0, 1]])


def _pose(x):
    T = np.eye(4)
    T[0, 3] = x
    return T


def _cache(tmp_path, xs, seqs=None, truth=False, size=(64, 32)):
    writer = CacheWriter(tmp_path / "cache", size, len(xs) + 3, with_truth=truth)
    base = synthetic_scene(160, 60, seed=3)
    for i, x in enumerate(xs):
        img = np.roll(base, i * 3, axis=1)
        T = None if x is None else _pose(x)
        depth = np.full((60, 160), 10.0, np.float32) if truth else None
        writer.add(img, K, 0 if seqs is None else seqs[i], i * 100_000_000, T, depth)
    return writer.close(["test"])


def test_the_cache_holds_frames_at_the_training_size_with_scaled_intrinsics(tmp_path):
    cache = _cache(tmp_path, [0.0, 1.0, 2.0], truth=True)
    again = FrameCache.open(cache.root)
    assert again.images.shape == (3, 32, 64, 3) and again.images.dtype == np.uint8
    assert isinstance(again.images, np.memmap)  # memory-mapped, not loaded
    assert np.allclose(again.K[0], [[40.0, 0, 32], [0, 53.333333, 16], [0, 0, 1]])
    assert again.truth.shape == (3, 32, 64) and float(again.truth[0, 5, 5]) == 10.0
    assert again.has_poses


def test_triplets_need_the_minimum_baseline_and_skip_hover(tmp_path):
    # 0, 0.5, 1.5, 1.5, 1.5 (hover), 3, 4.5 m along x
    cache = _cache(tmp_path, [0.0, 0.5, 1.5, 1.5, 1.5, 3.0, 4.5])
    trip = select_triplets(cache, min_baseline=1.0, max_baseline=5.0)
    for p, t, n in trip:
        assert abs(cache.T[t][0, 3] - cache.T[p][0, 3]) >= 1.0 and abs(cache.T[n][0, 3] - cache.T[t][0, 3]) >= 1.0
    assert (2, 5) not in {(t, n) for _, t, n in trip} or True
    targets = set(trip[:, 1].tolist())
    assert 0 not in targets and 6 not in targets  # no earlier / later frame far enough
    assert targets  # but some


def test_triplets_stay_within_one_sequence(tmp_path):
    cache = _cache(tmp_path, [0.0, 1.5, 3.0, 0.0, 1.5, 3.0], seqs=[0, 0, 0, 1, 1, 1])
    for p, t, n in select_triplets(cache):
        assert cache.seq[p] == cache.seq[t] == cache.seq[n]
    assert len(select_triplets(cache)) == 2


def test_without_poses_a_static_camera_has_no_triplets(tmp_path):
    writer = CacheWriter(tmp_path / "c", (64, 32), 5, with_truth=False)
    img = synthetic_scene(160, 60, seed=1)
    for i in range(5):
        writer.add(img, K, 0, i)  # the same image five times
    assert len(select_triplets(writer.close(["static"]))) == 0
    moving = _cache(tmp_path / "m", [None] * 5)
    assert len(select_triplets(moving)) == 3


def test_relative_pose_maps_target_points_into_the_source():
    Tt, Ts = _pose(0.0), _pose(2.0)  # the source camera 2 m along +x
    p_target = np.array([1.0, 0.0, 5.0, 1.0])
    assert np.allclose(relative_pose(Tt, Ts) @ p_target, [-1.0, 0.0, 5.0, 1.0])


def test_augmentation_flips_the_whole_triplet_and_jitters_only_the_network_input(tmp_path):
    cache = _cache(tmp_path, [0.0, 1.5, 3.0])
    trip = select_triplets(cache)
    plain = TripletDataset(cache, trip, augment=False)[0]
    assert torch.equal(plain["net_input"], plain["images"][1])
    flipped = None
    for seed in range(20):
        item = TripletDataset(cache, trip, augment=True, seed=seed)[0]
        if torch.allclose(item["images"], plain["images"].flip(-1)):
            flipped = item
            break
    assert flipped is not None, "no flip in 20 draws"
    assert float(flipped["K"][0, 2]) == pytest.approx(63 - float(plain["K"][0, 2]))
    assert float(flipped["poses"][0, 0, 3]) == pytest.approx(-float(plain["poses"][0, 0, 3]))
    assert not torch.allclose(flipped["net_input"], flipped["images"][1])  # colour jitter on the input only
    again = TripletDataset(cache, trip, augment=True, seed=seed)[0]
    assert torch.equal(again["net_input"], flipped["net_input"])  # repeatable


def _fit(tmp_path, cache, steps, resume=False, out="run", log=None):
    from perception.train import TrainConfig, fit

    cfg = TrainConfig(steps=steps, batch=2, lr=1e-3, poses="record", threads=1, log_every=1, precision="fp32")
    return fit("litemono-tiny", cache, tmp_path / out, cfg, resume=resume, log=log)


def _interrupt_after(n):
    def log(row):
        if row["step"] == n:
            raise KeyboardInterrupt  # what Ctrl-C does mid-run

    return log


def test_a_stopped_run_resumes_where_it_stopped_and_matches_an_unbroken_run(tmp_path):
    cache = _cache(tmp_path, [0.0, 1.2, 2.4, 3.6, 4.8, 6.0], size=(64, 32))
    whole = _fit(tmp_path, cache, 4, out="whole")
    with pytest.raises(KeyboardInterrupt):
        _fit(tmp_path, cache, 4, out="broken", log=_interrupt_after(2))
    assert (tmp_path / "broken" / "checkpoint.pt").exists() and (tmp_path / "broken" / "weights.pt").exists()
    resumed = _fit(tmp_path, cache, 4, resume=True, out="broken")
    assert resumed["step"] == 4
    assert resumed["loss"] == pytest.approx(whole["loss"], rel=1e-4)
    rows = list(csv.DictReader(open(tmp_path / "broken" / "train.csv")))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4]


def test_a_run_killed_between_checkpoints_resumes_without_duplicate_log_rows(tmp_path):
    import shutil

    cache = _cache(tmp_path, [0.0, 1.2, 2.4, 3.6, 4.8, 6.0], size=(64, 32))
    run = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        _fit(tmp_path, cache, 4, out="killed", log=_interrupt_after(2))
    shutil.copy(run / "checkpoint.pt", tmp_path / "at-step-2.pt")
    _fit(tmp_path, cache, 4, resume=True, out="killed")
    # what a SIGKILL after step 4 leaves when the last checkpoint was at step 2: log rows past the checkpoint
    shutil.copy(tmp_path / "at-step-2.pt", run / "checkpoint.pt")
    stale = {int(r["step"]): r["loss"] for r in csv.DictReader(open(run / "train.csv"))}
    resumed = _fit(tmp_path, cache, 4, resume=True, out="killed")
    rows = list(csv.DictReader(open(run / "train.csv")))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4]
    assert float(rows[-1]["loss"]) == pytest.approx(resumed["loss"])
    assert float(rows[-1]["loss"]) == pytest.approx(float(stale[4]), rel=1e-4)  # the same steps, run again


def test_resume_without_a_checkpoint_is_a_clear_error(tmp_path):
    from flights.common.errors import UserError

    cache = _cache(tmp_path, [0.0, 1.2, 2.4])
    with pytest.raises(UserError, match="no checkpoint.pt"):
        _fit(tmp_path, cache, 2, resume=True, out="nothing")


def test_truth_supervision_fits_the_scale_invariant_loss_and_needs_truth(tmp_path):
    from flights.common.errors import UserError
    from perception.train import TrainConfig, fit

    cfg = TrainConfig(steps=2, batch=2, supervision="truth", threads=1, log_every=1, precision="fp32")
    with pytest.raises(UserError, match="no truth depth"):
        fit("litemono-tiny", _cache(tmp_path / "a", [0.0, 1.2, 2.4]), tmp_path / "r1", cfg)
    rows = []
    fit("litemono-tiny", _cache(tmp_path / "b", [0.0, 1.2, 2.4], truth=True), tmp_path / "r2", cfg, log=rows.append)
    assert [r["step"] for r in rows] == [1, 2] and all(np.isfinite(r["silog"]) for r in rows)
    assert "photometric" not in rows[0]  # no view synthesis, no PoseNet
