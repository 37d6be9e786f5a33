"""Every model of a comparison timed the same way, one after another, on this machine (``compare --bench S``).

A record's own latencies are measured where each model ran: RTS-Mono in flight,
sharing two cores with the sim, renderer and recorder; Lite-Mono in a replay,
batched, with the machine to itself.  Their FPS cannot be ranked against each
other.  This bench loads each model the record names (at the input size its
card in the record says) with the same backend and threads, and times its
network on one frame for ``seconds`` (:func:`perception.runtime_backends.time_backend`,
as ``uavdepth models bench`` does): the report ranks by these figures and shows
the in-flight or replay ones apart.  A model this installation does not know
(a user's ONNX not imported here, a synthetic test record's) is left out, with
the reason.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from flights.common.errors import UserError
from flights.common.machine import cpu_model


@dataclass
class ModelBench:
    """One model's bench figures (``None`` with ``skipped`` when it could not be timed here)."""

    fps: float | None = None  # 1000 / median latency of the network alone
    latency_ms: dict = field(default_factory=dict)  # p50, p95
    backend: str = ""
    input_size: tuple[int, int] | None = None
    runs: int = 0
    skipped: str | None = None


def machine() -> str:
    """The CPU this bench ran on, in words (model name and cores)."""
    return f"{cpu_model()}, {os.cpu_count()} cores"


def bench_models(cards: dict[str, dict], seconds: float, backend: str = "auto", threads: int = 2) -> dict[str, ModelBench]:  # fmt: skip
    """``cards``: model name -> its card as the record holds it (for the input size it ran at)."""
    from perception import load_estimator
    from perception.runtime_backends import time_backend

    out = {}
    for name, card in cards.items():
        size = (card.get("input") or {}).get("size")
        try:
            est = load_estimator(name, input_size=tuple(size) if size else None, backend=backend, threads=threads)
        except (UserError, OSError, ValueError) as exc:
            out[name] = ModelBench(skipped=str(exc).splitlines()[0][:160])
            continue
        w, h = est.card.input.size
        x = np.random.default_rng(0).random((1, 3, h, w), dtype=np.float32)
        times = np.asarray(time_backend(est.backend, x, seconds=seconds), dtype=float)
        p50 = float(np.percentile(times, 50))
        out[name] = ModelBench(
            fps=1000.0 / p50,
            latency_ms={"p50": p50, "p95": float(np.percentile(times, 95))},
            backend=est.backend_label,
            input_size=(w, h),
            runs=int(times.size),
        )
    return out


__all__ = ["ModelBench", "bench_models", "cpu_model", "machine"]
