"""perception: depth networks — definitions, ONNX export, the torch-free runtime, training, metrics.

Public API (importing this package is light: the runtime loads on first use, and
nothing here imports torch)::

    from perception import load_estimator, list_models, ModelCard, DepthEstimator, DepthResult
    from perception.metrics import eigen_metrics, median_scale, ground_plane_scale

    est = load_estimator("rtsmono-xs", input_size=(640, 192), backend="auto", threads=2)
    res = est.infer(rgb)          # H x W x 3 uint8 RGB -> DepthResult(native_m, latency_ms, relative)
    res.depth_m                   # at camera resolution (made on first use); native_m at the network's

PyTorch definitions are in :mod:`perception.nets` and the exporter in
:mod:`perception.export` (both need the ``train`` extra).
"""

from __future__ import annotations

from flights.common.lazy import lazy_getattr

_LAZY = {
    "load_estimator": "perception.runtime",
    "DepthEstimator": "perception.runtime",
    "DepthResult": "perception.runtime",
    "ModelCard": "perception.card",
    "load_card": "perception.card",
    "list_models": "perception.registry",
    "get_card": "perception.registry",
    "import_model": "perception.registry",
}

__all__ = sorted(_LAZY)
__getattr__ = lazy_getattr(__name__, _LAZY)
