"""How fast the simulated vehicle runs: dynamics + control + MAVLink, no camera, on one core.

Flies the in-process :class:`sim.Simulator` unpaced (``tick()`` back to back,
no wall-clock pacing) through a takeoff, a hover and an 8 m/s leg with both
MAVLink links streaming at their default rates to bound (unread) UDP sockets
on loopback, and times every 4 ms tick.

Prints one JSON object on its last line:
``{"real_time_factor": sim seconds per wall second, "step_us_p50": ..., "step_us_p99": ..., ...}``.
The target is real_time_factor >= 50.  ``real_time_factor_cpu`` divides
by this process's CPU time instead of wall time: on a shared machine it is
what the code costs, free of the time other processes took the core away;
``real_time_factor_median_ticks`` builds the rate from the median cost of an
ordinary tick and of a 50 Hz tick, which preemption hardly moves;
``load_average_1min`` says how shared the machine was.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from flights.common.frames import ned_to_geodetic  # noqa: E402
from sim.simulator import DIVIDER, TICK_HZ, SimConfig, Simulator  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="sim seconds to time (default 60)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core, as the target says
    sinks = []
    for _ in range(2):  # bound receivers, so sendto() does the real work of a delivered datagram
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        sinks.append(s)
    cfg = SimConfig(api_port=sinks[0].getsockname()[1], gcs_port=sinks[1].getsockname()[1])
    sim = Simulator(cfg)
    ap_ = sim.autopilot
    sim.run_for(2.0)
    ap_.params.set("MIS_TAKEOFF_ALT", 10.0)
    ap_.arm()
    ap_.takeoff()
    sim.run_for(8.0)
    lat, lon, _ = ned_to_geodetic(150.0, 0.0, -10.0, cfg.home)
    ap_.reposition(float(lat), float(lon), cfg.home.alt + 10.0, 8.0, float("nan"))
    n = int(args.seconds * TICK_HZ)
    times = np.empty(n)
    sent0 = sum(lk.sent for lk in sim.endpoint.links)
    first_tick = sim._ticks
    clock = time.perf_counter_ns
    cpu0 = time.process_time()
    wall0 = clock()
    for i in range(n):
        t = clock()
        sim.tick()
        times[i] = clock() - t
    wall = (clock() - wall0) * 1e-9
    cpu = time.process_time() - cpu0
    sent = sum(lk.sent for lk in sim.endpoint.links) - sent0
    sim.stop()
    for s in sinks:
        s.close()
    # median cost of an ordinary tick and of a 50 Hz tick (estimator fusion, autopilot, MAVLink): robust to
    # the preemptions a shared machine inflicts on the wall-clock figures
    slow = np.zeros(n, dtype=bool)
    slow[(np.arange(n) + first_tick) % DIVIDER == 0] = True
    p50_fast, p50_slow = float(np.median(times[~slow])), float(np.median(times[slow]))
    typical_s = ((DIVIDER - 1) * p50_fast + p50_slow) / DIVIDER * 1e-9
    result = {
        "real_time_factor": round(args.seconds / wall, 1),
        "real_time_factor_median_ticks": round(1.0 / (typical_s * TICK_HZ), 1),
        "tick_us_p50_ordinary": round(p50_fast / 1000, 1),
        "tick_us_p50_50hz": round(p50_slow / 1000, 1),
        "real_time_factor_cpu": round(args.seconds / cpu, 1),
        "step_us_p50": round(float(np.percentile(times, 50)) / 1000, 1),
        "step_us_p99": round(float(np.percentile(times, 99)) / 1000, 1),
        "step_us_mean": round(float(times.mean()) / 1000, 1),
        "tick_hz": TICK_HZ,
        "sim_seconds": args.seconds,
        "mavlink_msgs_per_sim_s": round(sent / args.seconds, 1),
        "target_real_time_factor": 50,
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
