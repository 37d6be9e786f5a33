"""Small value types that several packages exchange: camera intrinsics and a camera frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flights.common.frames import intrinsics_matrix


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height``.

    ``distortion`` holds OpenCV's plumb-bob coefficients (k1, k2, p1, p2, k3);
    all zero means an ideal pinhole.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def K(self) -> np.ndarray:
        return intrinsics_matrix(self.fx, self.fy, self.cx, self.cy)

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_rad: float) -> Intrinsics:
        """Square pixels, principal point at the centre, horizontal field of view ``hfov_rad``."""
        f = (width / 2.0) / np.tan(hfov_rad / 2.0)
        return cls(width, height, f, f, width / 2.0, height / 2.0)

    def to_dict(self) -> dict:
        """The JSON form in records and on the camera stream."""
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx,
                "cy": self.cy, "distortion": list(self.distortion)}  # fmt: skip

    @classmethod
    def from_dict(cls, d: dict) -> Intrinsics:
        """The inverse of :meth:`to_dict`; a missing ``distortion`` is an ideal pinhole."""
        distortion = tuple(float(k) for k in d.get("distortion", (0.0,) * 5))
        return cls(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]),
                   distortion)  # fmt: skip

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera resampled to another resolution."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, self.distortion)


# The default flight camera, the paper's: 480 x 270, 90 degrees of horizontal field of view, looking
# forward and pitched down 15 degrees.  The sim camera and a flight spec's camera both start from it.
DEFAULT_CAMERA_WIDTH, DEFAULT_CAMERA_HEIGHT = 480, 270
DEFAULT_CAMERA_HFOV_DEG = 90.0
DEFAULT_CAMERA_PITCH_DEG = -15.0


@dataclass
class Frame:
    """One camera image: ``image`` is H x W x 3 uint8 **RGB**, ``t_capture_ns`` on the flight clock.

    ``truth_depth`` (H x W float32 metres, inf for sky) and ``truth_pose``
    ((position NED, quaternion NED<-body)) exist only for simulated cameras.
    """

    t_capture_ns: int
    image: np.ndarray
    intrinsics: Intrinsics
    seq: int = 0
    truth_depth: np.ndarray | None = None
    truth_pose: tuple[np.ndarray, np.ndarray] | None = None
    meta: dict = field(default_factory=dict)
