"""The torch-free depth runtime: camera image in, metric-or-relative depth out (at camera resolution, or the network's).

``load_estimator(name_or_path, ...)`` gives a :class:`DepthEstimator` for a
registered model (built-in or imported) or a path to an ``.onnx`` file (its
card is the one embedded at export, else a ``.yaml`` of the same stem next to
it).  ``est.infer(rgb)`` takes an H x W x 3 uint8 image (RGB unless
``color="bgr"``) and returns a :class:`DepthResult`.

Pre-processing (:class:`Preprocessor`): resize the camera image to the
network size by the card's policy — ``stretch`` (whole image, aspect not kept;
how KITTI-trained networks see a camera image) or ``crop`` (scale to cover,
centre-crop; depth outside the crop is nan) — with area interpolation when
shrinking, linear when enlarging; then RGB/255, ``(x - mean) / std``, CHW.

Post-processing: disparity -> depth by the card (``1 / (1/max + (1/min -
1/max) * disp)``), or depth as is; non-finite or non-positive values become
nan.  That is ``DepthResult.native_m``: the camera's whole view at the scale
the network saw it — the network's own size for ``stretch``, the covering
scale for ``crop`` (nan outside the crop).  Records store it: it holds all the
network said, at a quarter of the camera's pixels for a 320x96 network and a
480x270 camera.  ``DepthResult.depth_m`` is it resized (linear) to the camera
resolution, made on first use, so a flight that only records never pays for it.

Relative models (card ``output.relative: true``) give depth up to an unknown
scale; ``DepthResult.relative`` says so and the caller scales it with
:func:`perception.metrics.median_scale` (sim, against truth) or
:func:`perception.metrics.ground_plane_scale` (real flights, from height above
ground) — the runtime does not guess a scale.

Latency per call is split into ``pre``, ``infer``, ``post`` and ``total`` (ms);
``infer_batch`` runs one batched inference and gives each result its share.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from flights.common.errors import UserError
from perception.card import CARD_METADATA_KEY, ModelCard, card_from_dict, load_card
from perception.runtime_backends import open_backend


@dataclass(frozen=True)
class Geometry:
    """Where the network input sits in the camera image, and in the camera's view at the network's scale.

    ``box`` is the camera-pixel box (x0, y0, x1, y1) the network input covers; ``native_size`` is the
    camera's whole view at the scale the network saw it, and ``native_box`` where the network's output
    sits in it (all of it for ``stretch``).
    """

    camera_size: tuple[int, int]  # (width, height)
    box: tuple[int, int, int, int]
    native_size: tuple[int, int]
    native_box: tuple[int, int, int, int]


@dataclass
class DepthResult:
    """One frame's depth: ``native_m`` float32 at the network's scale, ``depth_m`` at camera resolution (nan = unknown).

    ``latency_ms`` covers the work ``infer`` did; ``depth_m``'s resize is made when first asked for.
    """

    native_m: np.ndarray
    latency_ms: dict[str, float]
    relative: bool
    model: str = ""
    network_output: np.ndarray | None = field(default=None, repr=False)  # raw output at network size
    geometry: Geometry | None = field(default=None, repr=False)  # None: native_m is at camera resolution

    @cached_property
    def depth_m(self) -> np.ndarray:
        """H x W float32 at camera resolution."""
        return self.native_m if self.geometry is None else to_camera(self.native_m, self.geometry)


def to_camera(native: np.ndarray, geo: Geometry) -> np.ndarray:
    """A depth map at the network's scale (``DepthResult.native_m``) -> camera resolution, nan outside a crop."""
    w, h = geo.camera_size
    nx0, ny0, nx1, ny1 = geo.native_box
    net = native[ny0:ny1, nx0:nx1]
    x0, y0, x1, y1 = geo.box
    if (x0, y0, x1, y1) == (0, 0, w, h):
        return cv2.resize(net, (w, h), interpolation=cv2.INTER_LINEAR) if net.shape != (h, w) else net
    canvas = np.full((h, w), np.nan, dtype=np.float32)
    canvas[y0:y1, x0:x1] = cv2.resize(net, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
    return canvas


def check_image(image, where: str = "image") -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise UserError(f"{where}: expected a numpy array H x W x 3 uint8, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise UserError(
            f"{where}: expected dtype uint8 (0-255), got {image.dtype}; convert with "
            "(img * 255).clip(0, 255).astype(np.uint8) if it is float in [0, 1]"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        raise UserError(f"{where}: expected shape H x W x 3, got {image.shape}")
    if image.shape[0] < 2 or image.shape[1] < 2:
        raise UserError(f"{where}: image {image.shape[1]}x{image.shape[0]} is too small")
    return image


class Preprocessor:
    """Camera image -> normalised CHW float32 network input, plus the geometry to map depth back."""

    def __init__(self, card: ModelCard, color: str = "rgb"):
        if color not in ("rgb", "bgr"):
            raise UserError(f"color {color!r}: choose rgb or bgr")
        self.size = card.input.size
        self.policy = card.input.resize
        self.swap = color != card.input.color  # feed the network the channel order its card names
        mean = np.asarray(card.input.mean, dtype=np.float32)
        std = np.asarray(card.input.std, dtype=np.float32)
        # (x / 255 - mean) / std == x * a + b, one fused multiply-add per pixel
        self.a = (1.0 / (255.0 * std)).astype(np.float32)
        self.b = (-mean / std).astype(np.float32)

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, Geometry]:
        check_image(image)
        h, w = image.shape[:2]
        nw, nh = self.size
        if self.policy == "crop":
            s = max(nw / w, nh / h)
            cw, ch = min(w, round(nw / s)), min(h, round(nh / s))  # camera box that maps onto the network input
            x0, y0 = (w - cw) // 2, (h - ch) // 2
            box = (x0, y0, x0 + cw, y0 + ch)
            src = image[y0 : y0 + ch, x0 : x0 + cw]
            vw, vh = max(nw, round(w * s)), max(nh, round(h * s))  # the whole view at the network's scale
            vx, vy = min(round(x0 * s), vw - nw), min(round(y0 * s), vh - nh)
            geo = Geometry((w, h), box, (vw, vh), (vx, vy, vx + nw, vy + nh))
        else:
            src = image
            geo = Geometry((w, h), (0, 0, w, h), (nw, nh), (0, 0, nw, nh))
        sh, sw = src.shape[:2]
        interp = cv2.INTER_AREA if (sw > nw and sh > nh) else cv2.INTER_LINEAR
        resized = cv2.resize(src, (nw, nh), interpolation=interp) if (sw, sh) != (nw, nh) else src
        if self.swap:
            resized = resized[:, :, ::-1]
        x = resized.astype(np.float32) * self.a + self.b
        return np.ascontiguousarray(x.transpose(2, 0, 1)), geo


class Postprocessor:
    """Network output (H x W at network size) -> depth in metres (or model units) over the camera's whole view."""

    def __init__(self, card: ModelCard):
        self.kind = card.output.kind
        self.inv_max = 1.0 / card.output.max_depth
        self.span = 1.0 / card.output.min_depth - self.inv_max

    def to_depth(self, out: np.ndarray) -> np.ndarray:
        out = out.astype(np.float32, copy=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = 1.0 / (self.inv_max + self.span * out) if self.kind == "disparity" else out.copy()
        depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
        return depth.astype(np.float32, copy=False)

    def native(self, out: np.ndarray, geo: Geometry) -> np.ndarray:
        """Depth over the camera's whole view at the network's scale (nan outside a crop)."""
        depth = self.to_depth(out)
        vw, vh = geo.native_size
        if depth.shape == (vh, vw):
            return depth
        canvas = np.full((vh, vw), np.nan, dtype=np.float32)
        x0, y0, x1, y1 = geo.native_box
        canvas[y0:y1, x0:x1] = depth
        return canvas

    def __call__(self, out: np.ndarray, geo: Geometry) -> np.ndarray:
        """Depth at camera resolution."""
        return to_camera(self.native(out, geo), geo)


def card_from_onnx(path: str | Path) -> ModelCard | None:
    """The card embedded in an ONNX file we exported (None if it has none)."""
    import onnx

    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as exc:
        raise UserError(f"{path}: not a readable ONNX file ({str(exc).splitlines()[0][:200]})") from None
    meta = {p.key: p.value for p in model.metadata_props}
    if CARD_METADATA_KEY not in meta:
        return None
    try:
        data = json.loads(meta[CARD_METADATA_KEY])
    except json.JSONDecodeError:
        raise UserError(f"{path}: its embedded card ({CARD_METADATA_KEY}) is not valid JSON") from None
    return card_from_dict(data, f"{path} [{CARD_METADATA_KEY}]")


def check_contract(path: str | Path, card: ModelCard, backend=None) -> None:
    """Check an ONNX file against its card: input/output ranks, dtypes and sizes, and a dry run."""
    from perception.runtime_backends import OrtBackend

    sess = (
        backend.session if isinstance(backend, OrtBackend) else OrtBackend(path, threads=1, providers=["cpu"]).session
    )
    inputs, outputs = sess.get_inputs(), sess.get_outputs()
    w, h = card.input.size
    channels = card.input_channels
    if len(inputs) != 1:
        raise UserError(f"{path}: expected one input tensor (N, {channels}, H, W), the model has {len(inputs)}")
    inp = inputs[0]
    if inp.type != "tensor(float)":
        raise UserError(f"{path}: input {inp.name!r} must be float32, it is {inp.type}")
    if len(inp.shape) != 4:
        raise UserError(f"{path}: input {inp.name!r} must have rank 4 (N, {channels}, H, W), it has shape {inp.shape}")
    for axis, want in ((1, channels), (2, h), (3, w)):
        got = inp.shape[axis]
        if isinstance(got, int) and got != want:
            raise UserError(
                f"{path}: input {inp.name!r} has shape {inp.shape}, but the card says (N, {channels}, {h}, {w}); "
                "fix input.size in the card"
            )
    out = outputs[0]
    if out.type != "tensor(float)":
        raise UserError(f"{path}: output {out.name!r} must be float32, it is {out.type}")
    rank_ok = len(out.shape) == 2 if card.task == "pose" else len(out.shape) in (3, 4)
    if not rank_ok:
        raise UserError(f"{path}: output {out.name!r} has shape {out.shape}; expected (N, 1, H, W) or (N, H, W)")
    x = np.zeros((1, channels, h, w), dtype=np.float32)
    try:
        y = sess.run(None, {inp.name: x})[0]
    except Exception as exc:
        raise UserError(f"{path}: a dry run at {w}x{h} failed ({str(exc).splitlines()[0][:200]})") from None
    if card.task == "depth":
        y = y.reshape(y.shape[0], -1, *y.shape[-2:]) if y.ndim == 4 else y[:, None]
        if y.shape[1] != 1:
            raise UserError(f"{path}: output has {y.shape[1]} channels; a depth model outputs one")
        if not np.isfinite(y).all():
            raise UserError(f"{path}: a dry run on a blank image gave non-finite outputs")


class DepthEstimator:
    """A depth network on one backend.  ``infer(rgb) -> DepthResult``; ``infer_batch([rgb, ...])``."""

    def __init__(
        self,
        onnx_path: str | Path,
        card: ModelCard,
        backend: str = "auto",
        threads: int | None = None,
        precision: str = "auto",
        providers=None,
        color: str = "rgb",
    ):
        if card.task != "depth":
            raise UserError(f"model {card.name} is a {card.task} network, not a depth network")
        self.card = card
        self.path = Path(onnx_path)
        self.backend = open_backend(self.path, backend, threads, precision, providers)
        check_contract(self.path, card, self.backend)
        self.pre = Preprocessor(card, color)
        self.post = Postprocessor(card)

    @property
    def backend_label(self) -> str:
        return self.backend.label

    def __repr__(self) -> str:
        w, h = self.card.input.size
        return f"DepthEstimator({self.card.name} {w}x{h}, {self.backend.label}, weights {self.card.weights.status})"

    def infer(self, image: np.ndarray) -> DepthResult:
        t0 = time.perf_counter()
        x, geo = self.pre(image)
        t1 = time.perf_counter()
        out = self.backend.run(x[None])
        t2 = time.perf_counter()
        raw = out.reshape(out.shape[0], *out.shape[-2:])[0]
        native = self.post.native(raw, geo)
        t3 = time.perf_counter()
        lat = {"pre": (t1 - t0) * 1e3, "infer": (t2 - t1) * 1e3, "post": (t3 - t2) * 1e3, "total": (t3 - t0) * 1e3}
        return DepthResult(native, lat, self.card.output.relative, self.card.name, raw, geo)

    def infer_batch(self, images: list[np.ndarray], batch_size: int = 8) -> list[DepthResult]:
        """Depth for many frames (replay): batches of ``batch_size`` through one inference call each."""
        results: list[DepthResult] = []
        for start in range(0, len(images), batch_size):
            chunk = images[start : start + batch_size]
            t0 = time.perf_counter()
            pre = [self.pre(img) for img in chunk]
            t1 = time.perf_counter()
            out = self.backend.run(np.stack([x for x, _ in pre]))
            t2 = time.perf_counter()
            raws = out.reshape(out.shape[0], *out.shape[-2:])
            n = len(chunk)
            for (_, geo), raw in zip(pre, raws):
                p0 = time.perf_counter()
                native = self.post.native(raw, geo)
                p1 = time.perf_counter()
                lat = {"pre": (t1 - t0) * 1e3 / n, "infer": (t2 - t1) * 1e3 / n, "post": (p1 - p0) * 1e3}
                lat["total"] = lat["pre"] + lat["infer"] + lat["post"]
                results.append(DepthResult(native, lat, self.card.output.relative, self.card.name, raw, geo))
        return results


def _card_for_file(path: Path, card: ModelCard | str | Path | None) -> ModelCard:
    if isinstance(card, ModelCard):
        return card
    if card is not None:
        return load_card(card)
    embedded = card_from_onnx(path)
    if embedded is not None:
        return embedded
    sibling = path.with_suffix(".yaml")
    if sibling.exists():
        return load_card(sibling)
    raise UserError(f"{path}: has no embedded card and no {sibling.name} next to it; pass its card (a YAML file)")


def load_estimator(
    model: str | Path,
    input_size: tuple[int, int] | None = None,
    backend: str = "auto",
    threads: int | None = None,
    precision: str = "auto",
    providers=None,
    color: str = "rgb",
    card: ModelCard | str | Path | None = None,
) -> DepthEstimator:
    """A :class:`DepthEstimator` for a registered model name or an ``.onnx`` path (see the module docstring)."""
    from perception import registry

    text = str(model)
    path = Path(text)
    if text.endswith(".onnx") or path.is_file():
        if not path.exists():
            raise UserError(f"{path}: no such file")
        the_card = _card_for_file(path, card)
        if input_size is not None and tuple(input_size) != the_card.input.size:
            raise UserError(
                f"{path}: this file runs at {the_card.input.size[0]}x{the_card.input.size[1]} only; "
                f"export it again at {input_size[0]}x{input_size[1]}"
            )
        return DepthEstimator(path, the_card, backend, threads, precision, providers, color)
    the_card = registry.get_card(text)
    if the_card.task != "depth":  # before any export: a pose network never becomes a DepthEstimator
        raise UserError(f"model {the_card.name} is a {the_card.task} network, not a depth network")
    if input_size is not None:
        if registry.is_user_model(the_card) and tuple(input_size) != the_card.input.size:
            raise UserError(f"model {text}: an imported model runs at its card's size {the_card.input.size} only")
        the_card = the_card.at_size(*input_size)
    return DepthEstimator(registry.resolve_onnx(the_card), the_card, backend, threads, precision, providers, color)


__all__ = [
    "DepthEstimator", "DepthResult", "Geometry", "Preprocessor", "Postprocessor", "check_contract", "load_estimator",
    "to_camera",
]  # fmt: skip
