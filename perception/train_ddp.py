"""Data-parallel training: :func:`perception.train.fit` as PyTorch DDP through Ray Train (``uavdepth train --workers N``).

:func:`fit_distributed` starts Ray (embedded on this machine, or joins the
cluster at ``address``) and runs ``N`` workers with
``ray.train.torch.TorchTrainer`` (backend gloo on CPU, nccl on CUDA); each
worker runs :func:`~perception.train.fit` as one rank (:class:`Rank`):

* **Sharding.** Every rank draws the single-process run's permutation of the
  triplets (seeded by ``(seed, epoch)``) and takes its contiguous slice of each
  step's global batch: rank ``r`` of ``N`` takes items ``r*B/N .. (r+1)*B/N``
  of it.  Together the ranks see exactly the global batch a single process
  would, and augmentation is keyed by ``(seed, epoch, item)``, so each sample
  is augmented alike; it is a DistributedSampler over triplets, not a split by
  record.  ``--batch`` stays the global batch.
* **Gradients** are averaged by DDP; every loss is a mean over a rank's equal
  share, so the average is the global batch's gradient.  BatchNorm layers
  become :class:`SyncBatchNorm2d` (statistics over the global batch; PyTorch's
  own SyncBatchNorm refuses CPU tensors).  What still differs from a single
  process: the masked means of the cross-scale term (per rank), the tie-break
  noise of auto-masking and stochastic depth (each rank's own torch RNG; rank 0
  keeps the single-process stream, rank ``r`` is seeded by ``(seed, r, step)``).
* **Files.** Rank 0 alone writes ``out/`` (``checkpoint.pt``, ``weights.pt``,
  ``run.json`` with a ``distributed`` entry, ``train.csv``, ``val.csv``, ``tb/``)
  and validates; on ``resume`` rank 0 reads the checkpoint and every rank loads
  it.  Logged losses are means over the ranks.  On a cluster, ``out`` and the
  frame caches must be at the same path on every node (a shared file system),
  and uavdepth installed there.
* Ctrl-C / SIGTERM on the driver asks rank 0 to stop; the ranks agree on the
  step, rank 0 saves, and :func:`fit_distributed` raises KeyboardInterrupt.
"""

from __future__ import annotations

import inspect
import os
import shutil
import tempfile
import threading
from dataclasses import asdict, replace
from pathlib import Path

from flights.common.errors import UserError


