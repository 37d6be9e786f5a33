"""The city's rendered depth against an independent ray cast (trimesh + Embree) of the same triangles."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from flights.common.frames import CameraMount, camera_pose_ned, quat_from_euler
from flights.common.types import Intrinsics
from sim.city import build_city
from sim.render import DETAIL_DISTANCE_M, Renderer, pose_to_T_enu_optical


@pytest.fixture(scope="module")
def world():
    # embreex is in the dev extra: the check must run, not skip, when it is missing
    assert trimesh.ray.has_embree, "embreex is not installed (pip install -e '.[dev]')"
    return build_city(11)


def _raycast_depth(caster, K, T, width, height):
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    d_opt = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1).reshape(-1, 3)
    dirs = d_opt @ T[:3, :3].T
    origins = np.repeat(T[:3, 3][None], len(dirs), axis=0)
    locations, ray_index, _ = caster.intersects_location(
        origins, dirs / np.linalg.norm(dirs, axis=1, keepdims=True), multiple_hits=False
    )
    depth = np.full(len(dirs), np.inf)
    depth[ray_index] = (locations - T[:3, 3]) @ T[:3, 2]  # z along the optical axis
    return depth.reshape(height, width)


@pytest.mark.parametrize(
    "position_ned, yaw_deg, pitch_deg",
    [((0.0, 0.0, -40.0), 0.0, -15.0), ((120.0, -180.0, -25.0), 60.0, -30.0), ((-260.0, 90.0, -70.0), 200.0, -55.0)],
)
@pytest.mark.parametrize("detail_distance_m", [None, DETAIL_DISTANCE_M])
def test_rendered_depth_matches_raycast_on_99_percent_of_pixels(
    world, position_ned, yaw_deg, pitch_deg, detail_distance_m
):
    """Full geometry, and the default far-detail culling against the same culled geometry."""
    w, h = 192, 108
    K = Intrinsics.from_hfov(w, h, np.deg2rad(90)).K
    pose = camera_pose_ned(
        np.array(position_ned), quat_from_euler(0, 0, np.deg2rad(yaw_deg)), CameraMount(pitch=np.deg2rad(pitch_deg))
    )
    with Renderer(world, w, h, detail_distance_m=detail_distance_m) as r:
        _, depth = r.render(K, pose)
    T = pose_to_T_enu_optical(pose)
    caster = trimesh.ray.ray_pyembree.RayMeshIntersector(world.to_trimesh(T[:3, 3], detail_distance_m))
    truth = _raycast_depth(caster, K, T, w, h)
    both = np.isfinite(truth) & np.isfinite(depth)
    with np.errstate(invalid="ignore"):
        agree = np.where(both, np.abs(depth / truth - 1) < 0.01, np.isinf(truth) & np.isinf(depth))
    assert agree.mean() >= 0.99, f"only {agree.mean():.2%} of pixels agree within 1 %"
    assert both.mean() > 0.5  # mostly city, not sky
