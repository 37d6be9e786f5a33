#!/usr/bin/env python3
"""Re-run a folder of flight records with other depth models, score them, and print one table.

What it shows:

* finding the records of a folder (``*.mcap``, ``uavdepth fly`` and the other examples write them);
* ``flights.replay.replay``: the same frames through other models (here Lite-Mono) into a new record that
  keeps everything the original had — the original is only read;
* ``flights.compare.run_compare``: Eigen metrics against the sim's truth (or a reference model), temporal
  consistency, latency, into ``metrics.json`` + ``report.html`` per record;
* a rich table of the numbers that matter, and ``summary.json`` with the same rows.

Run it from the repository root with the project's venv::

    .venv/bin/python examples/replay_and_compare.py out/survey out/orbit --models litemono --out out/compare
    .venv/bin/python examples/replay_and_compare.py --quick --out out/compare-quick   # two small synthetic records

Records come from ``examples/survey_in_sim.py``, ``examples/custom_behaviour.py``, ``uavdepth fly`` or
``uavdepth import``.  Without a record, ``--quick`` writes two small synthetic ones (a flat ground with exact
truth, no simulator needed) so the script runs on its own.  Lite-Mono's weights are untrained for now
(marked † in the table); `uavdepth models list` shows every model.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from flights.common.errors import UserError
from flights.compare import run_compare
from flights.record import RecordReader
from flights.replay import parse_models, replay


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("records", nargs="*", help="records (.mcap) or folders of them (searched recursively)")
    p.add_argument("--models", default="litemono", help="models to replay with, comma-separated (default: %(default)s)")
    p.add_argument("--reference", default="auto", help="truth, a model in the record, or auto (truth where recorded)")
    p.add_argument("--every", type=int, default=1, help="score every Nth frame (default: %(default)s)")
    p.add_argument(
        "--out", default="out/compare", help="folder for replayed records and reports (default: %(default)s)"
    )
    p.add_argument("--quick", action="store_true", help="score every 2nd frame; without records, make 2 synthetic ones")
    p.add_argument("--force", action="store_true", help="replace this script's earlier outputs in OUT")
    args = p.parse_args(argv)
    if args.every < 1:
        p.error("--every must be at least 1")
    if not args.records and not args.quick:
        p.error("give one or more records or folders (or --quick to make two synthetic ones)")
    if args.quick and args.every == 1:
        args.every = 2
    return args


def find_records(paths: list[str], out: Path) -> list[Path]:
    """Every .mcap under ``paths`` except replays (of this script's or anyone's); files named on the command line."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            for f in sorted(p.rglob("*.mcap")):
                if out.resolve() in f.resolve().parents or "replay" in RecordReader(f).metadata:
                    continue  # our own outputs, and records that are already a replay of another
                found.append(f)
        elif p.is_file():
            found.append(p)
        else:
            raise UserError(f"{p}: no such record or folder")
    if not found:
        raise UserError(f"no .mcap records in {', '.join(paths)}")
    return found


def synthetic_records(folder: Path) -> list[Path]:
    """Two short sim-like records (truth depth, poses) with no depth model in them yet."""
    from flights.synthetic import write_synthetic_record

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, n in enumerate((12, 16)):
        path = folder / f"synthetic-{i + 1}.mcap"
        path.unlink(missing_ok=True)
        paths.append(write_synthetic_record(path, n_frames=n, size=(192, 108)))
    return paths


def median_frame(per_frame: list[dict], key: str) -> float | None:
    values = sorted(p[key] for p in per_frame if p.get(key) is not None)
    return values[len(values) // 2] if values else None


def main(argv=None) -> int:
    args = parse_args(argv)
    models = parse_models(args.models)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    records = find_records(args.records, out) if args.records else synthetic_records(out / "records")
    progress = sys.stderr.isatty()

    rows = []
    names: set[str] = set()
    for src in records:
        # One output folder per record, named after where it came from (out/survey/record.mcap -> survey-record).
        name = f"{src.parent.name}-{src.stem}" if src.parent.name else src.stem
        while name in names:
            name += "+"
        names.add(name)
        replayed, report = out / name / "replayed.mcap", out / name / "report"
        if replayed.exists() and args.force:
            replayed.unlink()
        replayed.parent.mkdir(parents=True, exist_ok=True)

        print(f"{src}: {RecordReader(src).frame_count} frames; replaying with {', '.join(models)} ...", flush=True)
        replay(src, models, replayed, progress=progress)  # an interrupted replay resumes on the next run
        metrics_path, html = run_compare(replayed, args.reference, args.every, report, progress=progress)
        result = json.loads(metrics_path.read_text())
        for model, m in result["models"].items():
            overall, lat = m["overall"], m["latency_ms"]
            rows.append({
                "record": name, "model": model, "untrained": m["untrained"], "measured_in": m["measured_in"],
                "reference": result["reference"], "frames_scored": m["frames_scored"],
                "abs_rel": overall.get("abs_rel"), "rmse": overall.get("rmse"), "a1": overall.get("a1"),
                "abs_rel_median_frame": median_frame(m["per_frame"], "abs_rel"),
                "tc_abs_rel": m["temporal_consistency"]["tc_abs_rel"],
                "latency_p50_ms": lat["p50"], "fps_model": m["fps_model"],
                "report": str(html),
            })  # fmt: skip

    table = Table(title=f"depth models against the reference ({', '.join(sorted({r['reference'] for r in rows}))})")
    cols = ("record", "model", "frames", "Abs Rel", "median", "RMSE m", "δ1", "TC", "p50 ms", "FPS", "measured in")
    for col in cols:
        table.add_column(col, justify="left" if col in ("record", "model", "measured in") else "right")

    def f(v, fmt):
        return "–" if v is None else format(v, fmt)

    for r in rows:
        table.add_row(
            r["record"], r["model"] + (" †" if r["untrained"] else ""), str(r["frames_scored"]),
            f(r["abs_rel"], ".3f"), f(r["abs_rel_median_frame"], ".3f"), f(r["rmse"], ".2f"), f(r["a1"], ".3f"), f(r["tc_abs_rel"], ".3f"),
            f(r["latency_p50_ms"], ".1f"), f(r["fps_model"], ".1f"), r["measured_in"],
        )  # fmt: skip
    console = Console(width=None if sys.stdout.isatty() else 120)
    console.print(table)
    console.print(
        "Abs Rel: the mean over frames (Eigen), median: the median frame's (a record that starts and ends "
        "on the ground has frames of grass a metre away that median scaling cannot fix; they dominate the mean)"
    )
    if any(r["untrained"] for r in rows):
        console.print("† untrained weights (seeded random initialisation): its numbers say nothing about the model yet")
    summary = out / "summary.json"
    summary.write_text(json.dumps(rows, indent=2))
    print(f"reports: {out}/*/report/report.html\nsummary: {summary}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except UserError as err:  # a mistake the user can fix: one line, no traceback (as the CLI does)
        print(f"error: {err}", file=sys.stderr)
        sys.exit(err.exit_code)
    except KeyboardInterrupt:
        sys.exit(130)