def _sync_bn_class():
    import torch
    import torch.distributed as dist

    class AllReduce(torch.autograd.Function):
        """Sum over the ranks; its gradient is the sum of the ranks' gradients (every rank's loss uses the sum)."""

        @staticmethod
        def forward(ctx, x):
            x = x.clone()
            dist.all_reduce(x)
            return x

        @staticmethod
        def backward(ctx, grad):
            grad = grad.clone()
            dist.all_reduce(grad)
            return grad

    class SyncBatchNorm2d(torch.nn.BatchNorm2d):
        """BatchNorm2d whose training statistics are over every rank's batch (gloo or nccl; autograd through them).

        Local mean and variance (float32, two-pass) are combined in float64 with
        one all-reduce; eval mode and a single rank are plain BatchNorm2d.
        """

        def forward(self, x):
            if not (self.training and dist.is_initialized() and dist.get_world_size() > 1):
                return super().forward(x)
            xf = x.float()
            var, mean = torch.var_mean(xf, dim=(0, 2, 3), correction=0)
            n = torch.full((1,), float(xf.numel() // xf.shape[1]), dtype=torch.float64, device=x.device)
            m64 = mean.double()
            tot = AllReduce.apply(torch.cat([m64 * n, (var.double() + m64**2) * n, n]))
            c, count = mean.numel(), tot[-1]
            g_mean = tot[:c] / count
            g_var = (tot[c : 2 * c] / count - g_mean**2).clamp_min(0)
            if self.track_running_stats:
                with torch.no_grad():
                    self.num_batches_tracked.add_(1)
                    f = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
                    self.running_mean.mul_(1 - f).add_(f * g_mean.float())
                    self.running_var.mul_(1 - f).add_(f * (g_var * count / (count - 1).clamp_min(1)).float())
            shape = (1, c, 1, 1)
            y = (xf - g_mean.float().view(shape)) * torch.rsqrt(g_var.float().view(shape) + self.eps)
            if self.affine:
                y = y * self.weight.view(shape) + self.bias.view(shape)
            return y.to(x.dtype)

    return SyncBatchNorm2d


def convert_batchnorm(module) -> int:
    """Turn every ``nn.BatchNorm2d`` of ``module`` into a :class:`SyncBatchNorm2d`, in place; returns how many.

    The class of each layer is swapped, not the layer: its parameters stay the
    ones the optimiser holds, and state-dict keys do not change.
    """
    import torch

    cls, n = _sync_bn_class(), 0
    for m in module.modules():
        if type(m) is torch.nn.BatchNorm2d:
            m.__class__ = cls
            n += 1
    return n


class Rank:
    """This process's place in the DDP group, and the few collectives :func:`perception.train.fit` needs."""

    def __init__(self, rank: int, world: int, backend: str, control=None):
        self.rank, self.world, self.backend, self.control = rank, world, backend, control
        self.trainer, self.batch_norms, self.steps, self.samples = None, 0, 0, 0

    def wrap(self, trainer, n_triplets: int) -> None:
        """Sync BatchNorm, DDP wrappers for the nets, this rank's own RNG stream; after any checkpoint is loaded."""
        import numpy as np
        import torch
        from torch.nn.parallel import DistributedDataParallel as DDP

        cfg = trainer.cfg
        if n_triplets < cfg.batch:
            raise UserError(f"--workers {self.world}: {n_triplets} triplets are fewer than one global batch "
                            f"({cfg.batch}); lower --batch")  # fmt: skip
        # buffers (BatchNorm's running statistics) need no broadcast per forward: the synced layers agree already
        sync = (
            "forward_sync_buffers"
            if "forward_sync_buffers" in inspect.signature(DDP).parameters
            else "broadcast_buffers"
        )
        opts = {sync: False, "find_unused_parameters": cfg.supervision == "truth"}
        if trainer.device.type == "cuda":
            opts["device_ids"] = [trainer.device.index or 0]
        for net in (trainer.net, trainer.pose_net):
            if net is not None:
                self.batch_norms += convert_batchnorm(net)
        trainer.model = DDP(trainer.net, **opts)  # broadcasts rank 0's weights (and --init) to every rank
        if trainer.pose_net is not None:
            trainer.pose_model = DDP(trainer.pose_net, **opts)
        trainer.world, trainer.reduce, self.trainer = self.world, self.mean, trainer
        if self.rank:
            seed = np.random.SeedSequence((cfg.seed, self.rank, trainer.step)).generate_state(1)[0]
            torch.manual_seed(int(seed))

    def describe(self) -> dict:
        b = self.trainer.cfg.batch
        return {"workers": self.world, "backend": self.backend, "batch_per_worker": b // self.world,
                "sync_batchnorm": self.batch_norms, "sharding": "each step's global batch split among the ranks"}  # fmt: skip

    def shard(self, ids):
        b = len(ids) // self.world
        mine = ids[self.rank * b : (self.rank + 1) * b]
        self.steps, self.samples = self.steps + 1, self.samples + len(mine)
        return mine

    def mean(self, tensor):
        import torch.distributed as dist

        tensor = tensor.clone()
        dist.all_reduce(tensor)
        return tensor / self.world

    def broadcast(self, obj):
        import torch.distributed as dist

        box = [obj]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def should_stop(self, local: bool) -> bool:
        """True on every rank when any rank was signalled or the driver asked rank 0 to stop."""
        import torch
        import torch.distributed as dist

        if self.control is not None and not self.control.empty():
            local = True
        flag = torch.tensor([float(local)], device=self.trainer.device)
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        return bool(flag.item())

    def checksum(self) -> float:
        """The sum of every trained parameter: the same on every rank when DDP kept them in step."""
        nets = [self.trainer.net, self.trainer.pose_net]
        return float(sum(float(p.detach().double().sum()) for net in nets if net is not None for p in net.parameters()))


def _worker(c: dict) -> None:
    """One Ray Train worker: :func:`perception.train.fit` as rank ``world_rank``; events go to the driver's queue."""
    import ray.train
    import ray.train.torch

    from perception.data import FrameCache
    from perception.train import TrainConfig, fit

    ctx = ray.train.get_context()
    rank, world, events = ctx.get_world_rank(), ctx.get_world_size(), c["events"]
    cfg = TrainConfig(**c["config"])
    if cfg.device.startswith("cuda"):
        cfg = replace(cfg, device=str(ray.train.torch.get_device()))
    me = Rank(rank, world, "nccl" if cfg.device.startswith("cuda") else "gloo", c["control"] if rank == 0 else None)
    val = FrameCache.open(c["val"]) if c["val"] and rank == 0 else None
    log = (lambda row: events.put(("row", row))) if rank == 0 else None
    last, stopped = None, False
    try:
        last = fit(c["name"], FrameCache.open(c["cache"]), c["out"], cfg, val_cache=val, resume=c["resume"],
                   init=c["init"], log=log, min_baseline=c["min_baseline"], run_args=c["run_args"], dist=me)  # fmt: skip
    except UserError as err:
        events.put(("error", str(err)))
        raise
    except KeyboardInterrupt:
        stopped = True
    events.put(("done", {"rank": rank, "world": world, "steps": me.steps, "samples": me.samples,
                         "checksum": me.checksum(), "stopped": stopped, "result": last}))  # fmt: skip


def fit_distributed(
    name: str,
    cache,
    out: str | Path,
    config,
    workers: int,
    address: str | None = None,
    val_cache=None,
    resume: bool = False,
    init: str | Path | None = None,
    log=None,
    min_baseline: float = 1.0,
    run_args: dict | None = None,
) -> dict:
    """:func:`perception.train.fit` on ``workers`` DDP ranks; returns rank 0's result plus ``ranks`` (one entry each).

    ``config.batch`` is the global batch (each worker takes ``batch / workers``);
    each worker gets ``max(1, threads // workers)`` torch threads (``threads``:
    ``config.threads`` or this machine's cores).  Without ``address`` Ray starts
    here, on this machine's cores; with it (``auto``, ``HOST:PORT``,
    ``ray://HOST:PORT``) it joins that cluster.
    """
    import ray
    from ray.train import RunConfig, ScalingConfig
    from ray.train.torch import TorchConfig, TorchTrainer
    from ray.util.queue import Empty, Queue

    if workers < 2:
        raise UserError(f"--workers {workers}: data-parallel training needs at least 2 (1 is the plain run)")
    if config.batch % workers:
        raise UserError(f"--batch {config.batch} is the global batch and must divide among --workers {workers}")
    out = Path(out).resolve()  # workers run in Ray's own folders
    if resume and not (out / "checkpoint.pt").exists():
        raise UserError(f"--resume {out}: no checkpoint.pt there")
    cuda = config.device.startswith("cuda")
    threads = max(1, (config.threads or os.cpu_count() or 1) // workers)
    config = replace(config, threads=threads)
    started = not ray.is_initialized()
    if started and address:
        ray.init(address=address, logging_level="WARNING")
    elif started:
        ray.init(address="local", num_cpus=max(os.cpu_count() or 1, workers * threads), include_dashboard=False,
                 logging_level="WARNING")  # fmt: skip
    events, control = Queue(), Queue()
    storage = None if address else tempfile.mkdtemp(prefix="uavdepth-ray-")
    trainer = TorchTrainer(
        _worker,
        train_loop_config={"name": name, "cache": str(Path(cache.root).resolve()), "out": str(out),
                           "val": str(Path(val_cache.root).resolve()) if val_cache is not None else None,
                           "config": asdict(config), "resume": resume, "init": str(init) if init else None,
                           "min_baseline": min_baseline, "run_args": run_args, "events": events, "control": control},
        scaling_config=ScalingConfig(num_workers=workers, use_gpu=cuda, resources_per_worker={"CPU": threads, **({"GPU": 1} if cuda else {})}),
        torch_config=TorchConfig(backend="nccl" if cuda else "gloo"),
        run_config=RunConfig(name=f"uavdepth-train-{out.name}", storage_path=storage),
    )  # fmt: skip
    outcome: dict = {}

    def run():
        try:
            outcome["result"] = trainer.fit()
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            outcome["exc"] = exc

    thread = threading.Thread(target=run, name="ray-train", daemon=True)
    thread.start()
    ranks, error, interrupted = [], None, None
    try:
        while thread.is_alive() or not events.empty():
            try:
                try:
                    kind, body = events.get(timeout=0.5)
                except Empty:
                    continue
                if kind == "row" and log:
                    log(body)
                elif kind == "error":
                    error = body
                elif kind == "done":
                    ranks.append(body)
            except KeyboardInterrupt as exc:  # ask rank 0 to stop; the ranks agree on a step and rank 0 saves
                interrupted = interrupted or exc
                control.put("stop")
    finally:
        thread.join()
        if started:
            ray.shutdown()
        if storage:
            shutil.rmtree(storage, ignore_errors=True)
    if error:
        raise UserError(error)
    if "exc" in outcome:
        raise outcome["exc"]
    result = getattr(outcome.get("result"), "error", None)
    if result is not None:
        raise result
    ranks.sort(key=lambda r: r["rank"])
    if interrupted is not None or any(r["stopped"] for r in ranks):
        raise interrupted or KeyboardInterrupt()
    if len(ranks) != workers:
        raise RuntimeError(f"data-parallel training: {len(ranks)} of {workers} workers reported back")
    return {**ranks[0]["result"], "ranks": [{k: v for k, v in r.items() if k != "result"} for r in ranks]}
