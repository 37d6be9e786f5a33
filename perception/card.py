"""Model cards: what a depth (or pose) network is, what it expects and what it outputs.

A card is YAML validated into a frozen :class:`ModelCard` (errors name the file,
key path and line).  The same card is embedded as JSON in every ONNX file we
export (metadata key ``uavdepth.card``), so an exported file carries its own
contract; the other metadata keys (``name``, ``input_size``, ...) repeat the
main facts for tools such as Netron.

Input contract: one float32 tensor ``(N, 3, H, W)``, RGB (``input.color``)
scaled to [0, 1] then ``(x - mean) / std``.  Output: ``(N, 1, H, W)`` (or
``(N, H, W)``) float32 — a sigmoid ``disparity`` mapped to depth as
``1 / (1/max_depth + (1/min_depth - 1/max_depth) * sigmoid)`` (Monodepth2's
convention), or ``depth`` in metres.  ``relative: true`` means the depth is
right only up to an unknown scale (self-supervised monocular training); see
:mod:`perception.metrics` for the scale policy.

Weights: ``untrained`` built-ins are a seeded random initialisation; a
``trained`` built-in ships its files in the repository (``weights.checkpoint``
and/or ``weights.onnx``, paths relative to the perception package folder, see
:mod:`perception.registry`) and says how it was trained (``training``) and how
it scored on held-out frames (``heldout_metrics``); both are absent otherwise.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from flights.common.config import Located, build, load_yaml, to_plain

CARD_METADATA_KEY = "uavdepth.card"


@dataclass(frozen=True)
class InputSpec:
    size: tuple[int, int]  # (width, height) the network runs at
    multiple: int = field(default=16, metadata={"range": (1, 1024)})  # sides must be divisible by this
    color: Literal["rgb", "bgr"] = "rgb"
    mean: tuple[float, float, float] = (0.45, 0.45, 0.45)
    std: tuple[float, float, float] = (0.225, 0.225, 0.225)
    # stretch: resize the whole camera image to the network size (aspect not kept);
    # crop: scale to cover the network size keeping aspect, centre-crop (depth outside the crop is nan).
    resize: Literal["stretch", "crop"] = "stretch"

    def __post_init__(self):
        w, h = self.size
        if w <= 0 or h <= 0:
            raise ValueError(f"input.size must be positive, got {w}x{h}")
        if w % self.multiple or h % self.multiple:
            raise ValueError(f"input.size {w}x{h}: both sides must be divisible by {self.multiple}")
        if not all(math.isfinite(v) for v in (*self.mean, *self.std)):
            raise ValueError("input.mean and input.std must be finite numbers")
        if any(s <= 0 for s in self.std):
            raise ValueError("input.std must be positive")


@dataclass(frozen=True)
class OutputSpec:
    kind: Literal["disparity", "depth", "pose"]
    min_depth: float = field(default=0.1, metadata={"range": (1e-6, None)})
    max_depth: float = field(default=100.0, metadata={"range": (1e-6, None)})
    relative: bool = True

    def __post_init__(self):
        # NaN would pass the comparison below and turn every depth map into NaN.
        if not (math.isfinite(self.min_depth) and math.isfinite(self.max_depth)):
            raise ValueError(
                "output.min_depth and output.max_depth must be finite numbers (metres), "
                f"got {self.min_depth} and {self.max_depth}"
            )
        if self.max_depth <= self.min_depth:
            raise ValueError(f"output.max_depth ({self.max_depth}) must exceed output.min_depth ({self.min_depth})")


@dataclass(frozen=True)
class WeightsSpec:
    status: Literal["untrained", "trained", "user"]
    seed: int = 0  # the seeded random initialisation of untrained built-ins
    checkpoint: str | None = None  # a PyTorch checkpoint the built-in is exported from, when trained
    onnx: str | None = None  # a trained built-in's shipped ONNX file (its size is read from the file)

    def __post_init__(self):
        if self.onnx and self.status != "trained":
            raise ValueError(f"weights.onnx: only trained weights ship an ONNX file (status is {self.status})")
        if self.status == "trained" and not (self.checkpoint or self.onnx):
            raise ValueError("weights: status trained needs a checkpoint, an onnx file, or both")


@dataclass(frozen=True)
class TrainingSpec:
    """How a trained built-in's weights were made."""

    data: str  # what it was trained on
    recipe: str  # losses, schedule, augmentation: enough to train it again
    resolution: tuple[int, int]  # (width, height) of the training input
    steps: int = field(metadata={"range": (0, None)})
    wall_time_s: float = field(metadata={"range": (0, None)})
    hardware: str


