"""``uavdepth demo`` (what ``make demo`` runs): fly, replay, compare — the main job on the embedded defaults.

1. a simulated flight of the embedded spec (``flights/specs/demo.yaml``) with
   RTS-Mono-XS on every frame → ``DIR/record.mcap``;
2. a replay of that record with Lite-Mono → ``DIR/replayed.mcap`` (both models' depth);
3. a comparison against the simulator's truth → ``DIR/report/report.html`` + ``metrics.json``.

A demo run replaces the files a previous demo run left in ``DIR`` (only those).
"""

from __future__ import annotations

import shutil
from pathlib import Path

FLY_MODEL = "rtsmono-xs"
REPLAY_MODEL = "litemono"


def run_demo(out: str | Path = "out/demo", speed: float | None = None, timeout_s: float | None = 600.0) -> int:
    # The demo flight takes ~110 s of wall time at the spec's 2x; the timeout only catches a stuck flight.
    from flights.compare import run_compare
    from flights.fly import FlightOptions, fly
    from flights.replay import replay
    from flights.spec import load_demo_spec
    from perception.registry import get_card

    out = Path(out)
    record, replayed, report = out / "record.mcap", out / "replayed.mcap", out / "report"
    for old in (record, replayed, replayed.with_name(replayed.name + ".partial")):
        old.unlink(missing_ok=True)
    if report.is_dir():
        shutil.rmtree(report)
    spec = load_demo_spec()
    print(f"[1/3] flying {spec.name} in the simulator with {FLY_MODEL} …", flush=True)
    summary = fly(FlightOptions(spec=spec, out_dir=out, sim=True, models=[FLY_MODEL], speed=speed, timeout_s=timeout_s))
    print(f"      {summary.end_reason}: {summary.frames} frames, {summary.frames_inferred} with depth, "
          f"{summary.frames_dropped} dropped (inference slower than the camera)", flush=True)  # fmt: skip
    print(f"[2/3] replaying with {REPLAY_MODEL} …", flush=True)
    replay(record, [REPLAY_MODEL], replayed)
    print("[3/3] comparing against the simulator's truth …", flush=True)
    metrics, html = run_compare(replayed, "truth", 1, report)
    print()
    print(f"record:   {record}")
    print(f"replayed: {replayed}")
    print(f"report:   {html}")
    print(f"metrics:  {metrics}")
    untrained = [m for m in (FLY_MODEL, REPLAY_MODEL) if get_card(m).weights.status == "untrained"]
    if untrained:
        print(f"({', '.join(untrained)}: untrained weights for now; the report marks them † on every table)")
    return 0
