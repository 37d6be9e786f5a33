"""The simulated flight camera: a mounted pinhole camera rendering a World at the vehicle's truth pose.

:class:`SimCamera` turns a vehicle pose on the sim clock into a
:class:`flights.common.types.Frame` with ``truth_depth`` (metric z-depth along
the optical axis, +inf for sky) and ``truth_pose`` (the *vehicle* pose the
frame was rendered at: position NED, q_ned_body).  The camera pose follows
from the :class:`~flights.common.frames.CameraMount` through
:func:`flights.common.frames.camera_pose_ned`.

Defaults are the paper's flight camera: 480 x 270, 90 degree horizontal field
of view, looking forward and pitched down 15 degrees, 10 Hz.

Sensor effects (:class:`CameraEffects`), all off by default so frames are
exact: read noise and shot noise (seeded per frame, so a run is
reproducible), an exposure gain with optional auto-exposure, motion blur (the
shutter stays open ``exposure_time_s`` while the vehicle moves at the given
velocity and body rates; depth is the pose at the capture time) and lens
distortion from ``Intrinsics.distortion`` (OpenCV plumb-bob): the scene is
rendered through a wider ideal pinhole and resampled, bilinear for the image
and nearest for depth so depth values stay those of real surfaces.

The renderer (and its GL context) is made on the thread of the first
``capture`` and must stay on that thread.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flights.common.frames import CameraMount, camera_pose_ned, quat_multiply, quat_normalize
from flights.common.types import (
    DEFAULT_CAMERA_HEIGHT,
    DEFAULT_CAMERA_HFOV_DEG,
    DEFAULT_CAMERA_PITCH_DEG,
    DEFAULT_CAMERA_WIDTH,
    Frame,
    Intrinsics,
)
from sim.world import World

DEFAULT_WIDTH, DEFAULT_HEIGHT = DEFAULT_CAMERA_WIDTH, DEFAULT_CAMERA_HEIGHT
DEFAULT_HFOV_RAD = np.deg2rad(DEFAULT_CAMERA_HFOV_DEG)
DEFAULT_MOUNT = CameraMount(pitch=np.deg2rad(DEFAULT_CAMERA_PITCH_DEG))
DEFAULT_RATE_HZ = 10.0


def default_intrinsics(
    width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT, hfov_rad: float = DEFAULT_HFOV_RAD
) -> Intrinsics:
    return Intrinsics.from_hfov(width, height, hfov_rad)


@dataclass(frozen=True)
class CameraEffects:
    """What a real sensor adds.  Noise is in 8-bit digital numbers (DN)."""

    noise_std: float = 0.0  # read noise, DN
    shot_noise: float = 0.0  # photon noise: std = shot_noise * sqrt(signal in DN)
    exposure: float = 1.0  # gain on scene radiance before the tone curve
    auto_exposure: bool = False  # steer the gain so the mean image level is ~ 0.45
    exposure_time_s: float = 0.0  # > 0: motion blur over this shutter time, centred on the capture time
    blur_samples: int = 5  # sub-frames averaged for motion blur


def _rotvec_quat(rotvec) -> np.ndarray:
    rv = np.asarray(rotvec, dtype=float)
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = rv / angle
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


class SimCamera:
    """A camera on the simulated vehicle.  ``capture(t_ns, position_ned, q_ned_body)`` -> Frame."""

    def __init__(
        self,
        world: World,
        intrinsics: Intrinsics | None = None,
        mount: CameraMount | None = None,
        rate_hz: float = DEFAULT_RATE_HZ,
        noise: float | None = None,
        seed: int = 0,
        effects: CameraEffects | None = None,
        lighting=None,
    ):
        if not 0.0 < rate_hz <= 240.0:
            raise ValueError(f"camera rate {rate_hz} Hz is outside (0, 240]")
        self.world = world
        self.intrinsics = intrinsics or default_intrinsics()
        self.mount = mount or DEFAULT_MOUNT
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / rate_hz))
        effects = effects or CameraEffects()
        if noise is not None:
            effects = CameraEffects(**{**effects.__dict__, "noise_std": float(noise)})
        self.effects = effects
        self.seed = int(seed)
        self.seq = 0
        self._next_ns: int | None = None
        self._renderer = None
        self._gain = effects.exposure
        self._distortion = None  # (render intrinsics, map_x, map_y) when the lens distorts
        self.lighting = lighting  # sim.render.Lighting, or None for the default sun and sky

    # -- schedule ---------------------------------------------------------------

    def due(self, t_ns: int) -> bool:
        """Whether a frame is due at sim time ``t_ns`` (the first call starts the schedule)."""
        return self._next_ns is None or t_ns >= self._next_ns

    def maybe_capture(self, t_ns: int, position_ned, q_ned_body, **motion) -> Frame | None:
        """``capture`` if a frame is due at ``t_ns``, else None: call it at every sim step."""
        return self.capture(t_ns, position_ned, q_ned_body, **motion) if self.due(t_ns) else None

    # -- rendering --------------------------------------------------------------

    def _render_intrinsics(self) -> Intrinsics:
        intr = self.intrinsics
        if not any(intr.distortion):
            return intr
        if self._distortion is None:
            self._distortion = _distortion_maps(intr)
        return self._distortion[0]

    def renderer(self):
        """The Renderer (made on first use, on the calling thread)."""
        if self._renderer is None:
            from sim.render import Renderer

            r = self._render_intrinsics()
            self._renderer = Renderer(self.world, r.width, r.height, lighting=self.lighting)
        return self._renderer

    def capture(self, t_ns: int, position_ned, q_ned_body, *, velocity_ned=None, omega_body=None) -> Frame:
        """Render the frame for a vehicle at (position NED m, q_ned_body) at sim time ``t_ns``.

        ``velocity_ned`` (m/s) and ``omega_body`` (rad/s, FRD) are used for motion blur only.
        """
        t_ns = int(t_ns)
        position_ned = np.asarray(position_ned, dtype=float)
        q_ned_body = quat_normalize(np.asarray(q_ned_body, dtype=float))
        renderer = self.renderer()
        K = self._render_intrinsics().K
        fx = self.effects
        blur = fx.exposure_time_s > 0 and fx.blur_samples > 1 and (velocity_ned is not None or omega_body is not None)
        pose = camera_pose_ned(position_ned, q_ned_body, self.mount)
        rgb, depth = renderer.render(K, pose, exposure=self._gain)
        if blur:
            acc = rgb.astype(np.float32)
            v = np.zeros(3) if velocity_ned is None else np.asarray(velocity_ned, float)
            w = np.zeros(3) if omega_body is None else np.asarray(omega_body, float)
            offsets = np.linspace(-0.5, 0.5, fx.blur_samples) * fx.exposure_time_s
            for dt in offsets:
                if dt == 0.0:
                    continue
                q = quat_multiply(q_ned_body, _rotvec_quat(w * dt))
                sub, _ = renderer.render(K, camera_pose_ned(position_ned + v * dt, q, self.mount), exposure=self._gain)
                acc += sub
            n = len(offsets) if 0.0 in offsets else len(offsets) + 1
            rgb = np.clip(acc / n + 0.5, 0, 255).astype(np.uint8)
        if self._distortion is not None:
            import cv2

            _, mx, my = self._distortion
            rgb = cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            depth = cv2.remap(depth, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        if fx.auto_exposure:
            level = float(rgb.mean()) / 255.0
            self._gain = float(np.clip(self._gain * (0.45 / max(level, 1e-3)) ** 0.5, 0.1, 10.0))
        if fx.noise_std > 0 or fx.shot_noise > 0:
            rng = np.random.default_rng([self.seed & 0xFFFFFFFF, self.seq])
            img = rgb.astype(np.float32)
            std = np.sqrt(fx.noise_std**2 + fx.shot_noise**2 * img)
            img += rng.standard_normal(img.shape, dtype=np.float32) * std
            rgb = np.clip(img + 0.5, 0, 255).astype(np.uint8)
        frame = Frame(
            t_capture_ns=t_ns,
            image=rgb,
            intrinsics=self.intrinsics,
            seq=self.seq,
            truth_depth=depth,
            truth_pose=(position_ned.copy(), q_ned_body.copy()),
            meta={
                "source": "sim",
                "mount": self.mount,
                "camera_pose_ned": (pose[0], pose[1]),
                "world_seed": self.world.seed,
                "exposure": self._gain,
            },
        )
        self.seq += 1
        self._next_ns = (t_ns if self._next_ns is None else self._next_ns) + self.period_ns
        if self._next_ns <= t_ns:  # fell behind (a slow caller): re-anchor rather than burst
            self._next_ns = t_ns + self.period_ns
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _distortion_maps(intr: Intrinsics):
    """Ideal-pinhole render intrinsics covering the distorted view, and cv2.remap maps into that render."""
    w, h = intr.width, intr.height
    k1, k2, p1, p2, k3 = (tuple(intr.distortion) + (0.0,) * 5)[:5]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    xd, yd = (u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy
    x, y = xd.copy(), yd.copy()
    for _ in range(50):  # fixed-point inversion of the plumb-bob model (what OpenCV's undistortPoints does)
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2**3
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x, y = (xd - dx) / radial, (yd - dy) / radial
    fx, fy = intr.fx, intr.fy
    # the render keeps the focal length (same sampling density at the centre) and grows to cover the view
    left, right = -x.min() * fx, x.max() * fx
    top, bottom = -y.min() * fy, y.max() * fy
    rw = int(min(np.ceil(left + right) + 2, 3 * w))
    rh = int(min(np.ceil(top + bottom) + 2, 3 * h))
    rcx, rcy = left + 1.0, top + 1.0
    render = Intrinsics(rw, rh, fx, fy, rcx, rcy)
    map_x = (x * fx + rcx).astype(np.float32)
    map_y = (y * fy + rcy).astype(np.float32)
    return render, map_x, map_y
