"""The held-out evaluation set of the shipped models: world 7 rendered at fixed camera poses.

Two flights of the same spec are never quite the same flight (the autopilot's
commands arrive on the wall clock, so frames fall at other places along the
route), so numbers measured on one flown record do not reproduce on the next.
The shipped models' held-out numbers are measured instead on frames the sim's
renderer draws at a fixed list of camera poses, taken once from the held-out
flights of :mod:`flights.training_data` (every 5th frame at least 10 m above
home). The list ships in ``flights/specs/heldout_poses.json``; rendering it is
deterministic, so ``uavdepth eval`` on the rendered record reproduces the cards.

``python -m flights.heldout --from data/sim/heldout`` writes the pose list;
``python -m flights.heldout --render OUT.mcap`` renders it into a record with
frames (JPEG, as flights record them), intrinsics and truth depth and pose; the
truth is stored as ``32FC1`` (12 mantissa bits, 0.012 %), the format the cards'
numbers were measured on, not the flights' default log16 (0.095 %).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from flights.common import frames as fr
from flights.common.types import Intrinsics

POSES_FILE = Path(__file__).parent / "specs" / "heldout_poses.json"
EVERY, MIN_HEIGHT_M = 5, 10.0


def poses_from_records(records: list[Path], every: int = EVERY, min_height: float = MIN_HEIGHT_M) -> dict:
    """Camera poses (NED at home, q NED<-optical) of every ``every``-th frame flown at least ``min_height`` up."""
    from flights.record import RecordReader
    from flights.training_data import HELDOUT_WORLD

    poses, intr = [], None
    for path in records:
        reader = RecordReader(path)
        intr, mount = reader.camera()
        for f in reader.frames(models=[], every=every, truth=False):
            pose = f.truth_pose or f.pose
            if pose is None or -float(pose[0][2]) < min_height:
                continue
            p, q = fr.camera_pose_ned(pose[0], pose[1], mount)
            poses.append([round(float(v), 6) for v in (*p, *q)])
    return {
        "world_seed": HELDOUT_WORLD,
        "camera": {"width": intr.width, "height": intr.height, "fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy},
        "source": f"every {every}th frame at least {min_height:g} m above home of {', '.join(p.parent.name for p in records)}",
        "poses": poses,
    }  # fmt: skip


def render_record(out: str | Path, doc: dict | None = None) -> Path:
    """Render the pose list (default: the shipped one) into a record with truth; returns its path."""
    from flights.record import TOPIC_TRUTH_POSE, RecordWriter
    from sim.city import build_city
    from sim.render import Renderer

    doc = doc or json.loads(POSES_FILE.read_text())
    c = doc["camera"]
    intr = Intrinsics(c["width"], c["height"], c["fx"], c["fy"], c["cx"], c["cy"])
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with Renderer(build_city(doc["world_seed"]), intr.width, intr.height) as r, RecordWriter(out, block_when_full=True, depth_codec="32FC1") as rec:  # fmt: skip
        rec.write_metadata("heldout", {"source": doc["source"], "world_seed": str(doc["world_seed"])})
        for i, row in enumerate(doc["poses"]):
            t = 1_000_000_000 + i * 200_000_000  # 5 Hz, like the flights
            p, q = np.array(row[:3]), np.array(row[3:])
            rgb, depth = r.render(intr.K, (p, q))
            rec.log_image(t, rgb)
            rec.log_calibration(t, intr)
            rec.log_truth_depth(t, depth)
            rec.log_pose(t, p, q, topic=TOPIC_TRUTH_POSE)  # the camera's pose: the frames have no vehicle
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m flights.heldout", description=__doc__.split("\n")[0])
    ap.add_argument("--from", dest="source", help="folder of held-out flight records: write the pose list from them")
    ap.add_argument("--render", metavar="OUT", help="render the shipped pose list into the record OUT")
    args = ap.parse_args(argv)
    if args.source:
        doc = poses_from_records(sorted(Path(args.source).rglob("record.mcap")))
        POSES_FILE.write_text(json.dumps(doc, indent=None, separators=(",", ":")) + "\n")
        print(f"{POSES_FILE}: {len(doc['poses'])} poses of world {doc['world_seed']}")
    if args.render:
        print(f"rendered {render_record(args.render)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
