"""The renderer's depth and geometry against analytic answers (a plane, boxes) and a projected point."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from flights.common.frames import (
    CameraMount,
    camera_pose_ned,
    ned_to_enu,
    project,
    quat_from_euler,
    world_to_optical,
)
from flights.common.types import Intrinsics
from sim.render import Lighting, Renderer, pose_to_T_enu_optical
from sim.world import WorldBuilder
from sim.world_textures import LAYER, texture_layers

W, H = 160, 96


def _ground_world(half=3000.0, boxes=()):
    b = WorldBuilder()
    b.add_rect(-half, -half, half, half, 0.0, LAYER["grass"], (8, 8))
    for box in boxes:
        b.add_box(*box, LAYER["facade_brick"], LAYER["roof_flat"])
    return b.build(texture_layers(0))


def _rays_enu(K, T, width, height):
    """Unit-z rays (optical z = 1) through every pixel centre, in ENU, and the camera centre."""
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    d_opt = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    return d_opt @ T[:3, :3].T, T[:3, 3]


def _analytic_depth(K, T, width, height, boxes=(), half=3000.0):
    """z-depth of the first hit of each pixel's ray with the z=0 square and axis-aligned boxes (slab method)."""
    d, c = _rays_enu(K, T, width, height)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = np.where(d[..., 2] < 0, -c[2] / d[..., 2], np.inf)
        hit = c[None, None, :2] + t_plane[..., None] * d[..., :2]
        t_plane = np.where(np.all(np.abs(hit) <= half, axis=-1), t_plane, np.inf)
        best = t_plane
        for x0, y0, z0, x1, y1, z1 in boxes:
            lo, hi = np.array([x0, y0, z0]), np.array([x1, y1, z1])
            t0, t1 = (lo - c) / d, (hi - c) / d
            tn = np.minimum(t0, t1).max(axis=-1)
            tf = np.maximum(t0, t1).min(axis=-1)
            hit = (tf >= tn) & (tn > 0)
            best = np.where(hit & (tn < best), tn, best)
    return best  # optical z of the ray at parameter t equals t, since d_opt has z = 1


@pytest.fixture(scope="module")
def plane_renderer():
    r = Renderer(_ground_world(), W, H, lighting=Lighting(shadows=False))
    yield r
    r.close()


def test_plane_straight_down_is_its_height(plane_renderer):
    K = Intrinsics.from_hfov(W, H, np.deg2rad(70)).K
    pose = camera_pose_ned((10.0, -20.0, -37.5), quat_from_euler(0, 0, 0.3), CameraMount(pitch=-np.pi / 2))
    rgb, depth = plane_renderer.render(K, pose)
    assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
    assert depth.shape == (H, W) and depth.dtype == np.float32
    np.testing.assert_allclose(depth, 37.5, rtol=5e-3)
    assert np.abs(depth / 37.5 - 1).max() < 1e-4  # in fact float32-exact, far inside 0.5 %


@pytest.mark.parametrize("pitch_deg", [-15.0, -40.0])
def test_oblique_plane_within_half_percent_and_sky_is_inf(plane_renderer, pitch_deg):
    K = Intrinsics.from_hfov(W, H, np.deg2rad(90)).K
    pose = camera_pose_ned(
        (0.0, 0.0, -40.0), quat_from_euler(0.05, 0.02, 1.0), CameraMount(pitch=np.deg2rad(pitch_deg))
    )
    _, depth = plane_renderer.render(K, pose)
    truth = _analytic_depth(K, pose_to_T_enu_optical(pose), W, H)
    ground = np.isfinite(truth)  # the plane ends 3 km away; rays beyond it see sky
    assert ground.mean() > 0.5
    rel = np.abs(depth[ground] / truth[ground] - 1)
    assert rel.max() < 5e-3, f"worst {rel.max():.2e}"
    sky = ~np.isfinite(truth)
    if pitch_deg == -15.0:
        assert sky.any()
    assert np.all(np.isposinf(depth[sky]))


