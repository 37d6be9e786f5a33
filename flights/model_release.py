"""Turn a finished training run into a shipped built-in: weights, ONNX, held-out numbers and the card.

``python -m flights.model_release NAME --run runs/NAME --heldout data/sim/heldout``

* ``perception/weights/NAME.pt`` — the run's encoder + decoder weights, stored
  as float16 (half the size; loaded back into float32 networks);
* ``perception/weights/NAME-WxH.onnx`` — exported from that file at the run's
  size (fp32, parity-checked against PyTorch);
* ``perception/weights/NAME.heldout.json`` — :func:`flights.evaluate.evaluate`
  of the shipped ONNX on every held-out record, pooled and per record;
* ``perception/cards/NAME.yaml`` — rewritten with the input size, GFLOPs at
  that size, the output depth range the run trained with, ``weights``,
  ``training`` (data, recipe, resolution, steps, wall time, hardware) and
  ``heldout_metrics``.

Run it again after more training and everything is replaced consistently.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
from pathlib import Path

import yaml

from flights.common.errors import UserError

PERCEPTION = Path(__file__).resolve().parents[1] / "perception"
HELDOUT_EVERY = 5  # every 5th held-out frame: ~950 frames, enough for numbers stable to 1e-3
HELDOUT_MIN_HEIGHT_M = 10.0  # frames in flight only (take-off and landing frames see the grass at 0.7 m)


PRECISION_WORDS = {"fp32": "fp32", "bf16": "bf16 autocast", "fp16": "fp16 AMP"}


def by_session(info: dict, steps: int, value) -> list[tuple[int, int, object]]:
    """(first step, last step, ``value(session)``) of each training session in ``info`` (run.json), adjacent equal
    values merged; the first session is ``info`` itself, the resumed ones ``info["sessions"]``."""
    starts = [(0, value(info))] + [(int(s["resumed_at_step"]), value(s)) for s in info.get("sessions", [])]
    out: list[tuple[int, int, object]] = []
    for k, (start, v) in enumerate(starts):
        end = starts[k + 1][0] if k + 1 < len(starts) else steps
        if end <= start:
            continue  # a session stopped before its first step
        if out and out[-1][2] == v:
            out[-1] = (out[-1][0], end, v)
        else:
            out.append((start, end, v))
    return out


def _per_range(parts: list[tuple[int, int, str]]) -> str:
    """``by_session`` parts in words: the one value, or each value with the steps it held for."""
    if len(parts) == 1:
        return parts[0][2]
    return ", ".join(f"{v} (steps {a + 1}-{b})" for a, b, v in parts)


def baseline_text(info: dict, steps: int) -> str:
    """The recipe's triplet spacing (``--min-baseline``), per range of steps where a resumed session changed it."""

    def spacing(session: dict) -> str:
        v = session.get("args", {}).get("min_baseline")
        return "?" if v is None else f"{v:g} m apart"

    return "triplets at least " + _per_range(by_session(info, steps, spacing))


def _precision_words(hw: dict | None) -> str:
    return PRECISION_WORDS.get(hw["precision"], hw["precision"]) if hw else "not recorded"


def _hardware_words(hw: dict | None) -> str:
    if hw is None:
        return "not recorded"
    where = f"{hw['cores']} cores of {hw['cpu']}, " + (f"GPU {hw['gpu']}" if hw.get("gpu") else "no GPU")
    return f"{where}, {_precision_words(hw)}"


def hardware_text(info: dict, steps: int) -> str:
    """The card's ``training.hardware``: where each range of steps ran, and in which precision."""
    parts = by_session(info, steps, lambda s: _hardware_words(s.get("hardware")))
    if len(parts) == 1:
        return parts[0][2]
    return "; ".join(f"steps {a + 1}-{b}: {words}" for a, b, words in parts)


def precision_text(info: dict, steps: int) -> str:
    """The recipe's precision: the one every session used, or what each range of steps used."""
    return _per_range(by_session(info, steps, lambda s: _precision_words(s.get("hardware"))))


def _wall_time(run: Path) -> float:
    rows = list(csv.DictReader(open(run / "train.csv")))
    # elapsed_s restarts at 0 with each resumed session: add the sessions up
    total, last = 0.0, 0.0
    for r in rows:
        e = float(r["elapsed_s"])
        if e < last:
            total += last
        last = e
    return round(total + last, 1)


