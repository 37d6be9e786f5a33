"""Make docs/contact_sheet.png: six views of the sim camera along a flight over the procedural city.

Each tile is what the default sim camera (480 x 270, 90 deg hfov, pitched
down 15 deg) renders: RGB on the left, colourised truth depth on the right
(inverse depth in magma, near bright, far dark, black sky: flights.common.depth_colours).  The flight is the
demo spec's loop over city seed 7 at 30-40 m, with two extra views lower
down and looking steeply down.

    .venv/bin/python docs/contact_sheet.py [--seed 7] [--out docs/contact_sheet.png]
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from flights.common.depth_colours import colourize_depth, depth_legend
from flights.common.frames import quat_from_euler
from sim.camera import SimCamera
from sim.city import build_city

NEAR_M, FAR_M = 12.0, 300.0  # one depth colour scale for every tile (inverse depth: most colours go to the near range)

# (t s, north m, east m, down m, yaw deg, extra pitch deg) along the demo loop
VIEWS = [
    (0.0, 0.0, 0.0, -30.0, 0.0, 0.0),
    (20.0, 150.0, -15.0, -50.0, 10.0, -10.0),
    (35.0, 250.0, 80.0, -33.0, 90.0, 0.0),
    (55.0, 200.0, 200.0, -35.0, 180.0, -25.0),
    (75.0, 40.0, 200.0, -40.0, 200.0, 0.0),
    (95.0, -50.0, 60.0, -12.0, 280.0, 5.0),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", default="docs/contact_sheet.png")
    args = ap.parse_args()
    world = build_city(args.seed)
    cam = SimCamera(world)
    tiles = []
    try:
        for t, n, e, d, yaw, pitch in VIEWS:
            q = quat_from_euler(0.0, np.deg2rad(pitch), np.deg2rad(yaw))  # body pitch adds to the mount's -15
            f = cam.capture(int(t * 1e9), np.array([n, e, d]), q)
            colour, _, _ = colourize_depth(f.truth_depth, NEAR_M, FAR_M)
            tile = np.concatenate([f.image, colour], axis=1).copy()
            label = f"t={t:.0f}s N{n:.0f} E{e:.0f} alt {-d:.0f}m yaw {yaw:.0f} pitch {pitch - 15:.0f}"
            (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.42, 1)
            tile[: th + 10, : tw + 10] //= 3  # a dark band behind the label
            cv2.putText(tile, label, (5, th + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(tile)
    finally:
        cam.close()
    rows = [np.concatenate(tiles[i : i + 2], axis=1) for i in range(0, len(tiles), 2)]
    legend = np.concatenate([np.zeros((22, 480, 3), np.uint8), depth_legend(480, NEAR_M, FAR_M)] * 2, axis=1)
    sheet = np.concatenate([*rows, legend], axis=0)
    cv2.imwrite(args.out, sheet[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.out}: {sheet.shape[1]}x{sheet.shape[0]}, city seed {args.seed}, {world.triangles} triangles")


if __name__ == "__main__":
    main()
