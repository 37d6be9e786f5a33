"""Frames and geodesy: round trips (property tests) and known reference values."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from flights.common import frames as F

home_st = st.builds(
    F.GeoPoint,
    lat=st.floats(-80, 80),
    lon=st.floats(-179, 179),
    alt=st.floats(-100, 3000),
)
offset_st = st.floats(-5000, 5000)
angle_st = st.floats(-math.pi, math.pi)
quat_st = (
    st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1).map(F.quat_normalize)
)


@settings(max_examples=200, deadline=None)
@given(home_st, offset_st, offset_st, st.floats(-1000, 1000))
def test_ned_geodetic_round_trip(home, n, e, d):
    lat, lon, alt = F.ned_to_geodetic(n, e, d, home)
    back = F.geodetic_to_ned(lat, lon, alt, home)
    np.testing.assert_allclose(back, [n, e, d], rtol=1e-9, atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(home_st, offset_st, offset_st, st.floats(-1000, 1000))
def test_enu_is_ned_reordered(home, e, n, u):
    geo = F.enu_to_geodetic(e, n, u, home)
    ned = F.geodetic_to_ned(*geo, home)
    np.testing.assert_allclose(ned, [n, e, -u], atol=1e-6)
    np.testing.assert_allclose(F.ned_to_enu(ned), [e, n, u], atol=1e-6)


def test_known_geodesy_values():
    home = F.GeoPoint(47.397742, 8.545594, 488.0)
    # One arc-minute of latitude is ~1855 m here (meridian radius of curvature at 47.4°).
    n, e, d = F.geodetic_to_ned(home.lat + 1 / 60, home.lon, home.alt, home)
    assert abs(n - 1853.6) < 1.5 and abs(e) < 1e-6 and 0 < d < 0.5  # the earth curves away: point is below
    # 100 m east at the equator is 100/6378137 rad of longitude.
    eq = F.GeoPoint(0.0, 0.0, 0.0)
    lat, lon, alt = F.ned_to_geodetic(0.0, 100.0, 0.0, eq)
    assert abs(lon - math.degrees(100 / 6378137.0)) < 1e-9
    assert abs(lat) < 1e-12


@settings(max_examples=200, deadline=None)
@given(angle_st, st.floats(-1.5, 1.5), angle_st)
def test_euler_quat_round_trip(roll, pitch, yaw):
    q = F.quat_from_euler(roll, pitch, yaw)
    assert abs(np.linalg.norm(q) - 1) < 1e-12
    r2, p2, y2 = F.euler_from_quat(q)
    q2 = F.quat_from_euler(r2, p2, y2)
    assert min(np.linalg.norm(q - q2), np.linalg.norm(q + q2)) < 1e-9


@settings(max_examples=200, deadline=None)
@given(quat_st)
def test_rotmat_quat_round_trip(q):
    q2 = F.rotmat_to_quat(F.quat_to_rotmat(q))
    assert min(np.linalg.norm(q - q2), np.linalg.norm(q + q2)) < 1e-9
    R = F.quat_to_rotmat(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1) < 1e-12


@settings(max_examples=100, deadline=None)
@given(quat_st, st.lists(st.floats(-100, 100), min_size=3, max_size=3))
def test_body_ned_round_trip_and_multiply(q, v):
    back = F.ned_to_body(q, F.body_to_ned(q, v))
    np.testing.assert_allclose(back, v, rtol=1e-9, atol=1e-9)
    # rotating by q then by its conjugate is the identity quaternion
    ident = F.quat_multiply(F.quat_conjugate(q), q)
    assert min(np.linalg.norm(ident - [1, 0, 0, 0]), np.linalg.norm(ident + [1, 0, 0, 0])) < 1e-12


def test_known_attitudes():
    # Yaw 90° (facing east): body forward is NED east.
    q = F.quat_from_euler(0, 0, math.pi / 2)
    np.testing.assert_allclose(F.body_to_ned(q, [1, 0, 0]), [0, 1, 0], atol=1e-12)
    # Pitch up 30°: body forward points up (negative down).
    q = F.quat_from_euler(0, math.radians(30), 0)
    np.testing.assert_allclose(F.body_to_ned(q, [1, 0, 0]), [math.cos(math.radians(30)), 0, -0.5], atol=1e-12)
    # Roll right 90°: body right points down.
    q = F.quat_from_euler(math.pi / 2, 0, 0)
    np.testing.assert_allclose(F.body_to_ned(q, [0, 1, 0]), [0, 0, 1], atol=1e-12)


def test_xyzw_order():
    q = F.quat_from_euler(0.1, 0.2, 0.3)
    np.testing.assert_array_equal(F.quat_from_xyzw(F.quat_to_xyzw(q)), q)
    assert F.quat_to_xyzw([1, 2, 3, 4]).tolist() == [2, 3, 4, 1]


def test_slerp_endpoints_and_midpoint():
    a, b = F.quat_from_euler(0, 0, 0), F.quat_from_euler(0, 0, 1.0)
    np.testing.assert_allclose(F.quat_slerp(a, b, 0), a, atol=1e-12)
    np.testing.assert_allclose(F.quat_slerp(a, b, 1), b, atol=1e-12)
    assert abs(F.euler_from_quat(F.quat_slerp(a, b, 0.5))[2] - 0.5) < 1e-12


def test_camera_mount_forward_and_pitched():
    level = F.CameraMount()
    # optical z (forward) is body x; optical x (right) is body y; optical y (down) is body z
    np.testing.assert_allclose(F.optical_to_body(level, [0, 0, 1]), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(F.optical_to_body(level, [1, 0, 0]), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(F.optical_to_body(level, [0, 1, 0]), [0, 0, 1], atol=1e-12)
    down = F.CameraMount(position=(0.2, 0, 0.1), pitch=math.radians(-15))
    axis = F.optical_to_body(down, [0, 0, 1]) - np.array([0.2, 0, 0.1])
    np.testing.assert_allclose(axis, [math.cos(math.radians(15)), 0, math.sin(math.radians(15))], atol=1e-12)
    nadir = F.CameraMount(pitch=-math.pi / 2)
    np.testing.assert_allclose(F.optical_to_body(nadir, [0, 0, 1]), [0, 0, 1], atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(quat_st, st.lists(st.floats(-50, 50), min_size=3, max_size=3), angle_st, st.floats(-1.5, 0.5))
def test_world_optical_round_trip(q, pos, yaw, pitch):
    mount = F.CameraMount(position=(0.1, -0.05, 0.2), pitch=pitch, yaw=yaw)
    pts = np.array([[10.0, 3.0, -2.0], [-4.0, 8.0, 1.0]])
    cam = F.world_to_optical(pts, pos, q, mount)
    p_cam, q_cam = F.camera_pose_ned(pos, q, mount)
    back = F.quat_rotate(q_cam, cam) + p_cam
    np.testing.assert_allclose(back, pts, rtol=1e-9, atol=1e-9)


def test_projection_principal_point():
    K = F.intrinsics_matrix(300, 300, 240, 135)
    np.testing.assert_allclose(F.project(K, [0, 0, 5]), [240, 135])
    np.testing.assert_allclose(F.project(K, [1, -0.5, 10]), [270, 120])


def test_geopoint_range_checked():
    import pytest

    with pytest.raises(ValueError):
        F.GeoPoint(91, 0)
