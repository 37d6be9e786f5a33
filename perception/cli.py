"""``uavdepth models``: list, show, export, import and benchmark depth networks.

No torch at import: ``export`` and ``bench`` import it inside their handlers.
"""

from __future__ import annotations

import argparse
import json
import sys

from flights.common.errors import UserError


def register(subparsers) -> None:
    """Add ``uavdepth models ...`` to the ``uavdepth`` parser."""
    models = subparsers.add_parser("models", help="depth networks: list, export to ONNX, import, benchmark")
    sub = models.add_subparsers(dest="models_command", metavar="ACTION")
    models.set_defaults(func=lambda args: (models.print_help(), 0)[1])

    p = sub.add_parser("list", help="the known models: params, GFLOPs, input size, weights status, ONNX present")
    p.add_argument("--json", action="store_true", help="print the cards as JSON instead of a table")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("info", help="print a model's card")
    p.add_argument("name")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("export", help="write a model as ONNX (opset >= 17, metadata embedded, parity-checked)")
    p.add_argument("name", help="a built-in model name (see `uavdepth models list`)")
    p.add_argument("--checkpoint", help="PyTorch weights: a file, or a folder with Lite-Mono's encoder.pth + depth.pth")
    p.add_argument("--size", default=None, help="input WIDTHxHEIGHT (default: the card's)")
    p.add_argument("--out", default=None, help="output .onnx (default: NAME-WxH[-fp16|-int8].onnx here)")
    p.add_argument("--opset", type=int, default=17)
    p.add_argument("--fp16", action="store_true", help="float16 weights and activations (float32 input/output)")
    p.add_argument("--int8", action="store_true", help="static int8 QDQ quantisation; needs --calibrate")
    p.add_argument("--calibrate", metavar="RECORD", help="images for int8 calibration: a folder, a video or an .mcap")
    p.add_argument("--quantizer", default="auto", choices=("auto", "nncf", "onnxruntime"),
                   help="int8 tool: NNCF (OpenVINO's; auto where installed) or ONNX Runtime's quantize_static")  # fmt: skip
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("import", help="add your own ONNX depth model after checking it against its card")
    p.add_argument("file", help="the .onnx file")
    p.add_argument("--card", help="its card (YAML); default: the card embedded by `uavdepth models export`")
    p.add_argument("--name", help="register it under this name instead of the card's")
    p.add_argument("--force", action="store_true", help="replace an imported model of the same name")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("bench", help="deployment benchmark: FPS and latency per model and backend, PyTorch eager too")
    p.add_argument("--models", nargs="+", default=None, help="model names (default: all depth models)")
    p.add_argument("--size", default="640x192")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seconds", type=float, default=3.0, help="timing per backend and model")
    p.add_argument(
        "--backend",
        choices=("all", "onnxruntime", "openvino", "cuda", "tensorrt"),
        default="all",
        help="which backends to time (ONNX Runtime fp32 is always the reference); cuda / tensorrt (fp32 and fp16 "
        "engines, cached in $UAVDEPTH_TRT_CACHE) need onnxruntime-gpu; a backend that cannot open is reported",
    )
    p.add_argument("--provider", default=None, help="ONNX Runtime execution providers, e.g. cuda or tensorrt,cuda")
    p.add_argument("--int8", action="store_true", help="also time int8 QDQ files (calibrated on synthetic scenes)")
    p.add_argument("--no-torch", action="store_true", help="skip PyTorch eager")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line after the table")
    p.set_defaults(func=cmd_bench)


def _console():
    from rich.console import Console

    # A pipe or a test gets 80 columns by default, too narrow for these tables.
    return Console() if sys.stdout.isatty() else Console(width=160)


def _size(text: str | None):
    from perception.registry import parse_size

    return parse_size(text) if text else None


def _onnx_state(card) -> str:
    """Where a model's ONNX at its card's size comes from, for the list."""
    from perception.registry import onnx_input_size, onnx_present, shipped_onnx

    shipped = shipped_onnx(card)
    if shipped is not None:
        if not shipped.exists():
            return "shipped file missing"
        if onnx_input_size(shipped) == card.input.size:
            return "shipped"
    if onnx_present(card):
        return "present"
    return "on first use" if card.architecture else "missing"


def _heldout(card) -> str:
    m = card.heldout_metrics
    return f"AbsRel {m.abs_rel:.3f} δ1 {m.a1:.3f} ({m.frames} fr)" if m else "–"


