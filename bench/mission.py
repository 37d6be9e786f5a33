"""Mission benchmark: planning speed, survey coverage, file round-trip speed, and (``--fly``) cross-track error in the sim.

    .venv/bin/python bench/mission.py [--fly] [--speed 8]

* plans a 400 m x 300 m survey (40 m, crosshatch) and an orbit; times
  ``route_from_spec``, validation and each format's export + import;
* rasterises the survey's camera footprints (0.5 m cells) to measure coverage;
* with ``--fly``: flies a survey and an orbit against ``sim.Simulator`` through
  MAVSDK in calm air and reports the true track's cross-track error to the plan.

Prints a few lines, then, as the last line, one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mission import route_from_spec  # noqa: E402
from mission.formats.qgc import dumps_plan, loads_plan  # noqa: E402
from mission.formats.wpl import dumps_wpl, loads_wpl  # noqa: E402
from mission.formats.yamlfile import dumps_yaml, loads_yaml  # noqa: E402
from mission.plan import footprint, to_local, trigger_distance  # noqa: E402
from mission.spec import Home, MissionSpec, OrbitItem, SurveyItem, TakeoffItem, WaypointItem  # noqa: E402
from mission.validate import validate_route  # noqa: E402

HOME = Home(47.397742, 8.545594, 488.0)
AREA_NE = ((10.0, 10.0), (10.0, 410.0), (250.0, 380.0), (310.0, 40.0))


def timed(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


def coverage(route, item) -> float:
    import shapely
    from shapely.geometry import Polygon

    wps = [i for i in route.items if isinstance(i, WaypointItem)]
    en = to_local(route.home, [(w.lat, w.lon) for w in wps])
    w, h = footprint(item.alt, item.hfov_deg), footprint(item.alt, item.vfov_deg)
    step = trigger_distance(item.alt, item.vfov_deg, item.front_overlap)
    shots = []
    for k in range(0, len(en) - 1, 2):
        a, b = en[k], en[k + 1]
        length = np.linalg.norm(b - a)
        u = (b - a) / length
        v = np.array([-u[1], u[0]])
        for s in np.arange(0.0, length + 1e-9, step):
            c = a + u * s
            shots.append(Polygon([c + p * u * h / 2 + q * v * w / 2 for p, q in ((-1, -1), (1, -1), (1, 1), (-1, 1))]))
    covered = shapely.union_all(shots)
    area = Polygon([(e, n) for n, e in AREA_NE])
    x0, y0, x1, y1 = area.bounds
    xs, ys = np.meshgrid(np.arange(x0, x1, 0.5), np.arange(y0, y1, 0.5))
    inside = shapely.contains_xy(area, xs, ys)
    return float(shapely.contains_xy(covered, xs[inside], ys[inside]).mean())


def fly(route, speed: float) -> dict:
    from flights.common.net import free_port
    from mission.autopilot import Autopilot
    from sim import SimConfig, Simulator

    port = free_port(socket.SOCK_DGRAM)
    cfg = SimConfig(home=HOME.geo(), speed=speed, api_port=port, gcs_port=None, gusts=False)
    samples, state = [], {"current": -1}
    t0 = time.monotonic()
    with Simulator(cfg) as sim:
        stop = threading.Event()

        def sample():
            while not stop.wait(0.01):
                samples.append((state["current"], sim.truth()))

        th = threading.Thread(target=sample, daemon=True)
        th.start()

        async def run():
            ap = await Autopilot.connect(f"udpin://127.0.0.1:{port}", timeout_s=20)
            try:
                await ap.wait_healthy(60)
                await ap.upload(route)
                await ap.arm()
                state["t_start"] = sim.time_s
                await ap.start()
                async for p in ap.progress():
                    state["current"] = p.current
                await ap.wait_landed(300)
                state["t_landed"] = sim.time_s
            finally:
                await ap.close()

        asyncio.run(run())
        stop.set()
        th.join(2)
        sim_s = sim.time_s
    pts = np.array([t.position_ned for cur, t in samples if cur >= 1 and t.in_air])
    d = route.distance_to_path(pts, start=1)
    return {
        "cross_track_max_m": round(float(d.max()), 3),
        "cross_track_p95_m": round(float(np.percentile(d, 95)), 3),
        "cross_track_mean_m": round(float(d.mean()), 3),
        "samples": len(d),
        "sim_s": round(sim_s, 1),
        "flown_s": round(state["t_landed"] - state["t_start"], 1),  # sim time from start to landed
        "wall_s": round(time.monotonic() - t0, 1),
        "planned_duration_s": round(route.duration_s(), 1),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fly", action="store_true", help="also fly a survey and an orbit in the simulator")
    ap.add_argument("--speed", type=float, default=8.0, help="sim speed for --fly (x real time)")
    args = ap.parse_args()

    survey = SurveyItem(polygon_ne=AREA_NE, alt=40.0, angle_deg=15.0, crosshatch=True)
    spec = MissionSpec(
        home=HOME,
        route=(TakeoffItem(alt=40.0), survey, OrbitItem(north=150.0, east=200.0, radius=60.0, alt=40.0, laps=2)),
        finish="rtl",
    )
    route, t_plan = timed(lambda: route_from_spec(spec))
    _, t_validate = timed(lambda: validate_route(route))
    result = {
        "items": len(route.items),
        "length_m": round(route.length_m(), 1),
        "duration_s": round(route.duration_s(), 1),
        "plan_ms": round(t_plan * 1e3, 2),
        "validate_ms": round(t_validate * 1e3, 2),
    }
    for name, dump, load in (
        ("plan", dumps_plan, loads_plan),
        ("wpl", dumps_wpl, loads_wpl),
        ("yaml", dumps_yaml, loads_yaml),
    ):
        back, t = timed(lambda d=dump, lo=load: lo(d(route)))
        assert back.items == route.items
        result[f"{name}_roundtrip_ms"] = round(t * 1e3, 2)
    only_survey = route_from_spec(
        MissionSpec(home=HOME, route=(SurveyItem(polygon_ne=AREA_NE, alt=40.0, angle_deg=15.0),))
    )
    result["survey_coverage"] = round(coverage(only_survey, survey), 5)
    print(f"planned {result['items']} items, {result['length_m']:.0f} m in {result['plan_ms']:.1f} ms; "
          f"coverage {result['survey_coverage']:.4f}")  # fmt: skip
    if args.fly:
        fly_survey = route_from_spec(
            MissionSpec(
                home=HOME,
                route=(
                    TakeoffItem(alt=20.0),
                    SurveyItem(
                        polygon_ne=((20, 10), (20, 90), (70, 90), (70, 10)), alt=20.0, turnaround=5.0, speed=6.0
                    ),
                ),
                finish="land_home",
            )
        )
        fly_orbit = route_from_spec(
            MissionSpec(
                home=HOME,
                route=(
                    TakeoffItem(alt=15.0),
                    OrbitItem(north=40.0, east=0.0, radius=20.0, alt=15.0, laps=2, speed=5.0),
                ),
                finish="land_home",
            )
        )
        result["fly_survey"] = fly(fly_survey, args.speed)
        print("survey flight:", result["fly_survey"])
        result["fly_orbit"] = fly(fly_orbit, args.speed)
        print("orbit flight:", result["fly_orbit"])
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
