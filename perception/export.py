"""ONNX export of the PyTorch definitions (needs torch), with parity check, fp16 and int8 variants.

``export_model`` builds a network from its card (seeded random initialisation,
or ``checkpoint``), wraps it for deployment and writes ONNX:

* input ``image`` float32 (N, 3, H, W) already normalised by the runtime with
  the card's mean/std (so the graph does not repeat it); output ``disparity``
  (N, 1, H, W) — scale 0 only.  PoseNet: input (N, 6, H, W), output ``pose``
  (N, 6).  The batch axis is dynamic, H and W are fixed;
* opset 17 (LayerNormalization) by default, via the TorchScript exporter
  (fast, no custom ops); the Fourier positional encoding is computed for the
  fixed size before tracing, so it is one constant (no CumSum/Sin/Cos left);
* metadata: the whole card as JSON plus name, version, input size,
  normalisation, output kind, min/max depth, weights status, training data,
  licence (:func:`perception.card.onnx_metadata`), and ``precision``;
* fp32 parity: ONNX Runtime against PyTorch on a fixed random input; more
  than ``1e-4`` max abs difference is an error;
* ``fp16``: weights and activations in float16, float32 input/output kept
  (ONNX Runtime's own converter); ``int8``: static post-training QDQ quantisation,
  activations calibrated on images from ``calibrate`` (a folder of images, a
  video file or an MCAP flight record), by ``quantizer``: ``nncf`` (OpenVINO's own
  tool, the default where the ``int8`` extra installed it: it places the QDQ pairs
  where OpenVINO's CPU plugin fuses them, with SmoothQuant and bias correction for
  the transformer blocks) or ``onnxruntime`` (``quantize_static``, per-channel
  weights, Conv/MatMul/Gemm only).  Either file is plain QDQ ONNX that both
  runtimes load; the metadata says which tool made it.  Their max abs difference
  to PyTorch is reported, not bounded.

Run as ``python -m perception.export NAME --size WxH --out FILE`` — the
torch-free runtime does exactly that, in a subprocess, to make the ONNX of an
untrained built-in (so the flying process never imports torch).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from flights.common.errors import UserError
from perception.card import ModelCard, onnx_metadata
from perception.checkpoints import load_checkpoint, load_encoder_init  # noqa: F401  (re-exported)

PARITY_TOL = 1e-4


def own_checkpoint(card: ModelCard, checkpoint: str | Path | None) -> str | Path | None:
    """``checkpoint``, or for a trained built-in its shipped one: never a random initialisation labelled trained."""
    if checkpoint is not None or card.weights.status != "trained":
        return checkpoint
    from perception.registry import shipped_checkpoint

    shipped = shipped_checkpoint(card)
    if shipped is None or not shipped.exists():
        raise UserError(f"model {card.name}: trained, but its checkpoint {shipped} is missing; pass one")
    return shipped


def deploy_module(card: ModelCard, checkpoint: str | Path | None = None):
    """The network of ``card`` wrapped for export: normalised input -> scale-0 disparity (or pose)."""
    import torch

    from perception.nets import build

    if not card.architecture:
        raise UserError(f"model {card.name} is a user ONNX model; it has no PyTorch definition to export")
    w, h = card.input.size
    net = build(card.architecture, h, w, seed=card.weights.seed)
    checkpoint = own_checkpoint(card, checkpoint)
    if checkpoint:
        load_checkpoint(net, checkpoint)
    encoder = getattr(net, "encoder", None)
    if encoder is not None and hasattr(encoder, "normalise"):
        encoder.normalise = False  # the runtime normalises with the card's mean/std
    if hasattr(net, "fix_input_size"):
        net.fix_input_size(h, w)

    class Deploy(torch.nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.net = inner

        def forward(self, x):
            y = self.net(x)
            return y[("disp", 0)] if isinstance(y, dict) else y

    return Deploy(net).eval()


def sample_input(card: ModelCard, batch: int = 1, seed: int = 1) -> np.ndarray:
    """A fixed normalised-looking input for parity checks."""
    w, h = card.input.size
    rng = np.random.default_rng(seed)
    return ((rng.random((batch, card.input_channels, h, w), dtype=np.float32) - 0.45) / 0.225).astype(np.float32)


def _write_metadata(path: Path, card: ModelCard, precision: str, quantizer: str = "") -> None:
    import onnx

    model = onnx.load(str(path))
    del model.metadata_props[:]
    extra = {"precision": precision, **({"quantizer": quantizer} if quantizer else {})}
    for key, value in {**onnx_metadata(card), **extra}.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.producer_name = "uavdepth"
    onnx.save(model, str(path))


def _ort_run(path: Path, x: np.ndarray) -> np.ndarray:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = min(2, os.cpu_count() or 1)
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    return sess.run(None, {sess.get_inputs()[0].name: x})[0]


# Peak memory of an export (torch trace + ONNX Runtime check), measured for rtsmono-xs: 0.62 GB at 640x192,
# 1.51 GB at 1280x384, i.e. ~0.32 GB + 2.4 KB per input pixel.  Rounded up for the larger networks.
EXPORT_BASE_BYTES = 512 * 2**20
EXPORT_BYTES_PER_PIXEL = 4 * 2**10


def export_memory_bytes(card: ModelCard) -> int:
    w, h = card.input.size
    return EXPORT_BASE_BYTES + EXPORT_BYTES_PER_PIXEL * w * h


def available_memory_bytes() -> int | None:
    """MemAvailable from /proc/meminfo (Linux), None where it cannot be read."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_export_memory(card: ModelCard) -> None:
    """Refuse an export that would not fit in memory (better one message than the OOM killer)."""
    from perception.registry import check_size

    check_size(*card.input.size, "--size")
    need, have = export_memory_bytes(card), available_memory_bytes()
    if have is not None and need > have:
        w, h = card.input.size
        raise UserError(f"exporting {card.name} at {w}x{h} needs about {need / 2**30:.1f} GB of memory and "
                        f"{have / 2**30:.1f} GB is available; export a smaller --size")  # fmt: skip