def cmd_list(args) -> int:
    from rich.table import Table

    from perception.registry import list_models

    cards = list_models()
    if args.json:
        print(json.dumps([c.to_dict() for c in cards], indent=1))
        return 0
    t = Table(title="uavdepth models")
    cols = ("name", "task", "params M", "GFLOPs", "input", "output", "weights", "held-out", "ONNX", "licence")
    for col in cols:
        t.add_column(col, justify="right" if col in ("params M", "GFLOPs") else "left")
    for c in cards:
        w, h = c.input.size
        t.add_row(
            c.name,
            c.task,
            f"{c.params_m:.2f}",
            f"{c.gflops:.2f}",
            f"{w}x{h}",
            c.output.kind + (" (relative)" if c.output.relative and c.task == "depth" else ""),
            c.weights.status,
            _heldout(c),
            _onnx_state(c),
            c.licence.split(" ")[0],
        )
    _console().print(t)
    return 0


def cmd_info(args) -> int:
    import yaml

    from perception.registry import get_card, shipped_checkpoint, shipped_onnx

    card = get_card(args.name)
    print(yaml.safe_dump(card.to_dict(), sort_keys=False, default_flow_style=None), end="")
    # Where the shipped files of a trained built-in are on this machine (comments: the output stays a valid card).
    for key, path in (("weights.onnx", shipped_onnx(card)), ("weights.checkpoint", shipped_checkpoint(card))):
        if path is not None:
            print(f"# {key}: {path}{'' if path.exists() else ' (MISSING: reinstall uavdepth)'}")
    return 0


def cmd_export(args) -> int:
    from perception.registry import get_card, shipped_checkpoint, torch_available

    card = get_card(args.name)
    if not card.architecture:
        raise UserError(f"model {args.name} is an imported ONNX model; only built-ins can be exported")
    if not torch_available():
        raise UserError("export needs PyTorch: pip install 'uavdepth[train]'")
    size = _size(args.size)
    if size:
        card = card.at_size(*size)
    w, h = card.input.size
    suffix = "-fp16" if args.fp16 else "-int8" if args.int8 else ""
    out = args.out or f"{card.name}-{w}x{h}{suffix}.onnx"
    # A trained built-in exports its shipped checkpoint unless told otherwise, never a random initialisation.
    checkpoint = args.checkpoint or shipped_checkpoint(card)
    if card.weights.status == "trained" and checkpoint is None:
        raise UserError(f"model {card.name} ships only its ONNX file; pass --checkpoint to export other weights")
    from perception.export import export_model

    report = export_model(
        card,
        out,
        checkpoint=checkpoint,
        opset=args.opset,
        fp16=args.fp16,
        int8=args.int8,
        calibrate=args.calibrate,
        quantizer=args.quantizer,
    )
    status = "trained" if checkpoint else card.weights.status
    print(
        f"wrote {report['path']}: {card.name} {w}x{h} {report['precision']}"
        f"{' (' + report['quantizer'] + ')' if report['quantizer'] else ''} opset {report['opset']}, weights {status}; "
        f"max |ONNX - PyTorch| = {report['max_abs_diff']:.2e}"
    )
    return 0


def cmd_import(args) -> int:
    from perception.registry import import_model, user_models_dir

    card = import_model(args.file, args.card, args.name, force=args.force)
    w, h = card.input.size
    print(f"imported {card.name} ({card.output.kind}, {w}x{h}) into {user_models_dir() / card.name}")
    return 0


def cmd_bench(args) -> int:
    from rich.console import Console

    from perception import bench
    from perception.registry import get_card, list_models

    names = args.models or [c.name for c in list_models() if c.task == "depth" and c.architecture]
    for n in names:
        get_card(n)  # unknown names fail before any timing
    backends = ("onnxruntime", "openvino") if args.backend == "all" else (args.backend,)
    if args.backend in ("cuda", "tensorrt"):  # asked for by name: say at once when this machine cannot
        from perception.runtime_backends import gpu_providers_for

        gpu_providers_for(args.backend)
    console = Console(stderr=True)
    with console.status("benchmarking") as status:
        result = bench.run(
            names,
            _size(args.size),
            args.threads,
            args.seconds,
            backends,
            args.provider,
            not args.no_torch,
            args.int8,
            log=lambda msg: status.update(msg),
        )
    _console().print(bench.table(result))
    for name, m in result["models"].items():
        for label, why in m.get("errors", {}).items():
            console.print(f"[yellow]{name} {label}: not timed — {why}[/yellow]")
    if args.json:
        sys.stdout.write(json.dumps(result) + "\n")
    return 0


def main(argv=None) -> int:  # pragma: no cover - `uavdepth models` is the entry point
    ap = argparse.ArgumentParser(prog="uavdepth")
    register(ap.add_subparsers(dest="command"))
    args = ap.parse_args(argv)
    return args.func(args)
