"""Self-supervised monocular training (PyTorch; the ``train`` extra): depth network + PoseNet on frame triplets.

``train(name, frames, K, ...)`` fits a built-in depth network on a video-like
sequence (a folder of images in name order, a video, or an MCAP record's
camera frames) with the losses of :mod:`perception.losses`: for each frame t,
its neighbours t-1 and t+1 are warped into t through the predicted depth and
the PoseNet's motion, and ``gamma Lp + beta Ls + lambda Ld`` is minimised
(Adam, cosine learning-rate schedule; the paper's lr 1e-4, batch 12).

Choices: PoseNet takes (target, source) and outputs ``T_source<-target``
directly for both neighbours (no inversion trick); multi-scale decoders
(Lite-Mono, ResNet) are supervised at every scale, each upsampled to the input
resolution (Monodepth2), RTS-Mono at its single scale; no augmentation besides
a random horizontal flip of the whole triplet.

The checkpoint (``torch.save``) holds ``{"encoder", "decoder", "pose"}`` state
dicts plus ``model``, ``size``, ``steps`` and the last losses; export it with
``uavdepth models export NAME --checkpoint FILE`` (weights status ``trained``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flights.common.errors import UserError
from flights.common.frames import intrinsics_matrix as pinhole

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
    min_depth: float = 0.1
    max_depth: float = 100.0
    seed: int = 0
    threads: int | None = None  # torch intra-op threads (None: torch's default)


def sequence_frames(source: str | Path, limit: int = 100000) -> list[np.ndarray]:
    """Every frame of a folder / video / MCAP record, in order, as RGB uint8."""
    from perception import calibration

    p = Path(source)
    if not p.exists():
        raise UserError(f"--frames {p}: no such file or folder")
    if p.is_dir():
        frames = calibration._from_folder(p, limit)
    elif p.suffix.lower() == ".mcap":
        frames = calibration._from_mcap(p, limit // 50 + 1)
    else:
        frames = calibration._from_video(p, limit // 50 + 1)
    if len(frames) < 3:
        raise UserError(f"--frames {p}: training needs at least 3 consecutive frames, found {len(frames)}")
    return frames


def intrinsics_matrix(width: int, height: int, normalised=KITTI_NORMALISED) -> np.ndarray:
    fx, fy, cx, cy = normalised
    return pinhole(fx * width, fy * height, cx * width, cy * height).astype(np.float32)


def train(
    name: str,
    frames: list[np.ndarray],
    K: np.ndarray,
    size: tuple[int, int] | None = None,
    config: TrainConfig = TrainConfig(),
    out: str | Path = "checkpoint.pt",
    log=None,
) -> dict:
    """Train ``name`` on ``frames`` (camera intrinsics ``K`` in pixels of the frames); returns the last losses."""
    import cv2
    import torch

    from perception import losses
    from perception.nets import build
    from perception.registry import get_card

    card = get_card(name)
    if card.task != "depth" or not card.architecture:
        raise UserError(f"model {name}: only built-in depth networks can be trained")
    if size:
        card = card.at_size(*size)
    w, h = card.input.size
    if config.threads:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    depth_net = build(card.architecture, h, w, seed=card.weights.seed).train()
    pose_net = build("posenet", seed=card.weights.seed + 1).train()
    params = list(depth_net.parameters()) + list(pose_net.parameters())
    opt = torch.optim.Adam(params, lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, config.steps))

    fh, fw = frames[0].shape[:2]
    Kn = np.asarray(K, dtype=np.float32).copy()
    Kn[0] *= w / fw
    Kn[1] *= h / fh
    K_t = torch.from_numpy(Kn)[None]
    images = torch.from_numpy(
        np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in frames]).astype(np.float32) / 255.0
    ).permute(0, 3, 1, 2)
    n = images.shape[0]
    gen = torch.Generator().manual_seed(config.seed)
    last: dict = {}
    t0 = time.perf_counter()
    for step in range(config.steps):
        idx = rng.integers(1, n - 1, size=config.batch)
        prev, cur, nxt = images[idx - 1], images[idx], images[idx + 1]
        Kb = K_t.expand(len(idx), 3, 3).clone()
        if rng.random() < 0.5:  # mirror the triplet; the principal point mirrors with it
            prev, cur, nxt = prev.flip(3), cur.flip(3), nxt.flip(3)
            Kb[:, 0, 2] = (w - 1) - Kb[:, 0, 2]
        outputs = depth_net(cur)
        T_prev = losses.pose_to_matrix(pose_net(torch.cat([cur, prev], 1)))
        T_next = losses.pose_to_matrix(pose_net(torch.cat([cur, nxt], 1)))
        lp, ls = 0.0, 0.0
        scales = sorted(s for (_, s) in outputs)
        for s in scales:
            disp = outputs[("disp", s)]
            disp_full = torch.nn.functional.interpolate(disp, (h, w), mode="bilinear", align_corners=False)
            _, depth = losses.disp_to_depth(disp_full, config.min_depth, config.max_depth)
            warped = [losses.warp(prev, depth, T_prev, Kb), losses.warp(nxt, depth, T_next, Kb)]
            loss_s, _ = losses.min_reprojection(cur, warped, [prev, nxt])
            lp = lp + loss_s / len(scales)
            img_s = torch.nn.functional.interpolate(cur, disp.shape[-2:], mode="bilinear", align_corners=False)
            ls = ls + losses.smoothness(disp, img_s) / (2**s) / len(scales)
        ld = losses.cross_scale_consistency(lambda x: depth_net(x)[("disp", 0)], cur, gen) if config.lam else 0.0
        total = config.gamma * lp + config.beta * ls + config.lam * ld
        if not torch.isfinite(total):
            raise UserError(f"training {name}: the loss became {float(total)} at step {step}; lower --lr")
        opt.zero_grad()
        total.backward()
        opt.step()
        sched.step()
        last = {
            "step": step + 1,
            "loss": total.item(),
            "photometric": float(lp.detach()),
            "smooth": float(ls.detach()),
            "consistency": float(ld.detach()) if torch.is_tensor(ld) else 0.0,
        }
        if log:
            log(last)
    ckpt = {
        "encoder": depth_net.encoder.state_dict(),
        "decoder": depth_net.decoder.state_dict(),
        "pose": pose_net.state_dict(),
        "model": name,
        "size": [w, h],
        "steps": config.steps,
        "losses": last,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, out)
    return last
