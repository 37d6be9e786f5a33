"""A synthetic, sim-like flight record with exact truth: a flat ground seen by a moving, pitched camera.

For tests and benchmarks that need a record with known geometry without
running the simulator: the depth of every pixel is the analytic ray/ground
intersection, so truth, poses and a "model" derived from truth are exact.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from flights.common import frames
from flights.common.types import Intrinsics
from flights.depth_stats import DepthStats
from flights.record import RecordWriter


def ground_depth(position_ned, q_ned_body, mount: frames.CameraMount, intr: Intrinsics) -> np.ndarray:
    """z-depth (m) of the ground plane (NED z = 0) for every pixel; inf where a ray misses it (sky)."""
    pc, qc = frames.camera_pose_ned(position_ned, q_ned_body, mount)
    v, u = np.mgrid[0 : intr.height, 0 : intr.width]
    rays = np.stack([(u + 0.5 - intr.cx) / intr.fx, (v + 0.5 - intr.cy) / intr.fy, np.ones(u.shape)], -1)
    down = rays @ frames.quat_to_rotmat(qc)[2]  # NED z component of each ray (z_optical = 1)
    with np.errstate(divide="ignore"):
        t = np.where(down > 1e-6, -pc[2] / down, np.inf)
    return t.astype(np.float32)


def texture(depth: np.ndarray, seed: int) -> np.ndarray:
    """An RGB image whose brightness follows inverse depth, with some texture (JPEG-friendly)."""
    rng = np.random.default_rng(seed)
    with np.errstate(divide="ignore"):
        inv = np.where(np.isfinite(depth), 1.0 / np.maximum(depth, 1.0), 0.0)
    base = 60 + 190 * inv / max(inv.max(), 1e-6)
    img = np.stack([base, base * 0.9, np.where(np.isfinite(depth), base * 0.7, 230)], -1)
    img = img + rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_synthetic_record(
    path: str | Path,
    n_frames: int = 20,
    size: tuple[int, int] = (96, 64),
    models: dict[str, Callable[[np.ndarray, np.random.Generator], np.ndarray]] | None = None,
    truth: bool = True,
    rate_hz: float = 10.0,
    pose_noise_m: float = 0.0,
    depth_codec: str = "log16z",
    depth_preview_hz: float = 0.0,
) -> Path:
    """Fly north at 8 m/s, 30 m up, camera pitched 30° down; ``models[name](truth, rng)`` gives each depth.

    ``depth_codec`` as the record's (``32FC1`` writes a record as older versions did); ``depth_preview_hz`` its
    colourised depth previews (none by default).
    """
    w, h = size
    intr = Intrinsics.from_hfov(w, h, np.radians(90))
    mount = frames.CameraMount((0.15, 0.0, 0.05), np.radians(-30), 0.0, 0.0)
    rng = np.random.default_rng(0)
    with RecordWriter(path, block_when_full=True, depth_codec=depth_codec, depth_preview_hz=depth_preview_hz) as rec:
        rec.write_metadata("uavdepth", {"kind": "synthetic", "clock": "sim"})
        rec.write_metadata("camera", {"intrinsics": intr.to_dict(), "mount": mount.to_dict()})
        for name in models or {}:
            rec.write_metadata(f"model/{name}", {"card": {"name": name, "weights": "synthetic"}})
        for i in range(n_frames):
            t_ns = 1_000_000_000 + int(i * 1e9 / rate_hz)
            t_s = i / rate_hz
            p = np.array([8.0 * t_s, 0.0, -30.0])
            q = frames.quat_from_euler(0.0, 0.0, 0.02 * t_s)
            depth = ground_depth(p, q, mount, intr)
            rec.log_image(t_ns, texture(depth, i))
            rec.log_calibration(t_ns, intr)
            rec.log_pose(t_ns, p + rng.normal(0, pose_noise_m, 3) if pose_noise_m else p, q)
            rec.log_tf(t_ns, "world", "base_link", p, q)
            rec.log_telemetry(t_ns, {"armed": True, "flight_mode": "MISSION", "ground_speed_m_s": 8.0})
            if truth:
                rec.log_truth_depth(t_ns, depth)
                rec.log_pose(t_ns, p, q, topic="/truth/pose")
            for name, fn in (models or {}).items():
                rec.log_depth(name, t_ns, fn(depth, rng).astype(np.float32))
                DepthStats(latency_ms={"total": 10.0 + len(name)}, frames_in=i + 1, frames_inferred=i + 1,
                           frames_dropped=0, scale=1.0).write(rec, name, t_ns)  # fmt: skip
            if i == n_frames // 2:
                rec.log_event(t_ns, "item_reached", "waypoint 1", seq=1)
    return Path(path)
