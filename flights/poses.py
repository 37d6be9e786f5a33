"""The pose buffer: vehicle poses from telemetry, interpolated to a frame's capture time (never "latest").

Telemetry (odometry at 30–50 Hz) and camera frames arrive on their own
schedules.  A frame's pose is the buffer's pose *at the frame's capture time*:
position linearly interpolated, attitude slerped, between the two samples that
bracket it.  When the newest sample is still older than the frame (telemetry
lags the camera by a few ms), :meth:`PoseBuffer.wait_at` waits for the
bracketing sample instead of extrapolating; past ``max_extrapolate_ns`` it
gives up and returns the held pose flagged ``extrapolated`` so the flight goes
on (a frame is never held hostage by a lost link).

Thread-safe: telemetry tasks add, the frame pipeline reads.
"""

from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass

import numpy as np

from flights.common import frames


@dataclass(frozen=True)
class Pose:
    """A vehicle pose on the flight clock: NED position (m) and attitude q NED<-body (w, x, y, z)."""

    t_ns: int
    position_ned: np.ndarray
    q_ned_body: np.ndarray
    status: str = "sample"  # "sample" | "interpolated" | "extrapolated"


class PoseBuffer:
    """Time-ordered pose samples of the last ``horizon_s`` seconds."""

    def __init__(self, horizon_s: float = 20.0, max_gap_s: float = 1.0):
        self._t: list[int] = []
        self._p: list[np.ndarray] = []
        self._q: list[np.ndarray] = []
        self._horizon_ns = int(horizon_s * 1e9)
        self._max_gap_ns = int(max_gap_s * 1e9)  # samples further apart than this are not interpolated between
        self._cond = threading.Condition()

    def __len__(self) -> int:
        return len(self._t)

    @property
    def newest_ns(self) -> int | None:
        with self._cond:
            return self._t[-1] if self._t else None

    def add(self, t_ns: int, position_ned, q_ned_body) -> None:
        """Insert a sample (out-of-order arrivals are placed by time; a repeated time replaces)."""
        p = np.asarray(position_ned, dtype=float).reshape(3)
        q = frames.quat_normalize(np.asarray(q_ned_body, dtype=float).reshape(4))
        with self._cond:
            i = bisect.bisect_left(self._t, t_ns)
            if i < len(self._t) and self._t[i] == t_ns:
                self._p[i], self._q[i] = p, q
            else:
                self._t.insert(i, int(t_ns))
                self._p.insert(i, p)
                self._q.insert(i, q)
            cut = bisect.bisect_left(self._t, self._t[-1] - self._horizon_ns)
            if cut:
                del self._t[:cut], self._p[:cut], self._q[:cut]
            self._cond.notify_all()

    def at(self, t_ns: int, max_extrapolate_ns: int = 0) -> Pose | None:
        """The pose at ``t_ns``; None when no sample brackets it (and it is farther than ``max_extrapolate_ns``)."""
        with self._cond:
            return self._at(int(t_ns), max_extrapolate_ns)

    def _at(self, t: int, max_extrapolate_ns: int) -> Pose | None:
        ts = self._t
        if not ts:
            return None
        i = bisect.bisect_left(ts, t)
        if i < len(ts) and ts[i] == t:
            return Pose(t, self._p[i].copy(), self._q[i].copy(), "sample")
        if 0 < i < len(ts) and ts[i] - ts[i - 1] <= self._max_gap_ns:
            t0, t1 = ts[i - 1], ts[i]
            a = (t - t0) / (t1 - t0)
            p = self._p[i - 1] + a * (self._p[i] - self._p[i - 1])
            q = frames.quat_slerp(self._q[i - 1], self._q[i], a)
            return Pose(t, p, q, "interpolated")
        # Outside the samples (or across a gap): hold the nearest one, if close enough.
        j = min((k for k in (i - 1, i) if 0 <= k < len(ts)), key=lambda k: abs(ts[k] - t))
        if abs(ts[j] - t) <= max_extrapolate_ns:
            return Pose(t, self._p[j].copy(), self._q[j].copy(), "extrapolated")
        return None

    def wait_at(self, t_ns: int, timeout_s: float, max_extrapolate_ns: int = 500_000_000) -> Pose | None:
        """Wait (up to ``timeout_s`` wall time) for a sample at or after ``t_ns``, then interpolate."""
        t_ns = int(t_ns)
        with self._cond:
            self._cond.wait_for(lambda: bool(self._t) and self._t[-1] >= t_ns, timeout=timeout_s)
            pose = self._at(t_ns, 0)
            return pose if pose is not None else self._at(t_ns, max_extrapolate_ns)