def export_model(
    card: ModelCard,
    out: str | Path,
    checkpoint: str | Path | None = None,
    opset: int = 17,
    fp16: bool = False,
    int8: bool = False,
    calibrate: str | Path | None = None,
    verify: bool = True,
    quantizer: str = "auto",
) -> dict:
    """Write ``card``'s network as ONNX to ``out``; returns {path, precision, max_abs_diff, opset}."""
    import torch

    if opset < 17:
        raise UserError(f"--opset {opset}: LayerNormalization needs opset 17 or newer")
    if fp16 and int8:
        raise UserError("choose one of --fp16 and --int8")
    if int8 and not calibrate:
        raise UserError("--int8 needs --calibrate RECORD (a folder of images, a video or an .mcap flight record)")
    quantizer = int8_quantizer(quantizer) if int8 else ""
    check_export_memory(card)
    checkpoint = own_checkpoint(card, checkpoint)
    if checkpoint:
        card = card.with_weights("trained", str(checkpoint))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    module = deploy_module(card, checkpoint)
    x = sample_input(card)
    with torch.no_grad():
        reference = module(torch.from_numpy(x)).numpy()
    in_name, out_name = "image", ("pose" if card.task == "pose" else "disparity")
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        fp32_path = Path(tmp) / "fp32.onnx"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(
                module,
                (torch.from_numpy(x),),
                str(fp32_path),
                opset_version=opset,
                input_names=[in_name],
                output_names=[out_name],
                dynamic_axes={in_name: {0: "batch"}, out_name: {0: "batch"}},
                do_constant_folding=True,
                dynamo=False,
            )
        precision = "fp32"
        final = fp32_path
        if fp16:
            final, precision = _to_fp16(fp32_path, Path(tmp) / "fp16.onnx"), "fp16"
        elif int8:
            convert = _to_int8_nncf if quantizer == "nncf" else _to_int8_ort
            final, precision = convert(fp32_path, Path(tmp) / "int8.onnx", card, calibrate), "int8"
        _write_metadata(final, card, precision, quantizer)
        diff = float("nan")
        if verify:
            diff = float(np.max(np.abs(_ort_run(final, x) - reference)))
            if precision == "fp32" and not diff <= PARITY_TOL:
                raise UserError(
                    f"export of {card.name}: ONNX Runtime differs from PyTorch by {diff:.3g} (> {PARITY_TOL}); "
                    "this is a bug in the exporter, please report it"
                )
        os.replace(final, out)
    return {"path": str(out), "precision": precision, "max_abs_diff": diff, "opset": opset, "quantizer": quantizer}


