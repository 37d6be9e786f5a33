"""Training data: decoded frames cached once in a memory-mapped array, triplet selection, augmentation.

Sources (flight records, image folders, KITTI raw; see :mod:`flights.datasets`)
write their frames once through :class:`CacheWriter` into a folder:

* ``images.npy`` — (N, H, W, 3) uint8 RGB at the training size (stretched, as the
  runtime resizes), memory-mapped, so an epoch never decodes a JPEG again;
* ``truth.npy`` — (N, H, W) float16 truth depth in metres (nan: none), when
  the source has it (the sim renders it), for validation only;
* ``meta.npz`` — per frame: sequence id, capture time, intrinsics at the
  cache size, camera-to-world pose (4x4, nan when unknown); ``meta.json`` —
  the size, the sources and the count.

:func:`select_triplets` picks (t-1, t, t+1) per sequence: with poses, the
nearest neighbours at least ``min_baseline`` metres away (hover and static
frames then have no triplet), otherwise the adjacent frames when the image
changed at all.  :class:`TripletDataset` (torch) serves them with the same
colour jitter for the three frames (the network sees the jittered images, the
losses the originals, as in Monodepth2) and a horizontal flip of the whole
triplet, intrinsics and relative poses flipped with it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flights.common.errors import UserError

CACHE_VERSION = 1


class CacheWriter:
    """Append frames (already decoded, any size) to a cache folder; ``close()`` makes it readable."""

    def __init__(self, root: str | Path, size: tuple[int, int], capacity: int, with_truth: bool):
        import cv2  # noqa: F401  (fail early if OpenCV is missing)

        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.size = (int(size[0]), int(size[1]))
        w, h = self.size
        self.capacity = int(capacity)
        self.images = np.lib.format.open_memmap(self.root / "images.npy.part", "w+", np.uint8, (self.capacity, h, w, 3))
        self.truth = (
            np.lib.format.open_memmap(self.root / "truth.npy.part", "w+", np.float16, (self.capacity, h, w))
            if with_truth
            else None
        )
        self.seq, self.t_ns, self.K, self.T = [], [], [], []
        self.sources: list[str] = []

    def add(self, image: np.ndarray, K: np.ndarray, seq: int, t_ns: int = 0, T_world_cam=None, truth=None) -> None:
        """One RGB frame with its pixel intrinsics ``K`` (of ``image``'s size) and optional pose and truth."""
        import cv2

        n = len(self.seq)
        if n >= self.capacity:
            raise ValueError(f"cache holds at most {self.capacity} frames")
        w, h = self.size
        ih, iw = image.shape[:2]
        self.images[n] = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
        Ks = np.asarray(K, dtype=np.float64).copy()
        Ks[0] *= w / iw
        Ks[1] *= h / ih
        if self.truth is not None:
            if truth is None:
                self.truth[n] = np.nan
            else:  # nearest: never blend a building edge with the sky behind it
                self.truth[n] = cv2.resize(truth.astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
        self.seq.append(int(seq))
        self.t_ns.append(int(t_ns))
        self.K.append(Ks)
        self.T.append(np.full((4, 4), np.nan) if T_world_cam is None else np.asarray(T_world_cam, dtype=np.float64))

    def close(self, sources: list[str]) -> FrameCache:
        n = len(self.seq)
        if n == 0:
            raise UserError(f"{', '.join(sources)}: no frames to train on")
        self.images.flush()
        del self.images
        _truncate(self.root / "images.npy.part", self.root / "images.npy", n)
        if self.truth is not None:
            self.truth.flush()
            del self.truth
            _truncate(self.root / "truth.npy.part", self.root / "truth.npy", n)
        np.savez(self.root / "meta.npz", seq=np.array(self.seq, np.int32), t_ns=np.array(self.t_ns, np.int64),
                 K=np.array(self.K), T=np.array(self.T))  # fmt: skip
        info = {"version": CACHE_VERSION, "size": list(self.size), "frames": n, "sources": sources}
        (self.root / "meta.json").write_text(json.dumps(info, indent=1))
        return FrameCache.open(self.root)


def _truncate(part: Path, final: Path, n: int) -> None:
    """Copy the first ``n`` rows of a .npy into a right-sized file (the capacity was a guess)."""
    src = np.load(part, mmap_mode="r")
    dst = np.lib.format.open_memmap(final, "w+", src.dtype, (n, *src.shape[1:]))
    for i in range(0, n, 256):
        dst[i : i + 256] = src[i : min(n, i + 256)]
    dst.flush()
    del src, dst
    part.unlink()


@dataclass
class FrameCache:
    """A finished cache folder, memory-mapped."""

    root: Path
    size: tuple[int, int]
    images: np.ndarray  # (N, H, W, 3) uint8
    truth: np.ndarray | None  # (N, H, W) float16
    seq: np.ndarray
    t_ns: np.ndarray
    K: np.ndarray  # (N, 3, 3) at the cache size
    T: np.ndarray  # (N, 4, 4) camera -> world, nan when unknown
    sources: list[str]

    @classmethod
    def open(cls, root: str | Path) -> FrameCache:
        root = Path(root)
        try:
            info = json.loads((root / "meta.json").read_text())
        except (OSError, ValueError):
            raise UserError(f"{root}: not a finished frame cache (no meta.json); delete it to rebuild") from None
        if info.get("version") != CACHE_VERSION:
            raise UserError(f"{root}: a frame cache of another version; delete it to rebuild")
        meta = np.load(root / "meta.npz")
        truth = np.load(root / "truth.npy", mmap_mode="r") if (root / "truth.npy").exists() else None
        return cls(root, tuple(info["size"]), np.load(root / "images.npy", mmap_mode="r"), truth, meta["seq"],
                   meta["t_ns"], meta["K"], meta["T"], info["sources"])  # fmt: skip

    def __len__(self) -> int:
        return len(self.seq)

    @property
    def has_poses(self) -> bool:
        return bool(np.isfinite(self.T[:, 0, 0]).all())


def select_triplets(
    cache: FrameCache,
    min_baseline: float = 1.0,
    max_baseline: float | None = None,
    max_gap: int = 8,
    min_change: float = 2.0,
) -> np.ndarray:
    """(prev, target, next) frame indices, (M, 3), within one sequence each.

    With poses: for each target, the nearest earlier and later frames (at most
    ``max_gap`` frames away) whose camera moved ``min_baseline``..``max_baseline``
    metres (default: 3 x the minimum, at least 8 m).  Without: the adjacent frames, if each differs from the target by at
    least ``min_change`` grey levels on average (a static camera has none).
    """
    max_baseline = max_baseline or max(8.0, 3 * min_baseline)
    out = []
    positions = cache.T[:, :3, 3]
    for s in np.unique(cache.seq):
        idx = np.flatnonzero(cache.seq == s)
        for k, i in enumerate(idx):
            if np.isfinite(positions[i]).all():
                prev = _nearest_moved(positions, i, idx[max(0, k - max_gap) : k][::-1], min_baseline, max_baseline)
                nxt = _nearest_moved(positions, i, idx[k + 1 : k + 1 + max_gap], min_baseline, max_baseline)
            else:
                if k == 0 or k == len(idx) - 1:
                    continue
                prev, nxt = idx[k - 1], idx[k + 1]
                gaps = (cache.t_ns[i] - cache.t_ns[prev], cache.t_ns[nxt] - cache.t_ns[i])
                if min(gaps) <= 0 or max(gaps) > 2 * min(gaps):  # a hole in the sequence (a split's sparse frames)
                    continue
                img = cache.images[i].astype(np.int16)
                if min(np.abs(cache.images[j].astype(np.int16) - img).mean() for j in (prev, nxt)) < min_change:
                    continue
            if prev is not None and nxt is not None:
                out.append((prev, i, nxt))
    return np.array(out, dtype=np.int64).reshape(-1, 3)


def _nearest_moved(positions, i, candidates, lo, hi):
    """The first of ``candidates`` whose camera is ``lo``..``hi`` metres from frame ``i``'s (None if one is beyond)."""
    for j in candidates:
        d = float(np.linalg.norm(positions[j] - positions[i]))
        if lo <= d <= hi:
            return j
        if d > hi:
            return None
    return None


def relative_pose(T_world_target: np.ndarray, T_world_source: np.ndarray) -> np.ndarray:
    """``T_source<-target``: maps points in the target camera's frame into the source camera's."""
    return np.linalg.inv(T_world_source) @ T_world_target


FLIP_X = np.diag([-1.0, 1.0, 1.0, 1.0])


class TripletDataset:
    """A torch Dataset of triplets; item: images (3,3,H,W) for the loss, net_input (3,H,W), K, poses, truth."""

    def __init__(self, cache: FrameCache, triplets: np.ndarray, augment: bool = True, seed: int = 0):
        self.cache, self.triplets, self.augment = cache, triplets, augment
        self.seed = seed
        self.epoch = 0  # set by the trainer: other augmentation each epoch, the same for the same (seed, epoch, item)

    def __len__(self) -> int:
        return len(self.triplets)

    def __getitem__(self, n: int) -> dict:
        import torch

        rng = np.random.default_rng((self.seed, self.epoch, int(n)))
        ids = self.triplets[n]
        imgs = np.stack([self.cache.images[i] for i in ids]).astype(np.float32) / 255.0  # (3, H, W, 3)
        K = self.cache.K[ids[1]].astype(np.float32).copy()
        T = self.cache.T
        poses = np.stack([relative_pose(T[ids[1]], T[ids[0]]), relative_pose(T[ids[1]], T[ids[2]])])
        truth = None if self.cache.truth is None else np.asarray(self.cache.truth[ids[1]], dtype=np.float32)
        w = imgs.shape[2]
        if self.augment and rng.random() < 0.5:
            imgs = imgs[:, :, ::-1]
            K[0, 2] = (w - 1) - K[0, 2]
            poses = FLIP_X @ poses @ FLIP_X  # the mirrored world moves mirrored
            truth = None if truth is None else truth[:, ::-1]
        net_input = color_jitter(imgs[1], rng) if self.augment else imgs[1]
        item = {
            "images": torch.from_numpy(np.ascontiguousarray(imgs.transpose(0, 3, 1, 2))),
            "net_input": torch.from_numpy(np.ascontiguousarray(net_input.transpose(2, 0, 1))),
            "K": torch.from_numpy(K),
            "poses": torch.from_numpy(poses.astype(np.float32)),
        }
        if truth is not None:
            item["truth"] = torch.from_numpy(np.ascontiguousarray(truth))
        return item


def color_jitter(img: np.ndarray, rng, brightness=0.2, contrast=0.2, saturation=0.2, hue=0.1) -> np.ndarray:
    """Monodepth2's jitter ranges: brightness/contrast/saturation x U(0.8, 1.2), hue shift U(-0.1, 0.1) turns."""
    import cv2

    x = img * rng.uniform(1 - brightness, 1 + brightness)
    mean = x.mean()
    x = (x - mean) * rng.uniform(1 - contrast, 1 + contrast) + mean
    grey = x @ np.array([0.299, 0.587, 0.114], np.float32)
    x = (x - grey[..., None]) * rng.uniform(1 - saturation, 1 + saturation) + grey[..., None]
    x = np.clip(x, 0, 1).astype(np.float32)
    shift = rng.uniform(-hue, hue)
    if abs(shift) > 1e-4:
        hsv = cv2.cvtColor(x, cv2.COLOR_RGB2HSV)  # float32: H in degrees
        hsv[..., 0] = (hsv[..., 0] + 360.0 * shift) % 360.0
        x = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return np.clip(x, 0, 1).astype(np.float32)
