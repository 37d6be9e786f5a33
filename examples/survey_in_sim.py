#!/usr/bin/env python3
"""Plan a lawnmower survey in Python and fly it in the simulator with depth running on every frame.

What it shows:

* a mission built in code — ``mission.MissionSpec`` with a ``SurveyItem`` (the polygon planner) — not YAML;
* planning and checking it (``mission.route_from_spec``, ``mission.validate_route``) and saving the
  route as a QGroundControl ``.plan``;
* flying it in ``uavdepth sim`` (started on free loopback ports) with RTS-Mono-XS on every camera
  frame (``flights.fly.fly``), everything recorded to one MCAP file;
* reading the record back (``flights.record.RecordReader``).

Run it from the repository root with the project's venv::

    .venv/bin/python examples/survey_in_sim.py --out out/survey
    .venv/bin/python examples/survey_in_sim.py --quick --out out/survey-quick   # a small area, sim at 5x

Then open ``out/survey/record.mcap`` in Foxglove, score it with
``uavdepth compare out/survey/record.mcap --out out/survey/report``, or re-run it with other models:
``.venv/bin/python examples/replay_and_compare.py out/survey``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flights.common.errors import UserError
from flights.fly import FlightEnd, FlightOptions, fly
from flights.record import RecordReader, depth_topic
from flights.spec import CameraSpec, FlightSpec, PerceptionSpec, RecordSpec, SimOptions, VehicleSpec
from mission import Home, MissionSpec, route_from_spec, save_route, validate_route
from mission.spec import Geofence, SurveyItem, TakeoffItem

# PX4 SITL's default home, which in the sim's city (world 7) is a park; the area below stays inside it,
# where nothing is taller than ~10 m (the buildings round the park are up to ~35 m).
HOME = Home(lat=47.397742, lon=8.545594, alt=488.0)
PARK_CENTRE_NE = (5.0, 10.0)  # metres north, east of home
MAX_AREA_M = (70.0, 80.0)  # north-south x east-west: the largest area that stays over the park


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="out/survey", help="folder for record.mcap and survey.plan (default: %(default)s)")
    p.add_argument("--quick", action="store_true", help="a small area, a small camera and the sim at 5x (CI)")
    p.add_argument("--area", default=None, help="survey area NxE metres (default 70x80; --quick 30x30)")
    p.add_argument("--alt", type=float, default=30.0, help="survey altitude above home, m (default: %(default)s)")
    p.add_argument("--speed", type=float, default=None, help="sim speed, x real time (default 3; --quick 5)")
    p.add_argument("--models", default="rtsmono-xs", help="depth models to run in flight, comma-separated")
    p.add_argument("--timeout", type=float, default=300.0, help="end the flight after this many seconds")
    p.add_argument("--force", action="store_true", help="replace OUT/record.mcap if it exists")
    args = p.parse_args(argv)
    n, e = _area(p, args.area or ("30x30" if args.quick else "70x80"))
    args.area_ne = (n, e)
    if not 20.0 <= args.alt <= 60.0:
        p.error(f"--alt {args.alt:g}: keep the survey between 20 and 60 m (clear of the park's trees, under the fence)")
    if args.speed is None:
        args.speed = 5.0 if args.quick else 3.0
    return args


def _area(p: argparse.ArgumentParser, text: str) -> tuple[float, float]:
    try:
        n, e = (float(v) for v in text.lower().split("x"))
    except ValueError:
        p.error(f"--area {text!r}: give NxE metres, e.g. 70x80")
    if not (10 <= n <= MAX_AREA_M[0] and 10 <= e <= MAX_AREA_M[1]):
        p.error(f"--area {text}: 10x10 .. {MAX_AREA_M[0]:g}x{MAX_AREA_M[1]:g} m keeps the survey over the park")
    return n, e


def build_spec(args: argparse.Namespace) -> FlightSpec:
    """The whole flight as typed objects: what `uavdepth fly` would read from a YAML spec."""
    (cn, ce), (n, e) = PARK_CENTRE_NE, args.area_ne
    area = ((cn - n / 2, ce - e / 2), (cn - n / 2, ce + e / 2), (cn + n / 2, ce + e / 2), (cn + n / 2, ce - e / 2))
    survey = SurveyItem(
        polygon_ne=area,  # (north, east) metres of home; `polygon=` takes (lat, lon) pairs instead
        alt=args.alt,
        angle_deg=0.0,  # lines run north-south
        hfov_deg=70.0,  # the camera footprint sets the line spacing ...
        side_overlap=0.6,  # ... with this overlap between neighbouring lines
        turnaround=5.0,  # metres flown straight beyond the area at each end of a line
        speed=5.0,
        trigger=False,  # our camera streams continuously; True adds distance triggers for a photo camera
    )
    mission = MissionSpec(
        home=HOME,
        route=(TakeoffItem(alt=args.alt), survey),
        finish="land_home",  # fly back at the survey altitude and land where it took off
        cruise_speed=6.0,
        geofence=Geofence(max_alt=80.0, max_distance=200.0),
    )
    quick = args.quick
    return FlightSpec(
        mission=mission,
        vehicle=VehicleSpec(sim=SimOptions(speed=args.speed, seed=1, world_seed=7)),
        camera=CameraSpec(width=320 if quick else 480, height=180 if quick else 270, rate_hz=5.0),
        perception=PerceptionSpec(models=tuple(m.strip() for m in args.models.split(",") if m.strip())),
        record=RecordSpec(out=args.out),
        name="example-survey",
        source=__file__,
    )


def main(argv=None) -> int:
    args = parse_args(argv)
    spec = build_spec(args)
    out = Path(args.out)

    # 1. Plan: the survey planner expands the polygon into lines of waypoints; check them against the limits.
    route = route_from_spec(spec.mission, name=spec.name)
    problems = validate_route(route)
    for v in problems:
        print(f"{v.severity}: {v}")
    if any(v.severity == "error" for v in problems):
        return 2
    out.mkdir(parents=True, exist_ok=True)
    save_route(route, out / "survey.plan")  # open it in QGroundControl, or `uavdepth plan out/survey/survey.plan`
    print(f"planned {len(route.items)} items, {route.length_m():.0f} m, ~{route.duration_s():.0f} s of flight "
          f"-> {out / 'survey.plan'}")  # fmt: skip

    # 2. Fly it: a `uavdepth sim --camera` child on free loopback ports, depth on a worker thread, one record.
    print(f"flying in the simulator at {args.speed:g}x with {', '.join(spec.perception.models) or 'no model'} ...")
    opts = FlightOptions(spec=spec, out_dir=out, sim=True, speed=args.speed, timeout_s=args.timeout, force=args.force)
    summary = fly(opts)

    # 3. What came back.
    rec = RecordReader(summary.record)
    print(f"flight ended: {summary.end_reason}")
    print(f"record: {summary.record}")
    print(f"  frames: {rec.frame_count}  ({summary.frames_dropped} not inferred: depth slower than the camera)")
    for model in rec.models:
        print(f"  frames with depth ({model}): {rec.topics[depth_topic(model)]}")
    print(f"  truth depth frames: {rec.topics.get('/truth/depth', 0)}  duration: "
          f"{((rec.end_ns or 0) - (rec.start_ns or 0)) / 1e9:.1f} s of sim time")  # fmt: skip
    if summary.pose_error_p95_m is not None:
        print(f"  recorded pose vs sim truth: p95 {summary.pose_error_p95_m:.2f} m")
    return 0 if summary.end is FlightEnd.COMPLETE else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except UserError as err:  # a mistake the user can fix: one line, no traceback (as the CLI does)
        print(f"error: {err}", file=sys.stderr)
        sys.exit(err.exit_code)
    except KeyboardInterrupt:
        sys.exit(130)
