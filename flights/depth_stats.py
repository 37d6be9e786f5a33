"""The ``/depth/<model>/stats`` contract: one dataclass that ``fly``, ``replay`` and the synthetic recorder write.

One stats message goes with each depth map, at its capture time::

    latency_ms       {"total": ms, ...stages}  the runtime's timings for this frame
    relative         the model's depth is up to a scale (card ``output.relative``)
    scale            metres per unit of this depth map: 1 for metric models, the ground-plane scale
                     (:func:`perception.metrics.flight_scale`) for relative ones, null where it cannot
                     be told; recorded, never applied (``/depth/<model>`` holds what the model said)
    frames_in        camera frames offered to the model so far
    frames_inferred  of those, frames that got depth
    frames_dropped   frames skipped because the model was busy (0 in replay)
    age_ms           capture to result, in flight (null in replay)
    replay           written by ``uavdepth replay`` (its latency is batched inference, not in-flight)

Records written before this contract lack some keys; :meth:`DepthStats.from_dict` reads them with the
defaults above, so ``compare`` reads old and new records alike.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from flights.common import frames as fr
from perception.metrics import flight_scale


@dataclass(frozen=True)
class DepthStats:
    latency_ms: dict = field(default_factory=dict)
    relative: bool = False
    frames_in: int | None = None
    frames_inferred: int | None = None
    frames_dropped: int | None = None
    scale: float | None = None
    age_ms: float | None = None
    replay: bool = False

    @property
    def total_latency_ms(self) -> float | None:
        total = self.latency_ms.get("total") if isinstance(self.latency_ms, dict) else None
        return None if total is None else float(total)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> DepthStats:
        d = d or {}
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d and d[k] is not None})

    def write(self, rec, model: str, t_ns: int) -> None:
        """Log this as ``/depth/<model>/stats`` at ``t_ns`` (the depth map's capture time) in ``rec``."""
        rec.log_depth_stats(model, t_ns, self.to_dict())


def depth_scale(depth: np.ndarray, relative: bool, intrinsics, pose, mount) -> float | None:
    """:func:`perception.metrics.flight_scale` for a depth map from its frame's intrinsics, pose and camera mount.

    ``pose`` is (position NED at home, q NED<-body) or None; height above ground is height above home
    (a flat world at home's altitude, which is what the ground-plane scale assumes anyway).
    """
    K = R = height = None
    if pose is not None and intrinsics is not None and mount is not None:
        K = intrinsics.scaled(depth.shape[1], depth.shape[0]).K
        R = fr.quat_to_rotmat(pose[1]) @ mount.rotation_body_optical()
        height = float(-pose[0][2])
    return flight_scale(depth, relative, K, R, height)