def _to_fp16(src: Path, dst: Path) -> Path:
    import onnx
    from onnxruntime.transformers.float16 import convert_float_to_float16

    model = convert_float_to_float16(onnx.load(str(src)), keep_io_types=True)
    onnx.save(model, str(dst))
    return dst


QUANTIZERS = ("nncf", "onnxruntime")


def nncf_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("nncf") is not None


def int8_quantizer(choice: str = "auto") -> str:
    """The int8 tool to use: ``auto`` is NNCF where it is installed (``pip install 'uavdepth[int8]'``), else ONNX Runtime's."""
    if choice == "auto":
        return "nncf" if nncf_installed() else "onnxruntime"
    if choice not in QUANTIZERS:
        raise UserError(f"--quantizer {choice!r}: one of auto, {', '.join(QUANTIZERS)}")
    if choice == "nncf" and not nncf_installed():
        raise UserError("--quantizer nncf: NNCF is not installed (pip install 'uavdepth[int8]')")
    return choice


def _calibration_inputs(card: ModelCard, calibrate) -> list[np.ndarray]:
    """The network inputs (N=1, normalised as the runtime does) of up to 32 calibration images."""
    from perception.calibration import calibration_images
    from perception.runtime import Preprocessor

    pre = Preprocessor(card)
    out = []
    for img in calibration_images(calibrate, limit=32):
        x = pre(img)[0][None]
        if card.task == "pose":  # a frame pair: the image and a slightly shifted copy (a small camera motion)
            x = np.concatenate([x, np.roll(x, 4, axis=3)], axis=1)
        out.append(x)
    return out


def _to_int8_nncf(src: Path, dst: Path, card: ModelCard, calibrate) -> Path:
    import logging

    import nncf
    import onnx

    inputs = _calibration_inputs(card, calibrate)
    logging.getLogger("nncf").setLevel(logging.ERROR)  # its INFO lines and progress bars are not ours to print
    # The transformer preset keeps the attention's softmax and the layer norms in float (SmoothQuant moves the
    # activations' outliers into the weights first); PERFORMANCE = symmetric activations, what the CPU plugin runs best.
    model = nncf.quantize(
        onnx.load(str(src)),
        nncf.Dataset(inputs, lambda x: {"image": x}),
        subset_size=len(inputs),
        preset=nncf.QuantizationPreset.PERFORMANCE,
        model_type=nncf.ModelType.TRANSFORMER if _has_attention(card) else None,
    )
    onnx.save(model, str(dst))
    return dst


def _has_attention(card: ModelCard) -> bool:
    """Lite-Mono's and RTS-Mono's encoders have attention blocks; the ResNet-18 baseline and PoseNet do not."""
    return (card.architecture or "").startswith(("litemono", "rtsmono"))


def _to_int8_ort(src: Path, dst: Path, card: ModelCard, calibrate) -> Path:
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

    inputs = _calibration_inputs(card, calibrate)

    class Reader(CalibrationDataReader):
        def __init__(self):
            self._it = iter(inputs)

        def get_next(self):
            x = next(self._it, None)
            return None if x is None else {"image": x}

    import logging

    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)  # the quantiser logs advice at WARNING on the root logger
    try:
        # Only the matmul/conv ops: quantising the layer norms and the residual adds gains little,
        # costs accuracy, and OpenVINO's CPU plugin rejects QDQ around a constant Add.
        quantize_static(
            str(src),
            str(dst),
            Reader(),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            op_types_to_quantize=["Conv", "MatMul", "Gemm"],
        )
    finally:
        root.setLevel(level)
    return dst


def main(argv: list[str] | None = None) -> int:
    """``python -m perception.export NAME --size WxH --out FILE`` (used by the runtime's cache)."""
    from perception.registry import get_card, parse_size

    ap = argparse.ArgumentParser(prog="python -m perception.export")
    ap.add_argument("name")
    ap.add_argument("--size", default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--checkpoint", default=None)
    args = ap.parse_args(argv)
    try:
        card = get_card(args.name)
        if args.size:
            card = card.at_size(*parse_size(args.size))
        report = export_model(card, args.out, checkpoint=args.checkpoint)
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(report["path"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
