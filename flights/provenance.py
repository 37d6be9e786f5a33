"""What a record says about where it came from: software versions and model cards, as metadata."""

from __future__ import annotations

import functools
import platform
import sys
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version

PACKAGES = ("uavdepth", "numpy", "foxglove-sdk", "mcap", "onnxruntime", "openvino", "opencv-python-headless",
            "mavsdk", "pymavlink", "jsbsim")  # fmt: skip


@functools.lru_cache(maxsize=1)
def software_versions() -> dict[str, str]:
    """Versions of Python and the packages a record depends on (cached: metadata look-ups are slow)."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def estimator_metadata(name: str, est) -> dict:
    """The ``model/<name>`` metadata record of an estimator: its card, the input size it ran at, and its backend.

    ``est`` is a :class:`perception.runtime.DepthEstimator`; its card is a :class:`perception.card.ModelCard`.
    """
    card = est.card.to_dict()
    size = (card.get("input") or {}).get("size")
    meta = {"card": card, "backend": getattr(est, "backend_label", "")}
    if size:
        meta["input_size"] = "{}x{}".format(*size)
    return meta
