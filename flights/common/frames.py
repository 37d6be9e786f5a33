"""Every coordinate-frame and geodesy conversion in uavdepth, in one place.

Frames (see DESIGN.md):

* **WGS84 geodetic** — latitude/longitude in *degrees* (a geographic
  coordinate is a named format, as in MAVLink, QGC and ROS NavSatFix) and
  altitude in metres above the ellipsoid/AMSL as given.
* **Local NED at home** — the vehicle's world frame (PX4's convention);
  x north, y east, z down, metres.  ENU is offered for maps and the renderer.
  This is the world frame of every record's ``/pose`` and ``/tf`` (``world``),
  whatever the source: "home" is the mission's home (the spec's
  ``mission.home``; the sim's truth origin).  An autopilot's own local frame
  has its origin where its estimator started (PX4: the first GPS fix), not at
  home, so ``fly`` moves live poses by one constant, the estimator origin's
  position at home (:meth:`mission.autopilot.Autopilot.use_home_frame`, written
  in the record's ``world_frame`` metadata); ``import`` shifts logged positions
  to the log's home; the sim's truth is at home already.
* **Body FRD** — x forward, y right, z down.
* **Camera optical** — x right, y down, z forward (OpenCV / ROS optical).

Quaternions are (w, x, y, z), Hamilton convention, and rotate a vector *from*
the child frame *into* the parent frame: ``v_ned = rotate(q_ned_body, v_body)``.
Euler angles are aerospace ZYX (yaw, then pitch, then roll), radians.
Conversion to other orders (Foxglove wants x, y, z, w) happens only through
:func:`quat_to_xyzw` / :func:`quat_from_xyzw`.

Geodesy is pymap3d's (exact ellipsoidal transforms through ECEF), not a
flat-earth approximation, so round trips hold to nanometres over kilometres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

# ---------------------------------------------------------------------------
# Geodesy
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class GeoPoint:
    """A WGS84 position: latitude and longitude in degrees, altitude in metres."""

    lat: float
    lon: float
    alt: float = 0.0

    def __post_init__(self) -> None:
        if not -90.0 <= self.lat <= 90.0:
            raise ValueError(f"latitude {self.lat} is outside [-90, 90] degrees")
        if not -180.0 <= self.lon <= 180.0:
            raise ValueError(f"longitude {self.lon} is outside [-180, 180] degrees")


# PX4 SITL's default home (Zurich), the home of every uavdepth default: the sim, its worlds, the training flights.
DEFAULT_HOME = GeoPoint(47.397742, 8.545594, 488.0)


def geodetic_to_ned(lat, lon, alt, home: GeoPoint) -> np.ndarray:
    """WGS84 (deg, deg, m) -> local NED metres at ``home``.  Broadcasts; last axis is (n, e, d)."""
    n, e, d = pymap3d.geodetic2ned(lat, lon, alt, home.lat, home.lon, home.alt)
    return np.stack(np.broadcast_arrays(n, e, d), axis=-1).astype(float)


def ned_to_geodetic(north, east, down, home: GeoPoint) -> np.ndarray:
    """Local NED metres at ``home`` -> WGS84; last axis is (lat_deg, lon_deg, alt_m)."""
    lat, lon, alt = pymap3d.ned2geodetic(north, east, down, home.lat, home.lon, home.alt)
    return np.stack(np.broadcast_arrays(lat, lon, alt), axis=-1).astype(float)


def geodetic_to_enu(lat, lon, alt, home: GeoPoint) -> np.ndarray:
    """WGS84 -> local ENU metres at ``home``; last axis is (e, n, u)."""
    e, n, u = pymap3d.geodetic2enu(lat, lon, alt, home.lat, home.lon, home.alt)
    return np.stack(np.broadcast_arrays(e, n, u), axis=-1).astype(float)


def enu_to_geodetic(east, north, up, home: GeoPoint) -> np.ndarray:
    """Local ENU metres at ``home`` -> WGS84; last axis is (lat_deg, lon_deg, alt_m)."""
    lat, lon, alt = pymap3d.enu2geodetic(east, north, up, home.lat, home.lon, home.alt)
    return np.stack(np.broadcast_arrays(lat, lon, alt), axis=-1).astype(float)


def ned_to_enu(v) -> np.ndarray:
    """Swap a NED vector (or array of them, last axis 3) into ENU."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(v) -> np.ndarray:
    """Swap an ENU vector (or array of them, last axis 3) into NED (the map is its own inverse)."""
    return ned_to_enu(v)


# Rotation taking ENU-frame vectors into NED (and back: it is symmetric and orthogonal).
R_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

# ---------------------------------------------------------------------------
# Quaternions (w, x, y, z)
# ---------------------------------------------------------------------------


