"""Self-supervised monocular training (PyTorch; the ``train`` extra): the paper's recipe on frame triplets.

:func:`fit` trains a built-in depth network on a :class:`perception.data.FrameCache`:
for each target frame t, its neighbours t-1 and t+1 are warped into t through
the predicted depth and the relative camera motion, and
``gamma Lp + beta Ls + lambda Ld`` (:mod:`perception.losses`) is minimised with
Adam (lr 1e-4, batch 12, cosine schedule: the paper's settings).

* **Motion** (``poses``): ``posenet`` (the paper's way) learns it with a
  ResNet-18 PoseNet on (target, source) pairs that outputs ``T_source<-target``;
  ``record`` takes it from the cache's camera poses (telemetry, or truth in the
  sim), which also fixes the metric scale.
* **Supervision**: ``self`` (the recipe above) or ``truth``, a scale-invariant
  log loss on the cache's truth depth (Eigen et al. 2014, lambda = 0.5) for users
  who pre-train in the sim; the shipped defaults are self-supervised.
* Multi-scale decoders (Lite-Mono, ResNet) are supervised at every scale, each
  upsampled to the input resolution (Monodepth2), RTS-Mono at its single scale.
* bf16 autocast for the networks on CPUs with native bf16 (AMX, AVX512-BF16), AMP
  (fp16 + grad scaling) on CUDA; the losses run in float32.
* ``out/`` holds ``checkpoint.pt`` (everything needed to resume: weights,
  optimiser, schedule, step, random states; written atomically every
  ``checkpoint_every_s`` and at exit, also on SIGTERM/SIGINT), ``weights.pt``
  (``{"encoder", "decoder"}`` for ``uavdepth models export --checkpoint``),
  ``train.csv`` (loss terms per logged step), ``val.csv`` (Eigen metrics on the
  validation frames) and TensorBoard scalars in ``tb/`` when tensorboard is
  installed.  ``resume=True`` continues a run from its ``checkpoint.pt``;
  random seeds are fixed, so a run is repeatable.
* ``dist`` (:mod:`perception.train_ddp`, ``uavdepth train --workers N``) runs the
  same loop as one rank of a PyTorch DDP group: each step's global batch is
  split among the ranks, and rank 0 alone validates and writes ``out/``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import threading
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from flights.common.errors import UserError
from flights.common.frames import intrinsics_matrix as pinhole

# Validation skips frames below this height above home (take-off, landing): a camera 0.3 m over the grass
# has truth at 0.7 m, and such frames would swamp the per-frame Abs Rel of every model alike.
VAL_MIN_HEIGHT_M = 10.0
# Monodepth2's normalised KITTI intrinsics (fx, fy, cx, cy as fractions of width/height).
KITTI_NORMALISED = (0.58, 1.92, 0.5, 0.5)


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 1000
    batch: int = 12
    lr: float = 1e-4
    gamma: float = 1.0  # photometric
    beta: float = 1e-3  # smoothness
    lam: float = 1.0  # cross-scale consistency
    consistency_batch: int | None = None  # frames of each batch the consistency term runs on (None: all)
    min_depth: float | None = None  # the disparity range, metres (None: the model card's output range)
    max_depth: float | None = None
    poses: str = "posenet"  # or "record"
    supervision: str = "self"  # or "truth"
    init_depth: float | None = None  # metres the untrained network starts at (None: from the poses, or as built)
    warmup_steps: int = 0  # linear learning-rate warm-up before the cosine decay
    seed: int = 0
    threads: int | None = None  # torch intra-op threads (None: torch's default)
    device: str = "cpu"
    precision: str = "auto"  # auto (bf16 on CPUs with native bf16, AMP on CUDA), fp32, bf16
    checkpoint_every_s: float = 300.0
    log_every: int = 10
    val_every: int = 500
    val_frames: int = 200

    def __post_init__(self):
        if self.poses not in ("posenet", "record"):
            raise UserError(f"--poses {self.poses!r}: expected posenet or record")
        if self.supervision not in ("self", "truth"):
            raise UserError(f"--supervision {self.supervision!r}: expected self or truth")
        if self.steps < 1 or self.batch < 1 or not self.lr > 0:
            raise UserError("--steps and --batch must be at least 1 and --lr positive")


def intrinsics_matrix(width: int, height: int, normalised=KITTI_NORMALISED) -> np.ndarray:
    fx, fy, cx, cy = normalised
    return pinhole(fx * width, fy * height, cx * width, cy * height).astype(np.float32)


def cpu_has_bf16() -> bool:
    """Whether this CPU computes bf16 natively (AMX or AVX512-BF16): where ``precision: auto`` trains in bf16.

    oneDNN also runs bf16 on plain AVX-512 by emulation, slower than fp32 there and less precise for nothing.
    """
    import torch

    return torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()


def precision_used(cfg: TrainConfig) -> str:
    """What the networks compute in: ``fp32``, ``bf16`` (CPU autocast) or ``fp16`` (CUDA AMP); ``auto`` resolved."""
    if cfg.precision == "fp32":
        return "fp32"
    if cfg.device.startswith("cuda"):
        return "fp16"
    return "bf16" if cfg.precision == "bf16" or cpu_has_bf16() else "fp32"


def hardware_used(cfg: TrainConfig) -> dict:
    """Where a session trains, for run.json (and, from it, the model card): CPU, cores, GPU, precision."""
    import torch

    from flights.common.machine import cpu_model

    gpu = torch.cuda.get_device_name(torch.device(cfg.device)) if cfg.device.startswith("cuda") else None
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "gpu": gpu, "precision": precision_used(cfg)}


def _autocast(cfg: TrainConfig):
    import contextlib

    import torch

    kind = precision_used(cfg)
    if kind == "fp16":
        return torch.autocast("cuda", dtype=torch.float16)
    if kind == "bf16":
        return torch.autocast("cpu", dtype=torch.bfloat16)
    return contextlib.nullcontext()


class Trainer:
    """The networks, optimiser and schedule of one run, and one training step."""

    def __init__(self, name: str, size: tuple[int, int], cfg: TrainConfig):
        import torch

        from perception.nets import build
        from perception.registry import get_card

        card = get_card(name)
        if card.task != "depth" or not card.architecture:
            raise UserError(f"model {name}: only built-in depth networks can be trained")
        if cfg.min_depth is None or cfg.max_depth is None:
            cfg = replace(cfg, min_depth=cfg.min_depth or card.output.min_depth,
                          max_depth=cfg.max_depth or card.output.max_depth)  # fmt: skip
        if not 0 < cfg.min_depth < cfg.max_depth:
            raise UserError(f"depth range {cfg.min_depth}..{cfg.max_depth} m: need 0 < min < max")
        self.name, self.cfg = name, cfg
        self.w, self.h = size
        self.device = torch.device(cfg.device)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.net = build(card.architecture, self.h, self.w, seed=cfg.seed).train().to(self.device)
        params = [p for p in self.net.parameters() if p.requires_grad]  # not the frozen layout-only norms
        self.pose_net = None
        if cfg.poses == "posenet" and cfg.supervision == "self":
            self.pose_net = build("posenet", seed=cfg.seed + 1).train().to(self.device)
            params += list(self.pose_net.parameters())
        if cfg.init_depth:
            self.start_at_depth(cfg.init_depth)
        self.opt = torch.optim.Adam(params, lr=cfg.lr)
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, self._lr_factor)
        self.scaler = torch.amp.GradScaler("cuda") if self.device.type == "cuda" else None
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.step = 0
        # Data-parallel hooks (perception.train_ddp sets them): the modules each step's first forward goes
        # through (DDP wrappers), the number of ranks and a mean of a tensor over them.
        self.model, self.pose_model, self.world, self.reduce = self.net, self.pose_net, 1, None

    def start_at_depth(self, depth_m: float) -> None:
        """Set the disparity heads' bias so the untrained network predicts ``depth_m`` everywhere.

        With known (metric) poses this matters: a network that starts at 0.2 m
        (sigmoid 0.5 with min/max 0.1/100) warps every pixel worse than the
        un-warped source, auto-masking then rejects them all, and no gradient
        ever reaches the depth.
        """
        import torch

        lo, hi = 1.0 / self.cfg.max_depth, 1.0 / self.cfg.min_depth
        s = min(max((1.0 / depth_m - lo) / (hi - lo), 1e-4), 1 - 1e-4)
        with torch.no_grad():
            for conv in self.net.decoder.disp_heads():
                conv.bias.fill_(math.log(s / (1 - s)))

    def _lr_factor(self, step: int) -> float:
        warm = self.cfg.warmup_steps
        if step < warm:
            return (step + 1) / warm
        t = (step - warm) / max(1, self.cfg.steps - warm)
        return 0.5 * (1 + math.cos(math.pi * min(1.0, t)))

    # -- state -----------------------------------------------------------------
    def state_dict(self) -> dict:
        import torch

        return {
            "model": self.name,
            "size": [self.w, self.h],
            "config": asdict(self.cfg),
            "step": self.step,
            "net": self.net.state_dict(),
            "pose": self.pose_net.state_dict() if self.pose_net is not None else None,
            "opt": self.opt.state_dict(),
            "sched": self.sched.state_dict(),
            "gen": self.gen.get_state(),
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        import torch

        if state["model"] != self.name or list(state["size"]) != [self.w, self.h]:
            raise UserError(
                f"--resume: the checkpoint is {state['model']} at {state['size'][0]}x{state['size'][1]}, "
                f"not {self.name} at {self.w}x{self.h}"
            )
        self.net.load_state_dict(state["net"])
        if self.pose_net is not None and state.get("pose") is not None:
            self.pose_net.load_state_dict(state["pose"])
        self.opt.load_state_dict(state["opt"])
        self.sched.load_state_dict(state["sched"])
        self.gen.set_state(state["gen"])
        torch.set_rng_state(state["torch_rng"])
        self.step = int(state["step"])

    def weights(self) -> dict:
        """Encoder + decoder state dicts in float32: what export and ``--checkpoint`` take."""
        return {"encoder": self.net.encoder.state_dict(), "decoder": self.net.decoder.state_dict()}

    # -- one step ----------------------------------------------------------------
    def train_step(self, batch: dict) -> dict:
        import torch

        from perception import losses

        cfg = self.cfg
        images = batch["images"].to(self.device)  # (B, 3, 3, H, W): prev, target, next
        prev, cur, nxt = images[:, 0], images[:, 1], images[:, 2]
        net_in = batch["net_input"].to(self.device)
        K = batch["K"].to(self.device)
        with _autocast(cfg):
            outputs = self.model(net_in)
        outputs = {k: v.float() for k, v in outputs.items()}
        scales = sorted(s for (_, s) in outputs)
        terms = {}
        if cfg.supervision == "truth":
            total = self._silog(outputs[("disp", 0)], batch["truth"].to(self.device))
            terms = {"silog": float(total.detach())}
        else:
            if self.pose_net is not None:
                with _autocast(cfg):
                    T_prev = losses.pose_to_matrix(self.pose_model(torch.cat([cur, prev], 1)).float())
                    T_next = losses.pose_to_matrix(self.pose_net(torch.cat([cur, nxt], 1)).float())
            else:
                poses = batch["poses"].to(self.device)
                T_prev, T_next = poses[:, 0], poses[:, 1]
            lp, ls, used0 = 0.0, 0.0, None
            for s in scales:
                disp = outputs[("disp", s)]
                disp_full = disp if s == 0 else torch.nn.functional.interpolate(disp, (self.h, self.w), mode="bilinear", align_corners=False)  # fmt: skip
                _, depth = losses.disp_to_depth(disp_full, cfg.min_depth, cfg.max_depth)
                warped = [losses.warp(prev, depth, T_prev, K), losses.warp(nxt, depth, T_next, K)]
                loss_s, used = losses.min_reprojection(cur, warped, [prev, nxt])
                used0 = used if s == 0 else used0
                lp = lp + loss_s / len(scales)
                img_s = torch.nn.functional.interpolate(cur, disp.shape[-2:], mode="bilinear", align_corners=False)
                ls = ls + losses.smoothness(disp, img_s) / (2**s) / len(scales)
            ld = torch.zeros((), device=self.device)
            if cfg.lam:

                def disp_fn(x):
                    with _autocast(cfg):
                        return self.net(x)[("disp", 0)].float()

                # the term is a mean: a sub-batch estimates it unbiased (under DDP, each rank takes its share)
                n = -(-cfg.consistency_batch // self.world) if cfg.consistency_batch else len(net_in)
                ld = losses.cross_scale_consistency(
                    disp_fn, net_in[:n], self.gen, mid=outputs[("disp", 0)][:n], mask=used0[:n]
                )
            total = cfg.gamma * lp + cfg.beta * ls + cfg.lam * ld
            terms = {"photometric": float(lp.detach()), "smooth": float(ls.detach()), "consistency": float(ld.detach())}
        loss = float(total.detach())
        if self.reduce is not None:  # DDP: log the mean over the ranks, and let every rank see the same verdict
            parts = [total, lp, ls, ld] if cfg.supervision == "self" else [total]
            means = self.reduce(torch.stack([p.detach().float().reshape(()) for p in parts])).tolist()
            loss, terms = means[0], dict(zip(terms, means[1:] if len(means) > 1 else means))
        if not math.isfinite(loss):
            raise UserError(f"training {self.name}: the loss became {loss} at step {self.step}; lower --lr")
        self.opt.zero_grad(set_to_none=True)
        if self.scaler is not None:
            self.scaler.scale(total).backward()
            self.scaler.step(self.opt)
            self.scaler.update()
        else:
            total.backward()
            self.opt.step()
        self.sched.step()
        self.step += 1
        return {"step": self.step, "loss": loss, **terms, "lr": self.opt.param_groups[0]["lr"]}

    def _silog(self, disp, truth):
        import torch

        from perception import losses

        _, depth = losses.disp_to_depth(disp[:, 0], self.cfg.min_depth, self.cfg.max_depth)
        ok = torch.isfinite(truth) & (truth > self.cfg.min_depth) & (truth < self.cfg.max_depth)
        if not bool(ok.any()):
            return (disp * 0).sum()
        d = torch.log(depth[ok]) - torch.log(truth[ok])
        return (d**2).mean() - 0.5 * d.mean() ** 2

    # -- validation --------------------------------------------------------------
    def predict_depth(self, images01) -> np.ndarray:
        """(N, 3, H, W) float tensor in [0, 1] -> (N, H, W) depth in metres, eval mode."""
        import torch

        from perception import losses

        self.net.eval()
        try:
            with torch.no_grad(), _autocast(self.cfg):
                disp = self.net(images01.to(self.device))[("disp", 0)].float()
            _, depth = losses.disp_to_depth(disp, self.cfg.min_depth, self.cfg.max_depth)
        finally:
            self.net.train()
        return depth[:, 0].cpu().numpy()


def validate(trainer: Trainer, cache, frames: np.ndarray) -> dict:
    """Median-scaled Eigen metrics (80 m cap) over ``frames`` of ``cache``, and the constant-depth baseline's Abs Rel."""
    import torch

    from perception.metrics import eigen_metrics, mean_metrics

    rows, const = [], []
    for i in range(0, len(frames), 8):
        ids = frames[i : i + 8]
        x = torch.from_numpy(np.stack([cache.images[j] for j in ids]).astype(np.float32) / 255).permute(0, 3, 1, 2)
        for j, depth in zip(ids, trainer.predict_depth(x)):
            gt = np.asarray(cache.truth[j], dtype=np.float32)
            m = eigen_metrics(depth, gt)
            if m["n_valid"]:
                rows.append(m)
                const.append(eigen_metrics(np.ones_like(gt), gt)["abs_rel"])
    if not rows:
        return {}
    out = mean_metrics(rows)
    out["constant_abs_rel"] = float(np.mean(const))
    out["frames"] = len(rows)
    return out