def release(name: str, run: Path, heldout: list[Path], every: int = HELDOUT_EVERY) -> dict:
    import torch

    from flights.evaluate import evaluate
    from flights.heldout import render_record
    from perception.card import load_card
    from perception.export import export_model
    from perception.nets import build, count_gflops
    from perception.registry import CARDS_DIR
    from perception.runtime import load_estimator

    info = json.loads((run / "run.json").read_text())
    state = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)
    if info["model"] != name:
        raise UserError(f"{run}: is a run of {info['model']}, not {name}")
    w, h = info["size"]
    cfg = state["config"]
    steps = int(state["step"])
    weights_dir = PERCEPTION / "weights"
    weights_dir.mkdir(exist_ok=True)
    pt = weights_dir / f"{name}.pt"
    half = {part: {k: v.half() if v.is_floating_point() else v for k, v in sd.items()}
            for part, sd in torch.load(run / "weights.pt", map_location="cpu").items()}  # fmt: skip
    torch.save(half, pt)

    card_path = CARDS_DIR / f"{name}.yaml"
    doc = yaml.safe_load(card_path.read_text())
    doc["input"]["size"] = [w, h]
    doc["output"]["min_depth"], doc["output"]["max_depth"] = float(cfg["min_depth"]), float(cfg["max_depth"])
    doc["gflops"] = round(count_gflops(build(doc["architecture"], h, w), h, w), 3)
    onnx_name = f"{name}-{w}x{h}.onnx"
    doc["weights"] = {"status": "trained", "seed": cfg["seed"], "checkpoint": f"weights/{pt.name}",
                      "onnx": f"weights/{onnx_name}"}  # fmt: skip
    card_path.write_text(_card_text(name, doc))
    card = load_card(card_path)
    export_model(card, weights_dir / onnx_name, checkpoint=pt)

    est = load_estimator(str(weights_dir / onnx_name), card=card, backend="onnxruntime", threads=2)
    kw = {"every": every, "progress": False, "min_height": HELDOUT_MIN_HEIGHT_M}
    per_record = {p.parent.name: evaluate(est, str(p), **kw) for p in heldout}
    # the card's numbers: the same frames rendered at their shipped poses (flights.heldout), which reproduce
    with tempfile.TemporaryDirectory() as tmp:
        pooled = evaluate(est, str(render_record(Path(tmp) / "heldout.mcap")), progress=False)
    report = {
        "every": every,
        "pooled": pooled,
        "per_record": per_record,
        "per_record_pooled": _pool(per_record.values()),
    }
    (weights_dir / f"{name}.heldout.json").write_text(json.dumps(report, indent=1, default=str))

    m = pooled["metrics"]
    doc["heldout_metrics"] = {k: round(float(m[k]), 4) for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")}  # fmt: skip
    doc["heldout_metrics"]["frames"] = int(pooled["frames"])
    recipe = (
        f"self-supervised (RTS-Mono's loss: photometric min-reprojection with auto-masking, edge-aware smoothness, "
        f"cross-scale consistency on {cfg.get('consistency_batch') or cfg['batch']} of each batch), poses "
        f"{cfg['poses']}, {baseline_text(info, steps)}, Adam lr {cfg['lr']} cosine, batch {cfg['batch']}, "
        f"precision {precision_text(info, steps)}, "
        f"depth range {cfg['min_depth']:g}-{cfg['max_depth']:g} m, seed {cfg['seed']}"
    )
    sources = sorted({Path(s).parent.name for s in info["train_sources"]})
    doc["training"] = {
        "data": f"uavdepth sim flights (python -m flights.training_data): {', '.join(sources)}; "
        f"held out: world 7 ({', '.join(p.parent.name for p in heldout)}, every {every}th frame "
        f"at least {HELDOUT_MIN_HEIGHT_M:g} m above home)",
        "recipe": recipe,
        "resolution": [w, h],
        "steps": steps,
        "wall_time_s": _wall_time(run),
        "hardware": hardware_text(info, steps),
    }
    doc["licence"] = "MIT (this implementation and these weights, trained by the uavdepth authors)"
    doc["training_data"] = "simulated city flights of uavdepth's own sim; see training.data"
    card_path.write_text(_card_text(name, doc))
    return report


def _pool(results) -> dict:
    """Per-record results -> the pooled one: every metric is a mean over frames, so weight by frame count."""
    results = list(results)
    n = sum(r["frames"] for r in results)
    out = {**results[0], "data": [d for r in results for d in r["data"]], "frames": n,
           "frames_without_truth": sum(r["frames_without_truth"] for r in results)}  # fmt: skip
    for key in ("metrics", "constant_baseline"):
        out[key] = {k: sum(r[key][k] * r["frames"] for r in results) / n for k in results[0][key]}
    out["scale_ratio"] = None  # a per-record statistic; see per_record
    return out


def _card_text(name: str, doc: dict) -> str:
    head = (
        f"# Built-in model card: {name}. params/gflops are measured from perception.nets at input.size\n"
        "# (gflops = multiply-accumulates x 1e-9, the papers' convention); tests keep them in sync.\n"
        "# Written by `python -m flights.model_release` from a finished `uavdepth train` run.\n"
    )
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m flights.model_release", description=__doc__.split("\n")[0])
    ap.add_argument("name")
    ap.add_argument("--run", required=True, help="the uavdepth train --out folder")
    ap.add_argument("--heldout", required=True, help="folder of held-out records (flights.training_data's heldout/)")
    ap.add_argument("--every", type=int, default=HELDOUT_EVERY)
    args = ap.parse_args(argv)
    heldout = sorted(Path(args.heldout).rglob("record.mcap"))
    if not heldout:
        raise SystemExit(f"{args.heldout}: no record.mcap files")
    report = release(args.name, Path(args.run), heldout, args.every)
    m = report["pooled"]["metrics"]
    c = report["pooled"]["constant_baseline"]
    print(f"{args.name}: held-out Abs Rel {m['abs_rel']:.4f} d1 {m['a1']:.4f} (constant {c['abs_rel']:.4f}), "
          f"{report['pooled']['frames']} frames")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