def test_box_scene_within_half_percent_over_the_whole_image():
    boxes = [(5, 20, 0, 15, 32, 12), (-18, 35, 0, -6, 45, 25), (-2, 60, 0, 8, 70, 6), (12, 45, 0, 20, 52, 30)]
    r = Renderer(_ground_world(boxes=boxes), W, H, lighting=Lighting(shadows=False))
    try:
        K = Intrinsics.from_hfov(W, H, np.deg2rad(90)).K
        pose = camera_pose_ned((0.0, 0.0, -14.0), quat_from_euler(0, 0, 0.05), CameraMount(pitch=np.deg2rad(-15)))
        _, depth = r.render(K, pose)
    finally:
        r.close()
    truth = _analytic_depth(K, pose_to_T_enu_optical(pose), W, H, [b for b in boxes])
    finite = np.isfinite(truth)
    assert np.array_equal(np.isfinite(depth), finite)
    rel = np.abs(depth[finite] / truth[finite] - 1)
    assert rel.max() < 5e-3, f"worst {rel.max():.2e} at {np.count_nonzero(rel > 5e-3)} pixels"
    assert (np.abs(truth[finite] - 30) < 25).any()  # the boxes are in view, not only the ground


def test_known_world_point_projects_to_its_rendered_pixel():
    """A small bright marker on the ground lands where frames.project says, within 1 px."""
    b = WorldBuilder()
    b.add_rect(-500, -500, 500, 500, 0.0, LAYER["asphalt"], (4, 4), tint=(0.2, 0.2, 0.2))
    marker_enu = np.array([7.0, 48.0, 0.01])
    s = 0.35
    b.add_rect(marker_enu[0] - s, marker_enu[1] - s, marker_enu[0] + s, marker_enu[1] + s, 0.01, LAYER["white"])
    world = b.build(texture_layers(0))
    intr = Intrinsics(320, 180, 200.0, 205.0, 158.3, 91.7)  # off-centre principal point, non-square pixels
    mount = CameraMount(position=(0.2, 0.05, 0.1), pitch=np.deg2rad(-25), yaw=np.deg2rad(4))
    position_ned, q_ned_body = np.array([3.0, 2.0, -18.0]), quat_from_euler(0.03, -0.05, 0.12)
    with Renderer(world, intr.width, intr.height, lighting=Lighting(shadows=False)) as r:
        rgb, _ = r.render(intr.K, camera_pose_ned(position_ned, q_ned_body, mount))
    marker_ned = ned_to_enu(marker_enu)  # the swap is its own inverse
    uv = project(intr.K, world_to_optical(marker_ned, position_ned, q_ned_body, mount))
    bright = rgb.mean(axis=2) > 150
    assert 2 < bright.sum() < 400
    vs, us = np.nonzero(bright)
    centroid = np.array([us.mean(), vs.mean()])
    assert np.linalg.norm(centroid - uv) < 1.0, f"rendered at {centroid}, projected to {uv}"


def test_no_gl_context_is_a_user_error():
    from flights.common.errors import UserError

    with pytest.raises(UserError, match="uavdepth doctor"):
        Renderer(_ground_world(half=10.0), 16, 16, backend="no-such-backend")


def test_a_process_that_renders_can_still_train_and_export_with_torch():
    # Mesa's llvmpipe brings its own LLVM; importing Triton (PyTorch's CUDA wheels bring it, and torch._dynamo
    # imports it) after that was a segmentation fault. In a fresh interpreter, as a user's process would be.
    script = """
import importlib.util
from sim.render import create_gl_context
create_gl_context("egl")
try:
    import triton
    print("triton imported after the GL context")
except ImportError:
    print("triton kept out")
if importlib.util.find_spec("torch") is not None:
    import torch._dynamo  # what an optimiser's first step and the ONNX exporter reach
    print("torch._dynamo imported")
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONFAULTHANDLER": "1"})  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert "triton kept out" in r.stdout, r.stdout
