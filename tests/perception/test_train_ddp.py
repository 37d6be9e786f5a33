"""Data-parallel training (``uavdepth train --workers N``): two real DDP ranks (Ray Train, gloo) against one process.

The two setups see the same global batches (every rank draws the single
process's permutation and takes its half of each batch; augmentation is keyed
by sample) and average the same gradients, and BatchNorm statistics are synced
over the ranks (RTS-Mono-XS's encoder and the PoseNet have BatchNorm).  Not
exact, hence the tolerances below: the cross-scale consistency term is a masked
mean per rank, so DDP optimises the mean of the two halves' masked means, not
the masked mean over all pixels (the largest difference: ~0.7 % of that term at
step 1, ~0.2 % of the total loss); auto-masking's 1e-5 tie-break noise and
stochastic depth draw from each rank's own RNG; float sums run in another order.
The photometric and smoothness terms of step 1 (the same weights, before any
update) see none of that and match to ~1e-6; without synced BatchNorm the
smoothness term alone differed by 5e-3 and the step-2 loss by 6 %.
"""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from perception.bench import synthetic_scene  # noqa: E402
from tests.conftest import run_cli  # noqa: E402

STEPS, BATCH = 4, 4
# Relative differences allowed between 2 ranks and 1 process.  Step 1's photometric and smoothness terms: measured
# 6e-7 and 1e-7.  The total loss of every step: measured at most 7e-3 (steps 1-6 with lr 1e-3; the masked-mean
# difference of the consistency term, fed back through the Adam updates).
TERMS_RTOL, LOSS_RTOL = 1e-5, 2e-2


def _cache(root):
    from perception.data import CacheWriter
    from perception.train import intrinsics_matrix

    base = synthetic_scene(160, 40, seed=7)
    writer = CacheWriter(root, (64, 32), 10, with_truth=False)
    for i in range(10):  # a camera panning sideways, no poses: the PoseNet learns the motion
        writer.add(np.roll(base, 3 * i, axis=1), intrinsics_matrix(160, 40), 0, i)
    return writer.close(["pan"])


@pytest.fixture(scope="module")
def embedded_ray():
    # imported here, not at collection: Ray's native runtime stays out of pytest's process until this module runs
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")  # not a cluster of others
    yield
    ray.shutdown()


@pytest.mark.slow
def test_two_ddp_workers_train_like_one_process_with_the_same_global_batch(tmp_path, embedded_ray):
    from perception.train import TrainConfig, fit
    from perception.train_ddp import fit_distributed

    cache = _cache(tmp_path / "cache")
    cfg = TrainConfig(steps=STEPS, batch=BATCH, lr=1e-3, precision="fp32", threads=2, log_every=1)
    single, ddp = [], []
    fit("rtsmono-xs", cache, tmp_path / "one", cfg, log=single.append)
    last = fit_distributed("rtsmono-xs", cache, tmp_path / "two", cfg, workers=2, log=ddp.append)

    one, two = np.array([r["loss"] for r in single]), np.array([r["loss"] for r in ddp])
    print("single-process losses", one.tolist(), "\n2-worker DDP losses  ", two.tolist())
    assert [r["step"] for r in ddp] == list(range(1, STEPS + 1))
    for term in ("photometric", "smooth"):
        assert ddp[0][term] == pytest.approx(single[0][term], rel=TERMS_RTOL), term
    np.testing.assert_allclose(two, one, rtol=LOSS_RTOL)
    assert not np.allclose(one, one[0], rtol=1e-3)  # the runs trained: the loss moved, so the match says something

    # both ranks ran, on half the batch each, and DDP kept their weights identical
    ranks = last["ranks"]
    assert [(r["rank"], r["world"], r["steps"], r["samples"]) for r in ranks] == [
        (0, 2, STEPS, STEPS * BATCH // 2),
        (1, 2, STEPS, STEPS * BATCH // 2),
    ]
    assert ranks[0]["checksum"] == pytest.approx(ranks[1]["checksum"], rel=1e-9, abs=1e-9)
    run = json.loads((tmp_path / "two" / "run.json").read_text())
    assert run["distributed"]["workers"] == 2 and run["distributed"]["batch_per_worker"] == BATCH // 2
    assert run["distributed"]["sync_batchnorm"] > 0  # the encoder's and the PoseNet's BatchNorm layers
    assert run["config"]["threads"] == 1  # 2 threads shared by 2 workers

    # the same files as a single-process run
    for name in ("checkpoint.pt", "weights.pt", "run.json", "train.csv"):
        assert (tmp_path / "two" / name).exists(), name
    lines = (tmp_path / "two" / "train.csv").read_text().splitlines()
    assert len(lines) == 1 + STEPS  # one header, one row per step: rank 1 wrote nothing
    # (weights are not compared element by element: Adam turns float-noise gradients of ~1e-9 into full lr steps)

    # resume (rank 0 reads the checkpoint, both ranks load it) two more steps; so does the single-process run
    more = TrainConfig(steps=STEPS + 2, batch=BATCH, lr=1e-3, precision="fp32", threads=2, log_every=1)
    single, ddp = [], []
    fit("rtsmono-xs", cache, tmp_path / "one", more, resume=True, log=single.append)
    fit_distributed("rtsmono-xs", cache, tmp_path / "two", more, workers=2, resume=True, log=ddp.append)
    assert [r["step"] for r in ddp] == [STEPS + 1, STEPS + 2]
    print("resumed: single", [r["loss"] for r in single], "DDP", [r["loss"] for r in ddp])
    np.testing.assert_allclose([r["loss"] for r in ddp], [r["loss"] for r in single], rtol=LOSS_RTOL)
    run = json.loads((tmp_path / "two" / "run.json").read_text())
    assert run["sessions"][-1]["resumed_at_step"] == STEPS and run["sessions"][-1]["distributed"]["workers"] == 2


def test_a_global_batch_that_does_not_divide_among_the_workers_is_refused(tmp_path):
    out = run_cli("train", "--model", "rtsmono-xs", "--data", str(tmp_path), "--workers", "2", "--batch", "3")
    assert out.returncode == 2, out.stderr
    assert "--batch 3 is the global batch" in out.stderr and "--workers 2" in out.stderr
    assert "Traceback" not in out.stderr
