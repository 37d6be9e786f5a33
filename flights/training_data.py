"""The recipe for the simulated training data of the shipped depth models, and the command that flies it.

``python -m flights.training_data --out data/sim`` plans and flies a fixed set
of simulated flights (``uavdepth fly --sim --models none --lockstep``), one
record per flight, so anyone can regenerate the data the shipped models were
trained on; ``--ray`` (or ``--address ADDR``) flies them as a fleet
(:mod:`flights.fleet`), on this machine's cores or a cluster's.  The same
recipe with the same seeds gives the same routes.

The recipe (:data:`TRAIN_WORLDS`, :data:`HELDOUT_WORLD`, :func:`flights_for`):

* every training world (procedural city seed) gets a loop along its streets
  (between the buildings), an orbit, a lawnmower survey and a two-pass corridor
  across town, at 20-60 m where the buildings allow with headings and radii drawn
  from a generator seeded by the world seed; the forward camera (480x270, 90 deg
  hfov, as in the demo) looks down 15-30 deg;
* world 7 (the demo's city) is held out: it is flown only for validation and
  evaluation, never for training;
* the camera records at 5 Hz of sim time while the vehicle flies 8-10 m/s
  (~2 m between frames, enough parallax at these heights for triplets);
* each route is lifted until it clears everything within 4 m of its path
  by 8 m (checked by casting rays down onto the world's mesh), so no flight
  passes through a tower.

Records are ~0.2 MB per frame (the truth depth dominates); a training world is
~2,500 frames.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from flights.common.errors import UserError
from flights.common.frames import DEFAULT_HOME
from flights.spec import DEMO_WORLD_SEED

TRAIN_WORLDS = (1, 2, 3)
HELDOUT_WORLD = DEMO_WORLD_SEED  # the demo's city: never trained on
HOME = {"lat": DEFAULT_HOME.lat, "lon": DEFAULT_HOME.lon, "alt": DEFAULT_HOME.alt}
CAMERA = {"source": "sim", "width": 480, "height": 270, "hfov_deg": 90, "rate_hz": 5}
CLEARANCE_M, LATERAL_M, MAX_ALT_M = 8.0, 4.0, 110.0


def _mission(route: list[dict]) -> dict:
    return {
        "home": HOME,
        "cruise_speed": 9.0,
        "max_speed": 12.0,
        "route": [{"type": "takeoff", "alt": 25}, *route, {"type": "rtl"}],
        "geofence": {"max_alt": 150, "max_distance": 900},
    }


def _street_loop(world: int, rng, candidates: int = 8) -> list[dict]:
    """Waypoints around a block of streets (two north-south and two east-west roads of the world's grid).

    Of ``candidates`` random blocks, the one with the most room over its streets is
    kept, so the loop flies between the buildings rather than being lifted over them.
    """
    from sim.city import build_city

    city = build_city(world)
    mesh = city.to_trimesh()
    east = [c for c in city.info["road_centres_east_m"] if 60 < abs(c) < 400]
    north = [c for c in city.info["road_centres_north_m"] if 60 < abs(c) < 400]
    alt = round(float(rng.uniform(22, 35)), 1)
    best, best_margin = None, -np.inf
    for _ in range(candidates):
        e1, e2 = sorted(rng.choice(east, 2, replace=False).tolist())
        n1, n2 = sorted(rng.choice(north, 2, replace=False).tolist())
        corners = [(n1, e1), (n2, e1), (n2, e2), (n1, e2), (n1, e1)]
        loop = [{"type": "waypoint", "north": round(n, 1), "east": round(e, 1), "alt": alt, "speed": 8.0} for n, e in corners]  # fmt: skip
        margin = _lowest_margin(loop, mesh)
        if margin > best_margin:
            best, best_margin = loop, margin
    return best


def flights_for(world: int, heldout: bool = False) -> list[dict]:
    """The flights of one world as ``{name, pitch_deg, wind, route}`` dicts (routes before clearance lifting)."""
    rng = np.random.default_rng(1000 + world)
    out = [{"name": f"w{world}-streets", "pitch_deg": -15.0, "route": _street_loop(world, rng)}]
    r = float(rng.uniform(130, 240))
    out.append(
        {
            "name": f"w{world}-orbit",
            "pitch_deg": -20.0,
            "route": [
                {
                    "type": "orbit",
                    "north": 0.0,
                    "east": 0.0,
                    "alt": round(float(rng.uniform(35, 55)), 1),
                    "radius": round(r, 1),
                    "laps": 1.0 if not heldout else 0.5,
                    "direction": "cw" if world % 2 else "ccw",
                    "start_deg": round(float(rng.uniform(0, 360)), 1),
                    "speed": 9.0,
                }
            ],
        }
    )
    corridor_angle = float(rng.uniform(0, math.pi))
    half_len = 330.0
    dn, de = half_len * math.cos(corridor_angle), half_len * math.sin(corridor_angle)
    out.append(
        {
            "name": f"w{world}-corridor",
            "pitch_deg": -15.0,
            "route": [
                {
                    "type": "corridor",
                    "path_ne": [[round(-dn, 1), round(-de, 1)], [round(dn, 1), round(de, 1)]],
                    "alt": round(float(rng.uniform(20, 45)), 1),
                    "width": 60.0,
                    "passes": 2,
                    "trigger": False,
                    "speed": 10.0,
                }
            ],
        }
    )
    if not heldout:
        cn, ce = (float(v) for v in rng.uniform(-120, 120, 2))
        h = 180.0
        out.append(
            {
                "name": f"w{world}-survey",
                "pitch_deg": -30.0,
                "route": [
                    {
                        "type": "survey",
                        "polygon_ne": [
                            [round(cn - h, 1), round(ce - h, 1)],
                            [round(cn + h, 1), round(ce - h, 1)],
                            [round(cn + h, 1), round(ce + h, 1)],
                            [round(cn - h, 1), round(ce + h, 1)],
                        ],
                        "alt": round(float(rng.uniform(45, 60)), 1),
                        "angle_deg": round(float(rng.uniform(0, 180)), 1),
                        "side_overlap": 0.2,
                        "trigger": False,
                        "speed": 10.0,
                    }
                ],
            }
        )
    for i, f in enumerate(out):
        f["wind"] = f"{rng.uniform(0, 5):.1f}@{int(rng.uniform(0, 360))}"
        f["seed"] = world * 10 + i
    return out


def _lowest_margin(route_items: list[dict], mesh) -> float:
    """The smallest vertical margin (m) of the cruising path over anything within LATERAL_M of it."""
    from flights.spec import parse_spec
    from mission import route_from_spec

    spec = parse_spec(yaml.safe_dump({"mission": _mission(route_items)}))
    path = np.asarray(route_from_spec(spec.mission).path_ned())
    samples = []
    for a, b in zip(path, path[1:]):
        n = max(2, int(np.linalg.norm(b[:2] - a[:2]) / 2) + 1)
        for t in np.linspace(0.0, 1.0, n):
            p = a + (b - a) * t
            samples.append((p[1], p[0], -p[2]))
    s = np.array(samples)
    s = s[s[:, 2] >= 0.9 * min(it["alt"] for it in route_items)]  # cruising only: not the take-off or landing legs
    s = s[np.hypot(s[:, 0], s[:, 1]) > 30.0]  # nor the climb out of / descent into the home park
    offsets = [(dx, dy) for dx in (-LATERAL_M, 0, LATERAL_M) for dy in (-LATERAL_M, 0, LATERAL_M)]
    origins = np.concatenate([np.c_[s[:, :2] + o, np.full(len(s), 1000.0)] for o in offsets])
    loc, ray, _ = mesh.ray.intersects_location(origins, np.tile([0.0, 0.0, -1.0], (len(origins), 1)), multiple_hits=False)  # fmt: skip
    ground = np.zeros(len(origins))
    ground[ray] = loc[:, 2]
    return float(np.min(np.tile(s[:, 2], len(offsets)) - ground))


def lift_to_clear(route_items: list[dict], world: int) -> list[dict]:
    """Raise the route's altitude in 5 m steps until it clears the world's buildings by CLEARANCE_M."""
    from sim.city import build_city

    mesh = build_city(world).to_trimesh()
    items = [dict(it) for it in route_items]
    while _lowest_margin(items, mesh) < CLEARANCE_M:
        if items[0]["alt"] + 5 > MAX_ALT_M:
            raise UserError(f"world {world}: no altitude up to {MAX_ALT_M} m clears the route {items[0]['type']}")
        for it in items:
            it["alt"] = round(it["alt"] + 5.0, 1)
    return items


def flight_spec(world: int, flight: dict, out_dir: Path) -> dict:
    """A complete flight spec (as a dict) for one planned flight."""
    return {
        "name": f"train-{flight['name']}",
        "mission": _mission(flight["route"]),
        "vehicle": {
            "sim": {"speed": 50, "lockstep": True, "seed": flight["seed"], "world_seed": world, "wind": flight["wind"]}
        },  # fmt: skip
        "camera": {**CAMERA, "mount": {"x": 0.15, "y": 0.0, "z": 0.05, "pitch_deg": flight["pitch_deg"]}},
        "perception": {"models": []},
        "record": {"out": str(out_dir)},
    }


def plan(out: Path, worlds=TRAIN_WORLDS, heldout: bool = True) -> list[tuple[Path, Path]]:
    """Write every flight's spec under ``out/<split>/<name>/spec.yaml``; returns (spec, record folder) pairs."""
    jobs = []
    todo = ([(HELDOUT_WORLD, True)] if heldout else []) + [(w, False) for w in worlds]  # validation data first
    for world, is_heldout in todo:
        split = "heldout" if is_heldout else "train"
        for f in flights_for(world, heldout=is_heldout):
            f = {**f, "route": lift_to_clear(f["route"], world)}
            folder = out / split / f["name"]
            folder.mkdir(parents=True, exist_ok=True)
            spec_path = folder / "spec.yaml"
            spec_path.write_text(yaml.safe_dump(flight_spec(world, f, folder), sort_keys=False))
            jobs.append((spec_path, folder))
    return jobs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m flights.training_data", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="data/sim", help="where the specs and records go (default data/sim)")
    ap.add_argument("--worlds", default=",".join(map(str, TRAIN_WORLDS)), help="training world seeds, comma-separated")
    ap.add_argument("--no-heldout", action="store_true", help=f"skip the held-out world {HELDOUT_WORLD}")
    ap.add_argument("--plan-only", action="store_true", help="write the specs, fly nothing")
    ap.add_argument("--ray", action="store_true", help="fly them as a fleet on Ray (flights.fleet), on this machine")
    ap.add_argument("--address", metavar="ADDR", help="... or on the Ray cluster at ADDR (implies --ray)")
    args = ap.parse_args(argv)
    worlds = tuple(int(w) for w in args.worlds.split(",") if w)
    if HELDOUT_WORLD in worlds:
        raise SystemExit(f"world {HELDOUT_WORLD} is the held-out world; it cannot be a training world")
    jobs = plan(Path(args.out), worlds, heldout=not args.no_heldout)
    if (args.ray or args.address) and not args.plan_only:
        return _fly_on_ray(jobs, args.address)
    for spec_path, folder in jobs:
        if (folder / "record.mcap").exists():
            print(f"{folder}: already flown")
            continue
        print(f"{spec_path}", flush=True)
        if args.plan_only:
            continue
        shutil.rmtree(folder / "partial", ignore_errors=True)  # what an interrupted run left
        cmd = [sys.executable, "-m", "flights.cli", "fly", str(spec_path), "--sim", "--models", "none", "--lockstep",
               "--out", str(folder / "partial")]  # fmt: skip
        subprocess.run(cmd, check=True)
        (folder / "partial" / "record.mcap").rename(folder / "record.mcap")  # complete records only: resumable
    return 0


def _fly_on_ray(jobs: list[tuple[Path, Path]], address: str | None) -> int:
    """Every planned flight as one task of a batch per split (flights.fleet), skipping those already flown."""
    from flights.fleet import FlightJob, Sweep, run_batch
    from flights.fleet.sweep import flight_key

    failed = 0
    for split in sorted({folder.parent for _, folder in jobs}):
        todo = [FlightJob(flight_key({"flight": folder.name}), folder.name, {"flight": folder.name},
                          spec_path.read_text(), {"models": [], "lockstep": True, "cpus": 2.0})
                for spec_path, folder in jobs if folder.parent == split]  # fmt: skip
        results = run_batch(Sweep(f"training-data-{split.name}", __name__, todo), split, address, resume=True)
        failed += sum(r.status == "failed" for r in results)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
