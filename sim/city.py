"""The procedural city: :func:`build_city` lays out a ~1 x 1 km city deterministically from a seed.

A road grid (2- and 4-lane roads with markings and zebra crossings at the
intersections), blocks with raised sidewalks and kerbs, buildings of varied
footprint and height with facade textures (whole bays and floors on every
wall), flat roofs with rooftop housings or tiled gable roofs, parked and
standing cars, street and park trees, parks with paths, plazas and parking
lots, and farmland around the city out to 4 km.  Home (the ENU origin) sits in
an open park so a vehicle can take off there.  Ground surfaces partition the
plane (nothing is coplanar-overlapping), so there is no z-fighting.

This module is the layout; the buildings, cars and trees it places are made
in :mod:`sim.city_parts`.
"""

from __future__ import annotations

import numpy as np

from flights.common.frames import GeoPoint
from sim.city_parts import CAR_COLOURS, LEAF_TINTS, add_building, car_template, crown_template, trunk_template
from sim.world import DEFAULT_HOME, World, WorldBuilder
from sim.world_textures import LAYER, road_width, texture_layers

KERB_H = 0.15
SIDEWALK_W = 3.5
OUTER_GROUND_M = 4000.0  # farmland reaches this far from home


def _road_positions(rng, half: float, park_half: float) -> tuple[list[float], list[int]]:
    """Road centrelines on one axis, going out from the home park in both directions, and their lane counts."""
    centres, lanes = [], []
    for sign in (1, -1):
        edge = park_half  # where the last block ended
        k = 0
        while True:
            n_lanes = 4 if k % 3 == 0 else 2
            w = road_width(n_lanes)
            c = edge + w / 2
            if c > half - 20:
                break
            centres.append(sign * c)
            lanes.append(n_lanes)
            edge = c + w / 2 + rng.uniform(60.0, 115.0)
            k += 1
    order = np.argsort(centres)
    return [centres[i] for i in order], [lanes[i] for i in order]


def _intervals(centres, lanes, half):
    """Alternating ('block', a, b) and ('road', a, b, lanes) intervals covering [-half, half]."""
    out, pos = [], -half
    for c, n in zip(centres, lanes):
        w = road_width(n)
        out.append(("block", pos, c - w / 2))
        out.append(("road", c - w / 2, c + w / 2, n))
        pos = c + w / 2
    out.append(("block", pos, half))
    return out