@dataclass(frozen=True)
class HeldoutMetrics:
    """Eigen metrics of the shipped weights on frames kept out of training (80 m cap, median scaling)."""

    abs_rel: float = field(metadata={"range": (0, None)})
    sq_rel: float = field(metadata={"range": (0, None)})
    rmse: float = field(metadata={"range": (0, None)})
    rmse_log: float = field(metadata={"range": (0, None)})
    a1: float = field(metadata={"range": (0, 1)})
    a2: float = field(metadata={"range": (0, 1)})
    a3: float = field(metadata={"range": (0, 1)})
    frames: int = field(metadata={"range": (1, None)})


@dataclass(frozen=True)
class ModelCard:
    name: str
    version: str
    task: Literal["depth", "pose"]
    description: str
    params: int
    gflops: float  # multiply-accumulates x 1e-9 at input.size (the papers' "FLOPs")
    input: InputSpec
    output: OutputSpec
    weights: WeightsSpec
    licence: str
    training_data: str
    architecture: str | None = None  # the perception.nets builder of a built-in; null for user models
    paper: str = ""
    training: TrainingSpec | None = None  # trained weights only
    heldout_metrics: HeldoutMetrics | None = None  # trained weights only

    def __post_init__(self):
        if self.weights.status == "untrained" and (self.training or self.heldout_metrics):
            raise ValueError("training and heldout_metrics describe trained weights; weights.status is untrained")

    # The flat names callers read.
    @property
    def input_size(self) -> tuple[int, int]:
        return self.input.size

    @property
    def output_kind(self) -> str:
        return self.output.kind

    @property
    def min_depth(self) -> float:
        return self.output.min_depth

    @property
    def max_depth(self) -> float:
        return self.output.max_depth

    @property
    def weights_status(self) -> str:
        return self.weights.status

    @property
    def input_channels(self) -> int:
        """3 (one RGB image) for depth networks, 6 (a frame pair) for pose networks."""
        return 6 if self.task == "pose" else 3

    @property
    def params_m(self) -> float:
        return self.params / 1e6

    def at_size(self, width: int, height: int) -> ModelCard:
        """The same model at another input size (GFLOPs scale with the pixel count; checks divisibility)."""
        if (width, height) == self.input.size:
            return self
        w0, h0 = self.input.size
        try:
            inp = dataclasses.replace(self.input, size=(int(width), int(height)))
        except ValueError as exc:
            from flights.common.errors import UserError

            raise UserError(f"model {self.name}: {exc}") from None
        return dataclasses.replace(self, input=inp, gflops=round(self.gflops * width * height / (w0 * h0), 3))

    def with_weights(self, status: str, checkpoint: str | None = None) -> ModelCard:
        """The same network with other weights: no shipped ONNX; training facts kept only for the same checkpoint."""
        same = checkpoint == self.weights.checkpoint
        return dataclasses.replace(
            self,
            weights=dataclasses.replace(self.weights, status=status, checkpoint=checkpoint, onnx=None),
            training=self.training if same else None,
            heldout_metrics=self.heldout_metrics if same else None,
        )

    def to_dict(self) -> dict:
        plain = to_plain(self)
        for key in ("training", "heldout_metrics"):  # absent, not null, on untrained cards
            if plain[key] is None:
                del plain[key]
        return plain

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


def card_from_dict(data: dict, source: str = "<card>") -> ModelCard:
    """Validate plain data (e.g. the JSON embedded in an ONNX file) into a card."""
    return build(ModelCard, data, Located(data, {}, source))


def load_card(path: str | Path) -> ModelCard:
    """Read a YAML card; errors name the file, key and line."""
    doc = load_yaml(path)
    return build(ModelCard, doc.data, doc)


def onnx_metadata(card: ModelCard) -> dict[str, str]:
    """The metadata_props written into an exported ONNX file."""
    return {
        CARD_METADATA_KEY: card.to_json(),
        "name": card.name,
        "version": card.version,
        "input_size": "{}x{}".format(*card.input.size),
        "normalisation": json.dumps({"scale": 1 / 255, "mean": card.input.mean, "std": card.input.std}),
        "color": card.input.color,
        "output_kind": card.output.kind,
        "min_depth": str(card.output.min_depth),
        "max_depth": str(card.output.max_depth),
        "relative": str(card.output.relative).lower(),
        "weights": card.weights.status,
        "training_data": card.training_data,
        "licence": card.licence,
    }


__all__ = [
    "CARD_METADATA_KEY",
    "HeldoutMetrics",
    "InputSpec",
    "ModelCard",
    "OutputSpec",
    "TrainingSpec",
    "WeightsSpec",
    "card_from_dict",
    "load_card",
]