def typical_depth(cache) -> float:
    """Twice the median camera height above the world origin (home), at least 5 m: where a UAV's scene starts."""
    heights = -cache.T[:, 2, 3]  # NED: down is +z
    heights = heights[np.isfinite(heights) & (heights > 2.0)]
    return float(max(5.0, 2.0 * np.median(heights))) if len(heights) else 20.0


def _atomic_save(obj, path: Path) -> None:
    import torch

    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


class _Logs:
    """train.csv, val.csv and (when tensorboard is installed) TensorBoard scalars under ``out/tb``."""

    def __init__(self, out: Path, enabled: bool = True, resume_step: int | None = None):
        self.out, self.enabled = out, enabled  # disabled: a DDP rank other than 0 writes nothing
        self.tb = None
        if enabled and resume_step is not None:
            self._rewind(resume_step)
        try:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if resume_step is None else resume_step + 1
            self.tb = SummaryWriter(str(out / "tb"), purge_step=purge) if enabled else None
        except ImportError:  # tensorboard is optional: the CSV files hold the same numbers
            pass

    def _rewind(self, step: int) -> None:
        """Drop the rows logged after ``step``: a run killed between checkpoints logged steps it resumes from
        the checkpoint and logs again, and two rows for one step would make the curves zigzag."""
        for name in ("train.csv", "val.csv"):
            path = self.out / name
            if not path.exists():
                continue
            with open(path, newline="") as fh:
                reader = csv.DictReader(fh)
                fields, rows = reader.fieldnames, [r for r in reader if int(r["step"]) <= step]
            tmp = path.with_suffix(".csv.tmp")
            with open(tmp, "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=fields)
                w.writeheader()
                w.writerows(rows)
            os.replace(tmp, path)

    def write(self, name: str, row: dict) -> None:
        if not self.enabled:
            return
        path = self.out / name
        new = not path.exists()
        with open(path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)
        if self.tb is not None:
            for k, v in row.items():
                if k != "step" and isinstance(v, (int, float)):
                    self.tb.add_scalar(f"{name.split('.')[0]}/{k}", v, row["step"])

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def fit(
    name: str,
    cache,
    out: str | Path,
    config: TrainConfig = TrainConfig(),
    val_cache=None,
    resume: bool = False,
    init: str | Path | None = None,
    log=None,
    min_baseline: float = 1.0,
    run_args: dict | None = None,
    dist=None,
) -> dict:
    """Train ``name`` on ``cache`` into ``out/``; returns the last training row and validation metrics.

    ``dist``: this process is one rank of a DDP group (a :class:`perception.train_ddp.Rank`).
    """
    import torch

    from perception.data import TripletDataset, select_triplets

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if config.poses == "record" and not cache.has_poses:
        raise UserError("--poses record: some training frames have no pose; use --poses posenet")
    if config.supervision == "truth" and cache.truth is None:
        raise UserError("--supervision truth: the training data has no truth depth (only sim records have it)")
    triplets = select_triplets(cache, min_baseline=min_baseline)
    if len(triplets) < 1:
        raise UserError("the training data has no usable triplets (a moving camera is needed: min baseline "
                        f"{min_baseline} m)")  # fmt: skip
    if config.poses == "record" and config.init_depth is None and not resume and not init:
        config = replace(config, init_depth=typical_depth(cache))
    trainer = Trainer(name, tuple(cache.size), config)
    rank0 = dist is None or dist.rank == 0
    ckpt_path = out / "checkpoint.pt"
    if resume:
        if rank0 and not ckpt_path.exists():
            raise UserError(f"--resume {out}: no checkpoint.pt there")
        state = torch.load(ckpt_path, map_location="cpu", weights_only=False) if rank0 else None
        trainer.load_state_dict(state if dist is None else dist.broadcast(state))  # rank 0 reads, all ranks load
    elif init and rank0:  # under DDP the other ranks get these weights from rank 0 when the nets are wrapped
        from perception.export import load_encoder_init

        load_encoder_init(trainer.net, init)
    if dist is not None:
        dist.wrap(trainer, len(triplets))
    run = {"model": name, "size": list(cache.size), "config": asdict(config), "args": run_args or {},
           "train_sources": cache.sources, "triplets": len(triplets),
           "val_sources": val_cache.sources if val_cache else [], "hardware": hardware_used(config)}  # fmt: skip
    if dist is not None:
        run["distributed"] = dist.describe()
    # keep the first session's record and add this one; rank 0 alone, as it alone rewrites the file (another
    # rank reading it meanwhile can find it empty: seen once in the DDP test)
    if rank0 and resume and (out / "run.json").exists():
        first = json.loads((out / "run.json").read_text())
        first.setdefault("sessions", []).append({"resumed_at_step": trainer.step, "args": run_args or {},
                                                 "triplets": len(triplets), "hardware": run["hardware"]})  # fmt: skip
        if dist is not None:
            first["sessions"][-1]["distributed"] = run["distributed"]
        run = first
    if rank0:
        (out / "run.json").write_text(json.dumps(run, indent=1))
    val_frames = None
    if val_cache is not None and val_cache.truth is not None:
        flying = np.flatnonzero(~(-val_cache.T[:, 2, 3] < VAL_MIN_HEIGHT_M))  # unknown poses count as flying
        pick = np.linspace(0, len(flying) - 1, min(config.val_frames, len(flying))).round().astype(int)
        val_frames = flying[pick]
    dataset = TripletDataset(cache, triplets, augment=True, seed=config.seed)
    logs = _Logs(out, enabled=rank0, resume_step=trainer.step if resume else None)
    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    main = threading.current_thread() is threading.main_thread()  # a Ray worker runs fit in another thread
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
    per_epoch = max(1, len(dataset) // config.batch)
    last, val = {}, {}
    t_last_ckpt = t0 = time.monotonic()

    def save():
        if rank0:
            _atomic_save(trainer.state_dict(), ckpt_path)
            _atomic_save(trainer.weights(), out / "weights.pt")

    try:
        while trainer.step < config.steps and stop["signal"] is None:
            epoch, k = divmod(trainer.step, per_epoch)
            dataset.epoch = epoch
            order = np.random.default_rng((config.seed, epoch)).permutation(len(dataset))
            ids = order[k * config.batch : (k + 1) * config.batch]
            ids = ids if dist is None else dist.shard(ids)
            items = [dataset[int(i)] for i in ids]
            batch = {key: torch.stack([it[key] for it in items]) for key in items[0] if key != "truth"}
            if "truth" in items[0]:
                batch["truth"] = torch.stack([it["truth"] for it in items])
            t_step = time.monotonic()
            last = trainer.train_step(batch)
            last["samples_per_s"] = round(len(ids) * trainer.world / (time.monotonic() - t_step), 3)
            if trainer.step % config.log_every == 0 or trainer.step == config.steps:
                logs.write("train.csv", {**last, "elapsed_s": round(time.monotonic() - t0, 1)})
            if val_frames is not None and (trainer.step % config.val_every == 0 or trainer.step == config.steps):
                val = validate(trainer, val_cache, val_frames)
                logs.write("val.csv", {"step": trainer.step, **val})
            if log:
                log({**last, "val": val})
            if time.monotonic() - t_last_ckpt > config.checkpoint_every_s:
                save()
                t_last_ckpt = time.monotonic()
            if dist is not None and dist.should_stop(stop["signal"] is not None):  # all ranks stop at one step
                stop["signal"] = stop["signal"] or signal.SIGINT
    finally:
        save()
        logs.close()
        for s, h in old.items():
            signal.signal(s, h)
    if stop["signal"] is not None:
        raise KeyboardInterrupt
    return {**last, "val": val}
