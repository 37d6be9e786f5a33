"""What a record says about where it came from: software versions and model cards, as metadata."""

from __future__ import annotations

import dataclasses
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


def card_dict(card) -> dict:
    """A model card (perception's ModelCard, a dataclass, or a dict) as plain data."""
    if card is None:
        return {}
    if hasattr(card, "to_dict"):
        return card.to_dict()
    if dataclasses.is_dataclass(card):
        return dataclasses.asdict(card)
    if isinstance(card, dict):
        return dict(card)
    return {"name": str(card)}


def estimator_metadata(name: str, est) -> dict:
    """The ``model/<name>`` metadata record of an estimator: its card, the input size it ran at, and its backend."""
    card = card_dict(getattr(est, "card", None))
    size = (card.get("input") or {}).get("size")
    meta = {"card": card, "backend": getattr(est, "backend_label", "")}
    if size:
        meta["input_size"] = "{}x{}".format(*size)
    return meta
