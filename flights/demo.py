"""``uavdepth demo`` (what ``make demo`` runs): fly, replay, compare — the main job on the embedded defaults.

1. a simulated flight of the embedded spec (``flights/specs/demo.yaml``) with
   RTS-Mono-XS on every frame → ``DIR/record.mcap``;
2. a replay of that record with Lite-Mono → ``DIR/replayed.mcap`` (both models' depth);
3. a comparison against the simulator's truth → ``DIR/report/report.html`` + ``metrics.json``.

``DIR`` may hold a previous demo's files: the demo refuses to touch them
unless ``force`` (``--force``; ``make demo`` passes it for its own
``out/demo``), and then replaces only those — the two records, the replay's
partial file and the report's ``report.html`` / ``metrics.json`` — never
anything else in ``DIR``.  A flight that does not finish (Ctrl-C, SIGTERM, a
failure) stops the demo there, its record kept; it does not go on to replay
half a flight.
"""

from __future__ import annotations

from pathlib import Path

from flights.common.errors import UserError

FLY_MODEL = "rtsmono-xs"
REPLAY_MODEL = "litemono"


def demo_outputs(out: Path) -> list[Path]:
    """Every file a demo run writes in ``out`` (and so the only ones it may replace)."""
    record, replayed, report = out / "record.mcap", out / "replayed.mcap", out / "report"
    return [record, replayed, replayed.with_name(replayed.name + ".partial"), report / "report.html",
            report / "metrics.json"]  # fmt: skip


def run_demo(
    out: str | Path = "out/demo", speed: float | None = None, timeout_s: float | None = 600.0, force: bool = False
) -> int:
    # The demo flight takes ~110 s of wall time at the spec's 2x; the timeout only catches a stuck flight.
    from flights.compare import run_compare
    from flights.flight import FlightEnd
    from flights.fly import FlightOptions, fly
    from flights.replay import replay
    from flights.spec import load_demo_spec
    from perception.registry import get_card

    out = Path(out)
    record, replayed, report = out / "record.mcap", out / "replayed.mcap", out / "report"
    previous = [p for p in demo_outputs(out) if p.exists()]
    if previous and not force:
        names = ", ".join(str(p.relative_to(out)) for p in previous)
        raise UserError(f"{out} holds a previous demo's files ({names}); pass --force to replace those (and only "
                        f"those), or choose another --out")  # fmt: skip
    for old in previous:
        old.unlink()
    spec = load_demo_spec()
    print(f"[1/3] flying {spec.name} in the simulator with {FLY_MODEL} …", flush=True)
    summary = fly(FlightOptions(spec=spec, out_dir=out, sim=True, models=[FLY_MODEL], speed=speed, timeout_s=timeout_s))
    print(f"      {summary.end_reason}: {summary.frames} frames, {summary.frames_inferred} with depth, "
          f"{summary.frames_dropped} dropped (inference slower than the camera)", flush=True)  # fmt: skip
    reason = summary.end_reason
    if summary.end in (FlightEnd.INTERRUPTED, FlightEnd.TERMINATED):
        print(f"demo stopped: the flight was {reason}; its record is kept at {record}", flush=True)
        return summary.end.exit_code
    if summary.end is not FlightEnd.COMPLETE:
        raise UserError(f"the demo flight did not finish ({reason}); its record is kept at {record}", exit_code=1)
    print(f"[2/3] replaying with {REPLAY_MODEL} …", flush=True)
    replay(record, [REPLAY_MODEL], replayed)
    print("[3/3] comparing against the simulator's truth …", flush=True)
    metrics, html = run_compare(replayed, "truth", 1, report, bench_s=3.0)
    print()
    print(f"record:   {record}")
    print(f"replayed: {replayed}")
    print(f"report:   {html}")
    print(f"metrics:  {metrics}")
    untrained = [m for m in (FLY_MODEL, REPLAY_MODEL) if get_card(m).weights.status == "untrained"]
    if untrained:
        print(f"({', '.join(untrained)}: untrained weights for now; the report marks them † on every table)")
    return 0