def quat_normalize(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("cannot normalise a zero quaternion")
    return q / n


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b (apply b first, then a)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q) -> np.ndarray:
    """The inverse rotation of a unit quaternion."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_rotmat(q) -> np.ndarray:
    """Unit quaternion -> 3x3 rotation matrix R with v_parent = R @ v_child."""
    w, x, y, z = quat_normalize(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotmat_to_quat(R) -> np.ndarray:
    """3x3 rotation matrix -> unit quaternion with w >= 0 (Shepperd's method, stable near 180°)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = quat_normalize(q)
    return q if q[0] >= 0 else -q


def quat_rotate(q, v) -> np.ndarray:
    """Rotate vector(s) v (last axis 3) by unit quaternion q: child frame -> parent frame."""
    return np.asarray(v, dtype=float) @ quat_to_rotmat(q).T


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Aerospace ZYX Euler angles (rad) -> quaternion (w, x, y, z) of body in parent."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quat(q) -> tuple[float, float, float]:
    """Quaternion -> (roll, pitch, yaw) in radians, ZYX; pitch in [-pi/2, pi/2]."""
    w, x, y, z = quat_normalize(q)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return float(roll), float(pitch), float(yaw)


def quat_slerp(a, b, t: float) -> np.ndarray:
    """Spherical interpolation from a (t=0) to b (t=1) along the shorter arc."""
    a, b = quat_normalize(a), quat_normalize(b)
    dot = float(np.dot(a, b))
    if dot < 0:
        b, dot = -b, -dot
    if dot > 0.9995:  # nearly parallel: lerp is exact enough and avoids 0/0
        return quat_normalize(a + t * (b - a))
    theta = np.arccos(dot)
    return (np.sin((1 - t) * theta) * a + np.sin(t * theta) * b) / np.sin(theta)


def quat_to_xyzw(q) -> np.ndarray:
    """(w, x, y, z) -> (x, y, z, w) for formats (Foxglove, ROS, scipy) that want it."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def quat_from_xyzw(q) -> np.ndarray:
    """(x, y, z, w) -> (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


# ---------------------------------------------------------------------------
# Body FRD <-> NED
# ---------------------------------------------------------------------------


def body_to_ned(q_ned_body, v_body) -> np.ndarray:
    """A body-FRD vector expressed in NED, given the attitude quaternion."""
    return quat_rotate(q_ned_body, v_body)


def ned_to_body(q_ned_body, v_ned) -> np.ndarray:
    """A NED vector expressed in body FRD."""
    return quat_rotate(quat_conjugate(q_ned_body), v_ned)


# ---------------------------------------------------------------------------
# Camera optical <-> body
# ---------------------------------------------------------------------------

# Columns are the optical axes in FRD for a camera looking straight forward:
# optical x (right) = body y, optical y (down) = body z, optical z (forward) = body x.
R_BODY_OPTICAL_FORWARD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the vehicle.

    ``position`` is the optical centre in body FRD metres.  ``pitch``, ``yaw``
    and ``roll`` are radians of the camera relative to the body, in the gimbal
    convention of MAVLink: pitch negative looks down (-pi/2 is nadir), yaw
    positive turns right.
    """

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pitch: float = 0.0
    yaw: float = 0.0
    roll: float = 0.0

    def rotation_body_optical(self) -> np.ndarray:
        """R with v_body = R @ v_optical."""
        return quat_to_rotmat(quat_from_euler(self.roll, self.pitch, self.yaw)) @ R_BODY_OPTICAL_FORWARD

    def quat_body_optical(self) -> np.ndarray:
        return rotmat_to_quat(self.rotation_body_optical())

    def to_dict(self) -> dict:
        """The JSON form in records and on the camera stream."""
        return {"position": list(self.position), "pitch": self.pitch, "yaw": self.yaw, "roll": self.roll}

    @classmethod
    def from_dict(cls, d: dict) -> CameraMount:
        return cls(tuple(float(x) for x in d["position"]), float(d["pitch"]), float(d["yaw"]), float(d["roll"]))


def optical_to_body(mount: CameraMount, p_optical) -> np.ndarray:
    """Points in the camera optical frame -> body FRD (rotation and lever arm)."""
    return np.asarray(p_optical, dtype=float) @ mount.rotation_body_optical().T + np.asarray(mount.position)


def body_to_optical(mount: CameraMount, p_body) -> np.ndarray:
    """Points in body FRD -> camera optical frame."""
    return (np.asarray(p_body, dtype=float) - np.asarray(mount.position)) @ mount.rotation_body_optical()


def camera_pose_ned(position_ned, q_ned_body, mount: CameraMount) -> tuple[np.ndarray, np.ndarray]:
    """World pose of the camera optical frame: (position in NED, quaternion NED<-optical)."""
    p = np.asarray(position_ned, dtype=float) + quat_rotate(q_ned_body, np.asarray(mount.position))
    q = quat_multiply(q_ned_body, mount.quat_body_optical())
    return p, quat_normalize(q)


def world_to_optical(points_ned, position_ned, q_ned_body, mount: CameraMount) -> np.ndarray:
    """World NED points -> camera optical frame, for a vehicle at the given pose."""
    p_cam, q_cam = camera_pose_ned(position_ned, q_ned_body, mount)
    return (np.asarray(points_ned, dtype=float) - p_cam) @ quat_to_rotmat(q_cam)


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The 3x3 pinhole matrix K."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def project(K, points_optical) -> np.ndarray:
    """Pinhole projection of optical-frame points (last axis 3, z > 0) to pixel (u, v)."""
    p = np.asarray(points_optical, dtype=float)
    uvw = p @ np.asarray(K, dtype=float).T
    return uvw[..., :2] / uvw[..., 2:3]
