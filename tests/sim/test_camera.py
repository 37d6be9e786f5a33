"""The sim camera: frames at the truth pose on the sim clock, deterministic, with optional sensor effects."""

from __future__ import annotations

import numpy as np
import pytest

from flights.common.frames import CameraMount, quat_from_euler
from flights.common.types import Frame, Intrinsics
from sim.camera import CameraEffects, SimCamera
from sim.city import build_city

SMALL = Intrinsics.from_hfov(96, 54, np.deg2rad(90))
POSE = (np.array([40.0, 10.0, -35.0]), quat_from_euler(0.0, 0.0, 0.4))


@pytest.fixture(scope="module")
def city():
    return build_city(3)


def test_defaults_are_the_paper_flight_camera(city):
    cam = SimCamera(city)
    assert (cam.intrinsics.width, cam.intrinsics.height) == (480, 270)
    assert cam.intrinsics.fx == pytest.approx(240.0)  # 90 degree hfov
    assert cam.mount.pitch == pytest.approx(np.deg2rad(-15))
    assert cam.rate_hz == 10.0


def test_capture_fills_truth_and_follows_the_sim_clock(city):
    cam = SimCamera(city, SMALL, rate_hz=20.0)
    try:
        frames = []
        for t_ns in range(0, 200_000_000, 4_000_000):  # 250 Hz sim steps for 0.2 s
            f = cam.maybe_capture(t_ns, *POSE)
            if f is not None:
                frames.append(f)
    finally:
        cam.close()
    assert [f.t_capture_ns for f in frames] == [0, 52_000_000, 100_000_000, 152_000_000]
    assert [f.seq for f in frames] == [0, 1, 2, 3]
    f = frames[0]
    assert isinstance(f, Frame) and f.image.shape == (54, 96, 3) and f.image.dtype == np.uint8
    assert f.truth_depth.shape == (54, 96) and f.truth_depth.dtype == np.float32
    np.testing.assert_array_equal(f.truth_pose[0], POSE[0])
    assert np.isposinf(f.truth_depth).any() and np.isfinite(f.truth_depth).mean() > 0.5
    assert f.intrinsics == SMALL and f.meta["mount"] == cam.mount


def test_same_seed_gives_identical_frames_with_noise(city):
    fx = CameraEffects(noise_std=3.0, shot_noise=0.5)
    from sim.city import _build_city

    fresh = _build_city(3, 1000.0, city.home)  # built again from the seed, not the cached World
    a, b = SimCamera(city, SMALL, effects=fx, seed=5), SimCamera(fresh, SMALL, effects=fx, seed=5)
    clean = SimCamera(city, SMALL)
    try:
        fa, fb, fc = a.capture(0, *POSE), b.capture(0, *POSE), clean.capture(0, *POSE)
        fa2 = a.capture(100_000_000, *POSE)
    finally:
        a.close(), b.close(), clean.close()
    np.testing.assert_array_equal(fa.image, fb.image)
    np.testing.assert_array_equal(fa.truth_depth, fb.truth_depth)
    diff = fa.image.astype(float) - fc.image
    assert 2.0 < diff.std() < 8.0  # noise is there, and about the size asked for
    assert not np.array_equal(fa.image, fa2.image)  # a fresh noise draw each frame
    np.testing.assert_array_equal(fa.truth_depth, fc.truth_depth)  # noise never touches the truth


def test_motion_blur_smears_only_when_moving(city):
    fx = CameraEffects(exposure_time_s=0.02, blur_samples=5)
    cam, still = SimCamera(city, SMALL, effects=fx), SimCamera(city, SMALL)
    try:
        sharp = still.capture(0, *POSE).image.astype(float)
        parked = cam.capture(0, *POSE, velocity_ned=np.zeros(3)).image.astype(float)
        spun = cam.capture(1, *POSE, omega_body=np.array([0.0, 0.0, 3.0])).image.astype(float)
    finally:
        cam.close(), still.close()
    grad = lambda img: np.abs(np.diff(img.mean(axis=2), axis=1)).mean()  # noqa: E731
    assert np.abs(parked - sharp).max() <= 1.0
    assert grad(spun) < 0.8 * grad(sharp)  # a yaw spin blurs horizontal detail


def test_lens_distortion_keeps_depth_of_real_surfaces(city):
    dist = Intrinsics(96, 54, 48.0, 48.0, 47.5, 26.5, (-0.25, 0.06, 0.0, 0.0, 0.0))
    cam, pin = SimCamera(city, dist), SimCamera(city, Intrinsics(96, 54, 48.0, 48.0, 47.5, 26.5))
    try:
        fd, fp = cam.capture(0, *POSE), pin.capture(0, *POSE)
    finally:
        cam.close(), pin.close()
    assert fd.image.shape == (54, 96, 3)
    # the centre pixel is undistorted; corners see further out than the pinhole does
    assert np.median(fd.truth_depth[24:31, 44:52]) == pytest.approx(np.median(fp.truth_depth[24:31, 44:52]), rel=0.05)
    assert not np.array_equal(fd.image, fp.image)
    # the remap is the plumb-bob model: OpenCV's projectPoints sends each undistorted ray to its pixel
    import cv2

    from sim.camera import _distortion_maps

    render, mx, my = _distortion_maps(dist)
    rays = np.stack([(mx - render.cx) / render.fx, (my - render.cy) / render.fy, np.ones_like(mx)], axis=-1)
    px, _ = cv2.projectPoints(
        rays.reshape(-1, 3).astype(np.float64), np.zeros(3), np.zeros(3), dist.K, np.array(dist.distortion)
    )
    u, v = np.meshgrid(np.arange(96), np.arange(54))
    assert np.abs(px.reshape(54, 96, 2) - np.stack([u, v], axis=-1)).max() < 0.01


def test_bad_rate_is_refused(city):
    with pytest.raises(ValueError, match="rate"):
        SimCamera(city, SMALL, rate_hz=0.0)


def test_mount_is_applied(city):
    """A nadir camera at 35 m over open ground sees ~35 m in the centre."""
    cam = SimCamera(city, SMALL, mount=CameraMount(pitch=-np.pi / 2))
    try:
        f = cam.capture(0, np.array([0.0, 0.0, -35.0]), quat_from_euler(0, 0, 0))  # above the home park
    finally:
        cam.close()
    assert f.truth_depth[27, 48] == pytest.approx(35.0 - 0.15, abs=0.2)


def test_auto_exposure_steers_a_dark_image_up(city):
    cam = SimCamera(city, SMALL, effects=CameraEffects(exposure=0.15, auto_exposure=True))
    try:
        levels = [cam.capture(k * 100_000_000, *POSE).image.mean() / 255 for k in range(6)]
    finally:
        cam.close()
    assert levels[0] < 0.3 and abs(levels[-1] - 0.45) < abs(levels[0] - 0.45) / 2


def test_lighting_is_configurable(city):
    from sim.render import Lighting

    dim = Lighting(sun_colour=(0.3, 0.3, 0.3), sky_colour=(0.1, 0.1, 0.12), shadows=False)
    a, b = SimCamera(city, SMALL), SimCamera(city, SMALL, lighting=dim)
    try:
        fa, fb = a.capture(0, *POSE), b.capture(0, *POSE)
    finally:
        a.close(), b.close()
    ground = np.isfinite(fa.truth_depth)
    assert fb.image[ground].mean() < 0.7 * fa.image[ground].mean()
    np.testing.assert_array_equal(fa.truth_depth, fb.truth_depth)
