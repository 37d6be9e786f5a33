"""Benchmark the sim renderer: frames per second along a flight over the procedural city.

Renders RGB + metric depth (read back to numpy, as SimCamera does) at
640x192 (the depth network's input) and 480x270 (the paper's flight camera)
along a 30-40 m loop over the city like the demo flight, after a few warm-up
frames.  Prints one JSON object on its last line:

    {"fps_640x192": ..., "fps_480x270": ..., "world_triangles": ..., "world_mb": ..., ...}

world_mb is the geometry + texture bytes the renderer uploads (1 MB = 1e6 bytes, before mipmaps).
Target: >= 60 FPS at 640x192 on a 2-core machine with Mesa llvmpipe.  FPS is wall-clock and
suffers from anything else running; cpu_ms_per_frame (all threads) says what a frame costs.

    .venv/bin/python bench/render.py [--seed 0] [--frames 200]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time

import numpy as np

from flights.common.frames import CameraMount, camera_pose_ned, quat_from_euler
from flights.common.types import Intrinsics
from sim.city import build_city
from sim.render import Renderer


def flight_poses(n: int, up: float = 0.0):
    """A loop like the demo spec's: out north 250 m, east 200 m, back, at 30-40 m (+ ``up``), yaw along the track."""
    corners = np.array(
        [[0, 0, -30], [250, 0, -30], [250, 200, -35], [-50, 200, -40], [-50, 0, -35], [0, 0, -30]], float
    )
    corners[:, 2] -= up
    seg = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    s = np.linspace(0, seg.sum(), n, endpoint=False)
    mount = CameraMount(position=(0.15, 0.0, 0.05), pitch=np.deg2rad(-15))
    poses = []
    for d in s:
        i = min(np.searchsorted(np.cumsum(seg), d, side="right"), len(seg) - 1)
        f = (d - np.cumsum(seg)[i] + seg[i]) / seg[i]
        p = corners[i] + f * (corners[i + 1] - corners[i])
        heading = np.arctan2(*(corners[i + 1] - corners[i])[[1, 0]])
        q = quat_from_euler(0.02 * np.sin(d / 7), -0.05, heading)  # forward flight: a little nose-down, some roll
        poses.append(camera_pose_ned(p, q, mount))
    return poses


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)  # all threads: ours and llvmpipe's rasteriser threads
    return r.ru_utime + r.ru_stime


def fps(world, width: int, height: int, poses, warmup: int = 5):
    K = Intrinsics.from_hfov(width, height, np.deg2rad(90)).K
    with Renderer(world, width, height) as r:
        for p in poses[:warmup]:
            r.render(K, p)
        times = []
        c0 = _cpu_s()
        t0 = time.perf_counter()
        for p in poses:
            t = time.perf_counter()
            rgb, depth = r.render(K, p)
            times.append(time.perf_counter() - t)
        total = time.perf_counter() - t0
        cpu_ms = (_cpu_s() - c0) / len(poses) * 1e3
        renderer = r.ctx.info.get("GL_RENDERER", "?")
    return len(poses) / total, 1.0 / float(np.median(times)), cpu_ms, renderer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()
    t = time.perf_counter()
    world = build_city(args.seed)
    build_s = time.perf_counter() - t
    poses = flight_poses(args.frames)
    fps_a, fps_a_med, cpu_a, renderer = fps(world, 640, 192, poses)
    fps_b, fps_b_med, cpu_b, _ = fps(world, 480, 270, poses)
    result = {
        "fps_640x192": round(fps_a, 1),
        "fps_480x270": round(fps_b, 1),
        "fps_640x192_median_frame": round(fps_a_med, 1),
        "fps_480x270_median_frame": round(fps_b_med, 1),
        # CPU time per frame over all threads: what the frame costs, whatever else loads the machine
        "cpu_ms_per_frame_640x192": round(cpu_a, 1),
        "cpu_ms_per_frame_480x270": round(cpu_b, 1),
        "world_triangles": world.triangles,
        "world_mb": round(world.nbytes / 1e6, 1),
        "world_build_s": round(build_s, 2),
        "frames": args.frames,
        "renderer": renderer,
        "cpus": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