class _City:
    """State while laying out one city (kept in one object so the steps stay short)."""

    def __init__(self, seed: int, size_m: float):
        self.seed = seed
        self.rng = np.random.default_rng([seed & 0xFFFFFFFF, 0xC17])
        self.half = size_m / 2
        self.b = WorldBuilder()
        self.cars: list[tuple[float, float, float, tuple]] = []  # x, y, yaw, colour
        self.trees: list[tuple[float, float, float]] = []  # x, y, size
        self.buildings = 0

    # -- ground ---------------------------------------------------------------

    def ground(self, xs, ys):
        b = self.b
        for ix in xs:
            for iy in ys:
                if ix[0] == "road" and iy[0] == "road":
                    b.add_quad(
                        [(ix[1], iy[1], 0), (ix[2], iy[1], 0), (ix[2], iy[2], 0), (ix[1], iy[2], 0)],
                        [(0, 1), (1, 1), (1, 0), (0, 0)],
                        LAYER["crossing"],
                        facing=(0, 0, 1),
                    )
                elif ix[0] == "road":  # a north-south road: u along y, v across x
                    self.road(ix[1], ix[2], iy[1], iy[2], ix[3], along_y=True)
                elif iy[0] == "road":
                    self.road(iy[1], iy[2], ix[1], ix[2], iy[3], along_y=False)
                else:
                    self.block(ix[1], ix[2], iy[1], iy[2])
        # farmland around the city, as four rectangles that do not overlap it
        h, o = self.half, OUTER_GROUND_M
        tile = (320.0, 320.0)
        for x0, y0, x1, y1 in ((-o, -o, o, -h), (-o, h, o, o), (-o, -h, -h, h), (h, -h, o, h)):
            b.add_rect(x0, y0, x1, y1, 0.0, LAYER["field"], tile, tint=(1.0, 1.0, 1.0))

    def road(self, a, c, s0, s1, lanes, along_y):
        """A road segment: across-road extent [a, c], along-road extent [s0, s1]."""
        layer = LAYER["road4" if lanes == 4 else "road2"]
        u0, u1 = s0 / 12.0, s1 / 12.0
        if along_y:
            corners = [(a, s0, 0), (c, s0, 0), (c, s1, 0), (a, s1, 0)]
            uvs = [(u0, 0), (u0, 1), (u1, 1), (u1, 0)]
        else:
            corners = [(s0, a, 0), (s1, a, 0), (s1, c, 0), (s0, c, 0)]
            uvs = [(u0, 1), (u1, 1), (u1, 0), (u0, 0)]
        self.b.add_quad(corners, uvs, layer, facing=(0, 0, 1))
        # parked cars in the parking strips, and a few standing in the lanes
        r = self.rng
        length = s1 - s0
        for side in (0, 1):
            off = a + 1.1 if side == 0 else c - 1.1
            s = s0 + 7 + r.uniform(0, 3)
            while s < s1 - 7:
                if r.random() < 0.45:
                    yaw = (np.pi / 2 if along_y else 0.0) + (np.pi if side == 0 else 0.0) * (1 if along_y else -1)
                    yaw += r.normal(0, 0.03)
                    x, y = (off, s) if along_y else (s, off)
                    self.cars.append((x, y, yaw, CAR_COLOURS[r.integers(len(CAR_COLOURS))]))
                s += r.uniform(5.6, 7.0)
        for _ in range(r.poisson(length / 120)):
            lane = r.integers(lanes)
            off = a + 2.2 + 3.5 * (lane + 0.5)
            s = r.uniform(s0 + 10, max(s0 + 10.5, s1 - 10))
            heading = np.pi / 2 if along_y else 0.0
            if lane < lanes // 2:
                heading += np.pi
            x, y = (off, s) if along_y else (s, off)
            self.cars.append((x, y, heading, CAR_COLOURS[r.integers(len(CAR_COLOURS))]))

    def block(self, x0, x1, y0, y1):
        b, r = self.b, self.rng
        if x1 - x0 < 2 * SIDEWALK_W + 4 or y1 - y0 < 2 * SIDEWALK_W + 4:
            b.add_rect(x0, y0, x1, y1, 0.0, LAYER["grass"], (8, 8))
            return
        z, sw = KERB_H, SIDEWALK_W
        # sidewalk ring (four non-overlapping strips) and the kerb faces
        for rx0, ry0, rx1, ry1 in (
            (x0, y0, x1, y0 + sw),
            (x0, y1 - sw, x1, y1),
            (x0, y0 + sw, x0 + sw, y1 - sw),
            (x1 - sw, y0 + sw, x1, y1 - sw),
        ):
            b.add_rect(rx0, ry0, rx1, ry1, z, LAYER["sidewalk"], (4, 4))
        for a, c in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
            length = float(np.hypot(c[0] - a[0], c[1] - a[1]))
            b.add_wall(a, c, 0.0, z, LAYER["curb"], length / 2, z / 2)
        # street trees along the sidewalk, 1 m in from the kerb
        for side in range(4):
            if r.random() < 0.35:
                continue
            spacing = r.uniform(9, 14)
            if side < 2:
                y = y0 + 1.2 if side == 0 else y1 - 1.2
                pts = [(x, y) for x in np.arange(x0 + 6, x1 - 6, spacing)]
            else:
                x = x0 + 1.2 if side == 2 else x1 - 1.2
                pts = [(x, y) for y in np.arange(y0 + 6, y1 - 6, spacing)]
            size = r.uniform(0.7, 1.1)
            self.trees += [(px, py, size * r.uniform(0.85, 1.15)) for px, py in pts if r.random() < 0.85]
        lx0, lx1, ly0, ly1 = x0 + sw, x1 - sw, y0 + sw, y1 - sw
        home_block = lx0 < 0 < lx1 and ly0 < 0 < ly1
        central = np.hypot((x0 + x1) / 2, (y0 + y1) / 2) < 0.5 * self.half
        p = [0.88, 0.05, 0.03, 0.04] if central else [0.74, 0.14, 0.03, 0.09]
        kind = "park" if home_block else str(r.choice(["buildings", "park", "plaza", "parking"], p=p))
        getattr(self, f"lot_{kind}")(lx0, lx1, ly0, ly1, z, home_block)

    # -- lots -----------------------------------------------------------------

    def lot_park(self, x0, x1, y0, y1, z, home_block=False):
        b, r = self.b, self.rng
        pw = 3.0
        cx = (x0 + x1) / 2 + (0 if home_block else r.uniform(-0.2, 0.2) * (x1 - x0))
        cy = (y0 + y1) / 2 + (0 if home_block else r.uniform(-0.2, 0.2) * (y1 - y0))
        xs = [(x0, cx - pw / 2), (cx - pw / 2, cx + pw / 2), (cx + pw / 2, x1)]
        ys = [(y0, cy - pw / 2), (cy - pw / 2, cy + pw / 2), (cy + pw / 2, y1)]
        for i, (ax, bx) in enumerate(xs):
            for j, (ay, by) in enumerate(ys):
                path = i == 1 or j == 1
                b.add_rect(ax, ay, bx, by, z, LAYER["dirt" if path else "grass"], (4, 4) if path else (8, 8))
                if path or bx - ax < 5 or by - ay < 5:
                    continue
                area = (bx - ax) * (by - ay)
                for _ in range(r.poisson(area / 220)):
                    tx, ty = r.uniform(ax + 2, bx - 2), r.uniform(ay + 2, by - 2)
                    if home_block and np.hypot(tx, ty) < 18:  # keep the take-off spot clear
                        continue
                    self.trees.append((tx, ty, r.uniform(0.8, 1.5)))

    def lot_plaza(self, x0, x1, y0, y1, z, home_block=False):
        r = self.rng
        self.b.add_rect(x0, y0, x1, y1, z, LAYER["plaza"], (8, 8))
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        s = r.uniform(2, 4)
        self.b.add_box(
            cx - s, cy - s, z, cx + s, cy + s, z + r.uniform(1, 6), LAYER["curb"], LAYER["roof_flat"], tile=2.0
        )
        for _ in range(r.poisson((x1 - x0) * (y1 - y0) / 500)):
            tx, ty = r.uniform(x0 + 2, x1 - 2), r.uniform(y0 + 2, y1 - 2)
            if abs(tx - cx) > s + 3 or abs(ty - cy) > s + 3:
                self.trees.append((tx, ty, r.uniform(0.7, 1.1)))

    def lot_parking(self, x0, x1, y0, y1, z, home_block=False):
        r = self.rng
        # rows of bays: texture tile = 10 m x 10.8 m (two rows of 2.5 m bays, 5.4 m deep)
        self.b.add_rect(x0, y0, x1, y1, z, LAYER["parking"], (10.0, 10.8), uv_origin=(x0, y1))
        for row_y in np.arange(y1 - 2.7, y0 + 2.5, -10.8):
            for off in (0.0, -5.4):
                for bx in np.arange(x0 + 1.25, x1 - 1.25, 2.5):
                    if r.random() < 0.6:
                        yaw = np.pi / 2 + (np.pi if r.random() < 0.5 else 0) + r.normal(0, 0.04)
                        self.cars.append((bx, row_y + off, yaw, CAR_COLOURS[r.integers(len(CAR_COLOURS))]))

    def lot_buildings(self, x0, x1, y0, y1, z, home_block=False):
        r = self.rng
        dist = np.hypot((x0 + x1) / 2, (y0 + y1) / 2)
        downtown = float(np.exp(-((dist / (0.45 * self.half)) ** 2)))
        self.b.add_rect(x0, y0, x1, y1, z, LAYER["plaza" if downtown > 0.4 else "grass"], (8, 8))
        max_parcel = r.uniform(18, 40) * (1.3 if downtown > 0.5 else 1.0)
        for px0, px1, py0, py1 in _split(r, x0, x1, y0, y1, max_parcel):
            tree = add_building(self.b, r, px0, px1, py0, py1, z, downtown, dist)
            if tree is None:
                self.buildings += 1
            else:
                self.trees.append(tree)

    # -- instanced things -----------------------------------------------------

    def place_instances(self):
        r = self.rng
        if self.cars:
            c = np.array([(x, y, 0.0) for x, y, _, _ in self.cars])
            # cars on parking lots and roads stand on their surface; lots are kerb-high
            on_lot = np.array([self._on_raised(x, y) for x, y, _, _ in self.cars])
            c[on_lot, 2] = KERB_H
            yaws = np.array([yaw for _, _, yaw, _ in self.cars])
            sizes = r.uniform(0.9, 1.1, (len(c), 1)) * np.array([[1.0, 1.0, 1.0]])
            sizes[:, 2] *= r.uniform(0.95, 1.25, len(c))  # some vans/SUVs
            self.b.add_instances(car_template(), c, yaws, sizes, np.array([col for *_, col in self.cars]))
        if self.trees:
            t = np.array(self.trees)
            base = np.c_[
                t[:, 0], t[:, 1], np.array([KERB_H if self._on_raised(x, y) else 0.0 for x, y, _ in self.trees])
            ]
            size = t[:, 2]
            m = len(t)
            trunk_h = 2.2 * size * r.uniform(0.8, 1.2, m)
            trunk_r = 0.18 * size
            crown = 2.6 * size * r.uniform(0.8, 1.2, m)
            stretch = r.uniform(0.9, 1.5, m)
            self.b.add_instances(
                trunk_template(),
                base,
                r.uniform(0, 2 * np.pi, m),
                np.c_[trunk_r, trunk_r, trunk_h + 0.5 * crown],
                np.ones((m, 3)),
            )
            centre = base + np.c_[np.zeros(m), np.zeros(m), trunk_h + crown * stretch * 0.85]
            tints = np.array(LEAF_TINTS)[r.integers(len(LEAF_TINTS), size=m)] * r.uniform(0.85, 1.1, (m, 1))
            self.b.add_instances(
                crown_template(r),
                centre,
                r.uniform(0, 2 * np.pi, m),
                np.c_[crown, crown, crown * stretch],
                tints,
                world_uv=3.0,
            )

    def _on_raised(self, x, y) -> bool:
        """Whether (x, y) is on a block (kerb height) rather than a road: roads are where cars were placed in lanes."""
        return any(a <= x <= b for a, b in self._block_x) and any(a <= y <= b for a, b in self._block_y)


