"""``uavdepth train``: fit a built-in depth network on flight records, image folders or KITTI raw.

The data are decoded once into a frame cache (:mod:`flights.datasets`), the
run is :func:`perception.train.fit`, and ``--out DIR`` receives its
checkpoints, CSV and TensorBoard logs (``DIR/weights.pt`` is what
``uavdepth models export NAME --checkpoint DIR/weights.pt`` and ``uavdepth eval``
take).  ``--resume DIR`` continues a run where it stopped (a killed run
included), with the data and settings it started with.  ``--workers N`` (N > 1)
trains data-parallel: PyTorch DDP through Ray Train
(:mod:`perception.train_ddp`), on this machine or, with ``--address``, a Ray
cluster; ``--batch`` stays the global batch.
"""

from __future__ import annotations

import json
from pathlib import Path

from flights.common.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train a depth network self-supervised on flight records / image folders / KITTI raw (needs torch)",
        description="Train a built-in depth network by the RTS-Mono recipe; resumable, with CSV/TensorBoard logs.",
    )
    p.add_argument("--model", help="a built-in depth model (see `uavdepth models list`)")
    p.add_argument("--data", nargs="+", metavar="SRC", help="records (.mcap or folders of them), image folders, KITTI raw")  # fmt: skip
    p.add_argument("--val", nargs="+", metavar="REC", help="records with truth depth for validation (held out)")
    p.add_argument("--steps", type=int, help="optimiser steps (default 20000)")
    p.add_argument("--epochs", type=float, help="passes over the training triplets (instead of --steps)")
    p.add_argument("--batch", type=int, default=12)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--size", metavar="WxH", help="training (and network input) size (default: the model card's)")
    p.add_argument("--poses", choices=("posenet", "record"), default="posenet",
                   help="relative motion from a PoseNet (the paper's way) or the record's poses (fixes metric scale)")  # fmt: skip
    p.add_argument("--supervision", choices=("self", "truth"), default="self",
                   help="self-supervised (default) or a scale-invariant loss on the sim's truth depth")  # fmt: skip
    p.add_argument("--consistency-batch", type=int, metavar="N",
                   help="frames of each batch the cross-scale consistency runs on (default: all)")  # fmt: skip
    p.add_argument(
        "--depth-range", metavar="MIN,MAX", help="disparity range in metres (default: the card's output range)"
    )
    p.add_argument("--init-depth", type=float, metavar="M",
                   help="depth the untrained network starts at (default with --poses record: twice the median height)")  # fmt: skip
    p.add_argument("--warmup", type=int, default=0, metavar="STEPS", help="linear learning-rate warm-up steps")
    p.add_argument("--min-baseline", type=float, metavar="M",
                   help="least camera motion between a triplet's frames (default 1.0 m; UAV heights want more)")  # fmt: skip
    p.add_argument("--intrinsics", metavar="FX,FY,CX,CY", help="pixel intrinsics of image-folder data")
    p.add_argument("--split", metavar="FILE", help="KITTI: an Eigen split file of the frames to train on")
    p.add_argument("--init", metavar="CKPT", help="encoder weights to start from (an official Lite-Mono checkpoint)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR")
    p.add_argument("--out", metavar="DIR", help="run folder (default runs/MODEL)")
    p.add_argument("--device", default="cpu", help="cpu or cuda[:N]")
    p.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto")
    p.add_argument("--threads", type=int, help="torch threads (default: torch's choice)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, metavar="N",
                   help="data-parallel ranks (PyTorch DDP through Ray; default 1: one process); --batch is the global batch")  # fmt: skip
    p.add_argument("--address", metavar="ADDR",
                   help="Ray cluster to run the --workers on (auto, HOST:PORT, ray://HOST:PORT; default: start Ray here)")  # fmt: skip
    p.add_argument("--checkpoint-every", type=float, default=300.0, metavar="S", help="seconds between checkpoints")
    p.add_argument("--val-every", type=int, default=500, metavar="STEPS")
    p.add_argument("--cache", metavar="DIR", help="frame cache folder (default ~/.cache/uavdepth/train)")
    p.set_defaults(func=_cmd_train)


def _resolve(args) -> dict:
    """The run's settings: from the command line, or from DIR/run.json with --resume."""
    if args.resume:
        run = Path(args.resume) / "run.json"
        if not run.exists():
            raise UserError(f"--resume {args.resume}: no run.json there (not a training run folder)")
        saved = json.loads(run.read_text())
        s = dict((saved.get("sessions") or [saved])[-1]["args"])  # the latest session's settings
        if args.steps:
            s["steps"] = args.steps  # extending a finished run is allowed
        if args.min_baseline:
            s["min_baseline"] = args.min_baseline  # triplets chosen anew from here on (run.json's sessions say when)
        s["out"], s["resume"] = args.resume, True
        s["workers"] = args.workers or s.get("workers") or 1  # a DDP run resumes as one unless told otherwise
        return _check_workers(s, args)
    if not args.model or not args.data:
        raise UserError("train needs --model and --data (or --resume DIR)")
    from perception.registry import get_card, parse_size

    card = get_card(args.model)
    size = parse_size(args.size) if args.size else card.input.size
    if size[0] % 16 or size[1] % 16:
        raise UserError(f"--size {size[0]}x{size[1]}: both sides must be multiples of 16")
    intrinsics = None
    if args.intrinsics:
        try:
            intrinsics = [float(v) for v in args.intrinsics.split(",")]
            assert len(intrinsics) == 4
        except (ValueError, AssertionError):
            raise UserError(f"--intrinsics {args.intrinsics!r}: expected fx,fy,cx,cy in pixels") from None
    depth_range = None
    if args.depth_range:
        try:
            depth_range = [float(v) for v in args.depth_range.split(",")]
            assert len(depth_range) == 2 and 0 < depth_range[0] < depth_range[1]
        except (ValueError, AssertionError):
            raise UserError(f"--depth-range {args.depth_range!r}: expected MIN,MAX metres with 0 < MIN < MAX") from None
    s = {
        "depth_range": depth_range, "init_depth": args.init_depth, "warmup": args.warmup,
        "model": args.model, "data": args.data, "val": args.val or [], "size": list(size), "steps": args.steps,
        "epochs": args.epochs, "batch": args.batch, "lr": args.lr, "poses": args.poses,
        "supervision": args.supervision, "consistency_batch": args.consistency_batch,
        "min_baseline": args.min_baseline or 1.0, "intrinsics": intrinsics, "split": args.split, "init": args.init,
        "out": args.out or f"runs/{args.model}", "device": args.device, "precision": args.precision,
        "threads": args.threads, "seed": args.seed, "checkpoint_every": args.checkpoint_every,
        "val_every": args.val_every, "cache": args.cache, "resume": False, "workers": args.workers or 1,
    }  # fmt: skip
    return _check_workers(s, args)


def _check_workers(s: dict, args) -> dict:
    n = s["workers"]
    if n < 1:
        raise UserError(f"--workers {n}: must be at least 1")
    if s["batch"] % n:
        raise UserError(f"--batch {s['batch']} is the global batch: it must divide evenly among --workers {n} "
                        f"(each worker takes batch/N), e.g. --batch {s['batch'] - s['batch'] % n or n}")  # fmt: skip
    if args.address and n < 2:
        raise UserError("--address runs data-parallel workers on a Ray cluster: it needs --workers 2 or more")
    return s


def _cmd_train(args) -> int:
    from perception.registry import torch_available

    if not torch_available():
        raise UserError("training needs PyTorch: pip install 'uavdepth[train]'")
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from flights.datasets import build_cache
    from perception.data import select_triplets
    from perception.train import TrainConfig, fit

    s = _resolve(args)
    err = Console(stderr=True)
    size = tuple(s["size"])
    cache = build_cache(s["data"], size, s["cache"], s["intrinsics"], s["split"], log=err.print)
    val = build_cache(s["val"], size, s["cache"], log=err.print) if s["val"] else None
    if val is not None and val.truth is None:
        raise UserError(f"--val {' '.join(s['val'])}: has no truth depth to validate against")
    steps = s["steps"]
    if not steps:
        n = len(select_triplets(cache, min_baseline=s["min_baseline"]))
        steps = max(1, round((s["epochs"] or 0) * n / s["batch"])) if s["epochs"] else 20000
    cfg = TrainConfig(
        steps=steps, batch=s["batch"], lr=s["lr"], poses=s["poses"], supervision=s["supervision"],
        consistency_batch=s.get("consistency_batch"), seed=s["seed"], threads=s["threads"], device=s["device"],
        precision=s["precision"], checkpoint_every_s=s["checkpoint_every"], val_every=s["val_every"],
        min_depth=(s.get("depth_range") or [None, None])[0], max_depth=(s.get("depth_range") or [None, None])[1],
        init_depth=s.get("init_depth"), warmup_steps=s.get("warmup", 0),
    )  # fmt: skip
    out = Path(s["out"])
    out.mkdir(parents=True, exist_ok=True)
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=err, transient=False) as progress:  # fmt: skip
        task = progress.add_task(f"training {s['model']}", total=steps)

        def log(row):
            val_txt = f" val AbsRel {row['val']['abs_rel']:.3f}" if row.get("val") else ""
            progress.update(task, completed=row["step"],
                            description=f"training {s['model']} loss {row['loss']:.4f}{val_txt}")  # fmt: skip

        try:
            if s["workers"] > 1:
                from perception.train_ddp import fit_distributed

                last = fit_distributed(s["model"], cache, out, cfg, s["workers"], args.address, val_cache=val,
                                       resume=s["resume"], init=s["init"], log=log, min_baseline=s["min_baseline"],
                                       run_args=s)  # fmt: skip
            else:
                last = fit(s["model"], cache, out, cfg, val_cache=val, resume=s["resume"], init=s["init"], log=log,
                           min_baseline=s["min_baseline"], run_args=s)  # fmt: skip
        except KeyboardInterrupt:
            err.print(f"stopped; checkpoint saved: resume with `uavdepth train --resume {out}`")
            return 130
    v = last.get("val") or {}
    val_txt = f"; validation Abs Rel {v['abs_rel']:.3f}, d1 {v['a1']:.3f}" if v else ""
    print(
        f"trained {s['model']} for {last['step']} steps (loss {last['loss']:.4f}{val_txt}); weights: {out / 'weights.pt'}"
    )
    return 0
