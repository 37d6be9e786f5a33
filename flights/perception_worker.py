"""The perception worker: depth models run on a thread that always takes the newest frame.

The camera delivers at its rate; inference may be slower.  Queueing every
frame would make depth ever later, so the worker holds one pending frame:
``submit`` replaces it, and the frame it replaces is *dropped* (counted, and
handed to ``on_dropped`` so the record still gets its image).  Every frame
submitted ends in exactly one of ``inferred`` or ``dropped`` once the worker
is closed — the counters add up, and each result carries the running counts
that go into ``/depth/<model>/stats``.

With ``block=True`` (a lockstep sim flight) ``submit`` waits instead for the
worker to take the frame still pending, so nothing is dropped and the caller —
and, through the camera stream, sim time — goes at the worker's pace.

All models run on the same frames, one after another, so they share drops;
a per-model failure is recorded in ``errors`` and does not stop the others.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from flights.common.types import Frame


@dataclass
class WorkerCounts:
    frames_in: int = 0
    frames_inferred: int = 0
    frames_dropped: int = 0


@dataclass
class Inference:
    """One frame's results: ``results[model]`` is the estimator's DepthResult."""

    frame: Frame
    results: dict = field(default_factory=dict)
    counts: WorkerCounts = field(default_factory=WorkerCounts)
    age_ms: float = 0.0  # wall time from submit to the last model's result


class PerceptionWorker:
    def __init__(
        self,
        estimators: dict,
        on_result: Callable[[Inference], None],
        on_dropped: Callable[[Frame, WorkerCounts], None] | None = None,
        block: bool = False,
    ):
        self.estimators = estimators
        self.block = block
        self._on_result, self._on_dropped = on_result, on_dropped
        self.counts = WorkerCounts()
        self.errors: dict[str, str] = {}
        self._pending: tuple[Frame, float] | None = None
        self._cond = threading.Condition()
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="perception", daemon=True)
        self._thread.start()

    def submit(self, frame: Frame) -> None:
        """Offer a frame; never blocks (but with ``block``). A frame still waiting is dropped in favour of this one."""
        dropped = None
        with self._cond:
            while self.block and self._pending is not None and not self._closing:
                self._cond.wait(0.5)
            self.counts.frames_in += 1
            if self._pending is not None:
                dropped = self._pending[0]
                self.counts.frames_dropped += 1
            self._pending = (frame, time.monotonic())
            snapshot = WorkerCounts(**vars(self.counts))
            self._cond.notify()
        if dropped is not None and self._on_dropped is not None:
            self._on_dropped(dropped, snapshot)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._closing)
                if self._pending is None:
                    return
                (frame, t_submit), self._pending = self._pending, None
                self._cond.notify_all()  # a blocked submit may go on
            results = {}
            for name, est in self.estimators.items():
                try:
                    results[name] = est.infer(frame.image)
                except Exception as exc:  # one model failing must not stop the flight or the others
                    self.errors[name] = f"{type(exc).__name__}: {exc}"
            with self._cond:
                self.counts.frames_inferred += 1
                snapshot = WorkerCounts(**vars(self.counts))
            self._on_result(Inference(frame, results, snapshot, (time.monotonic() - t_submit) * 1e3))

    def close(self, drain: bool = True, timeout_s: float = 60.0) -> WorkerCounts:
        """Stop the worker. ``drain`` infers the frame still pending; otherwise it is dropped."""
        dropped = None
        with self._cond:
            if not drain and self._pending is not None:
                dropped = self._pending[0]
                self._pending = None
                self.counts.frames_dropped += 1
            self._closing = True
            self._cond.notify_all()
        if dropped is not None and self._on_dropped is not None:
            self._on_dropped(dropped, WorkerCounts(**vars(self.counts)))
        self._thread.join(timeout_s)
        return self.counts
