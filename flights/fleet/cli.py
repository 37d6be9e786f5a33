"""``uavdepth batch SWEEP.yaml``: fly every flight of a sweep on Ray (embedded here, or a cluster by address)."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "batch", help="fly a sweep of simulated flights on Ray (this machine, or a cluster with --address)",
        description="Fly every flight of SWEEP.yaml (a base spec and its overrides: see flights/fleet/sweep.py) as "
        "one Ray task each, records under --out/NAME/record.mcap.  A failed flight is reported and the rest go on; "
        "a worker that dies mid-flight is retried; --resume flies only the flights without a complete record.",
    )  # fmt: skip
    p.add_argument("sweep", help="the sweep file (YAML)")
    p.add_argument(
        "--out",
        metavar="DIR|URL",
        help="where the flights go: a folder (shared by every node of a "
        "cluster) or an s3:// prefix (default: out/batch/<sweep name>)",
    )
    p.add_argument("--address", metavar="ADDR", help="a Ray cluster to join: auto, HOST:PORT or ray://HOST:PORT "
                   "(default: start Ray on this machine)")  # fmt: skip
    p.add_argument("--resume", action="store_true", help="keep the complete flights in --out, fly the rest")
    p.add_argument("--retries", type=int, default=2, metavar="N", help="re-runs of a flight whose worker died")
    p.add_argument("--dashboard", action="store_true",
                   help="embedded Ray: also serve the Ray dashboard on http://127.0.0.1:8265")  # fmt: skip
    p.add_argument("--dashboard-host", default="127.0.0.1", metavar="ADDR",
                   help="where the dashboard listens (default 127.0.0.1; 0.0.0.0 exposes it to the network)")  # fmt: skip
    p.add_argument("--plan-only", action="store_true", help="validate the sweep and list its flights; fly nothing")
    p.set_defaults(func=_cmd_batch)


def _cmd_batch(args) -> int:
    from pathlib import Path

    from flights.common.errors import UserError
    from flights.fleet import run_batch
    from flights.fleet.sweep import load_sweep

    sweep = load_sweep(args.sweep)
    if args.plan_only:
        for j in sweep.jobs:
            print(f"{j.name}: {j.overrides}")
        print(f"{len(sweep.jobs)} flight(s)")
        return 0
    if not 0 <= args.retries <= 10:
        raise UserError(f"--retries {args.retries}: 0..10")
    out = args.out or str(Path("out/batch") / sweep.name)  # a folder or a URL (s3://bucket/prefix)
    results = run_batch(sweep, out, args.address, resume=args.resume, retries=args.retries, dashboard=args.dashboard,
                        dashboard_host=args.dashboard_host)  # fmt: skip
    counts = {s: sum(r.status == s for r in results) for s in ("complete", "skipped", "failed")}
    print(f"batch {sweep.name}: {counts['complete']} flown, {counts['skipped']} complete before, "
          f"{counts['failed']} failed; records under {out}")  # fmt: skip
    for r in results:
        if r.status == "failed":
            print(f"  failed: {r.name}: {r.error}")
    return 1 if counts["failed"] else 0