def _split(rng, x0, x1, y0, y1, max_size, depth=0):
    """Recursively split a lot into parcels no longer than ``max_size`` on either side."""
    w, d = x1 - x0, y1 - y0
    if (w <= max_size and d <= max_size) or depth > 8:
        return [(x0, x1, y0, y1)]
    f = rng.uniform(0.35, 0.65)
    if w >= d:
        xm = x0 + f * w
        return _split(rng, x0, xm, y0, y1, max_size, depth + 1) + _split(rng, xm, x1, y0, y1, max_size, depth + 1)
    ym = y0 + f * d
    return _split(rng, x0, x1, y0, ym, max_size, depth + 1) + _split(rng, x0, x1, ym, y1, max_size, depth + 1)


_CITY_CACHE: dict[tuple, World] = {}


def build_city(seed: int, size_m: float = 1000.0, home: GeoPoint = DEFAULT_HOME) -> World:
    """A procedural city of ``size_m`` x ``size_m`` centred on ``home``; the same seed gives the same World.

    The last few cities are kept in memory (their arrays are read-only), since
    a process often asks for the same one again (a camera, a render, a check).
    """
    key = (int(seed), float(size_m), home)
    if key not in _CITY_CACHE:
        world = _build_city(int(seed), float(size_m), home)
        for a in (world.vertices, world.indices, world.chunks, world.chunk_bounds, world.chunk_detail):
            a.setflags(write=False)
        while len(_CITY_CACHE) >= 3:
            _CITY_CACHE.pop(next(iter(_CITY_CACHE)))
        _CITY_CACHE[key] = world
    return _CITY_CACHE[key]


def _build_city(seed: int, size_m: float, home: GeoPoint) -> World:
    if not 100.0 <= size_m <= 5000.0:
        raise ValueError(f"city size {size_m} m is outside 100..5000 m")
    city = _City(seed, size_m)
    park_half = city.rng.uniform(38.0, 50.0)
    xc, xl = _road_positions(city.rng, city.half, park_half)
    yc, yl = _road_positions(city.rng, city.half, park_half)
    xs, ys = _intervals(xc, xl, city.half), _intervals(yc, yl, city.half)
    city._block_x = [(i[1], i[2]) for i in xs if i[0] == "block"]
    city._block_y = [(i[1], i[2]) for i in ys if i[0] == "block"]
    city.ground(xs, ys)
    city.place_instances()
    info = {
        "buildings": city.buildings,
        "cars": len(city.cars),
        "trees": len(city.trees),
        "roads_ns": len(xc),
        "roads_ew": len(yc),
        # road centre lines (m east of home for north-south roads, m north for east-west ones), for route planners
        "road_centres_east_m": [round(float(c), 2) for c in xc],
        "road_centres_north_m": [round(float(c), 2) for c in yc],
    }
    return city.b.build(texture_layers(seed), home, seed, size_m, info=info)
