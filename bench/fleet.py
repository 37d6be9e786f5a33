"""Benchmark of fleets on Ray: the engine's overhead per task, and the speedup from one node to two.

The tasks are replays of short records (``--tasks`` synthetic records of
``--frames`` frames at 320x96, one model, one thread each: the replay fan-out of
``uavdepth replay DIR``), run on a :class:`flights.fleet.local_cluster.LocalCluster`
of nodes with one CPU each:

* ``task_s`` — the mean time inside a task (model load, decode, inference, write);
* ``overhead_per_task_s`` — on one node (tasks one after another):
  (wall time of the batch − the sum of the tasks' own times) / tasks: scheduling,
  argument and result transfer, worker start-up; ``overhead_fraction`` is it over
  ``task_s`` (target < 0.05);
* ``scaling_1_to_2_nodes`` — the batch's wall time on one node over its wall time
  once a second node has joined (2.0 would be perfect).  On this 2-core machine the
  two "nodes" share the two cores with each other and with the driver, so this
  measures the engine's scheduling across nodes, not more hardware: docs/fleet.md.

Run: ``.venv/bin/python bench/fleet.py [--tasks 8] [--frames 60]``; the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

MODEL = "rtsmono-xs"


def _batch(address: str, records: list[Path]) -> tuple[float, list[float], set[str]]:
    """Replay every record on the cluster at ``address``; (wall s, each task's own s, node IDs used)."""
    import ray

    from flights.fleet import fanout
    from flights.replay import default_output

    for r in records:
        default_output(r).unlink(missing_ok=True)
    ray.init(address=address, log_to_driver=False, configure_logging=False)
    try:
        task = ray.remote(fanout._replay_task).options(num_cpus=1)
        t0 = time.perf_counter()
        out = ray.get([task.remote(str(r), [MODEL], {"threads": 1}) for r in records])
        wall = time.perf_counter() - t0
    finally:
        ray.shutdown()
    return wall, [o["task_s"] for o in out], {o["node_id"] for o in out}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", type=int, default=8)
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    from flights.fleet.local_cluster import LocalCluster
    from flights.synthetic import write_synthetic_record

    with tempfile.TemporaryDirectory(prefix="uavdepth-bench-fleet-") as tmp:
        records = [write_synthetic_record(Path(tmp) / f"f{i}" / "record.mcap", n_frames=args.frames, size=(320, 96))
                   for i in range(args.tasks)]  # fmt: skip
        with LocalCluster(cpus_per_node=1, log_dir=tmp) as cluster:
            _batch(cluster.address, records[:1])  # warm: the model files in the page cache, a worker started
            wall_1, tasks_1, nodes_1 = _batch(cluster.address, records)
            cluster.add_node()
            _batch(cluster.address, records[:2])
            wall_2, tasks_2, nodes_2 = _batch(cluster.address, records)
    task_s = sum(tasks_1) / len(tasks_1)
    overhead = (wall_1 - sum(tasks_1)) / len(tasks_1)
    result = {
        "tasks": args.tasks,
        "frames_per_task": args.frames,
        "task_s": round(task_s, 3),
        "overhead_per_task_s": round(overhead, 4),
        "overhead_fraction": round(overhead / task_s, 4),
        "wall_1_node_s": round(wall_1, 2),
        "wall_2_nodes_s": round(wall_2, 2),
        "task_s_on_2_nodes": round(sum(tasks_2) / len(tasks_2), 3),
        "nodes_used": [len(nodes_1), len(nodes_2)],
        "scaling_1_to_2_nodes": round(wall_1 / wall_2, 3),
        "cpus": os.cpu_count(),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
