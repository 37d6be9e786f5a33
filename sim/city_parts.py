"""What the procedural city is built of: buildings (facades, flat and gable roofs), and the car and tree meshes.

:func:`add_building` puts one building on a parcel.  Cars and trees are
instanced: :func:`car_template`, :func:`trunk_template` and
:func:`crown_template` are the small meshes that
:meth:`sim.world.WorldBuilder.add_instances` copies thousands of times.
The layout that places them all is :mod:`sim.city`.
"""

from __future__ import annotations

import numpy as np

from sim.world import InstanceTemplate, WorldBuilder
from sim.world_textures import LAYER

FLOOR_H = 3.2  # storey height, metres

FACADE_TINTS = {
    "facade_glass": [(0.95, 1.0, 1.05), (0.85, 0.95, 1.0), (1.0, 1.0, 1.0), (0.9, 0.92, 0.85)],
    "facade_brick": [(1.0, 1.0, 1.0), (0.85, 0.8, 0.75), (1.1, 0.95, 0.85), (0.75, 0.65, 0.6)],
    "facade_plaster": [
        (1.0, 0.97, 0.9),
        (1.0, 0.92, 0.8),
        (0.92, 0.95, 1.0),
        (1.0, 0.88, 0.78),
        (0.9, 0.95, 0.88),
        (1.05, 1.0, 1.0),
    ],
    "facade_strip": [(1.0, 1.0, 1.0), (0.9, 0.88, 0.85), (0.8, 0.85, 0.9)],
}
FACADE_BAY_M = {"facade_glass": 3.0, "facade_brick": 3.6, "facade_plaster": 3.8, "facade_strip": 4.0}
CAR_COLOURS = [
    (0.95, 0.95, 0.95),
    (0.12, 0.12, 0.13),
    (0.55, 0.56, 0.58),
    (0.7, 0.72, 0.75),
    (0.6, 0.08, 0.07),
    (0.1, 0.2, 0.45),
    (0.15, 0.3, 0.2),
    (0.8, 0.7, 0.3),
    (0.35, 0.22, 0.15),
]
LEAF_TINTS = [(1.0, 1.0, 1.0), (0.85, 1.0, 0.8), (1.1, 1.0, 0.75), (0.8, 0.9, 0.9), (1.15, 0.95, 0.7)]


# -- buildings ----------------------------------------------------------------


def add_building(b: WorldBuilder, r, x0, x1, y0, y1, z, downtown, dist) -> tuple[float, float, float] | None:
    """A building on the parcel [x0, x1] x [y0, y1] at height ``z``, styled by how ``downtown`` (0..1) it is.

    A parcel too small for a building gets a tree instead: returned as (x, y, size) for the caller to plant.
    """
    inset = r.uniform(0.2, 1.0) if downtown > 0.4 else r.uniform(0.8, 3.5)
    x0, x1, y0, y1 = x0 + inset, x1 - inset, y0 + inset, y1 - inset
    w, d = x1 - x0, y1 - y0
    if w < 5 or d < 5:
        return ((x0 + x1) / 2, (y0 + y1) / 2, r.uniform(0.7, 1.1))
    floors = 2 + int(r.gamma(2.0, 0.8 + 2.2 * downtown))
    if downtown > 0.25 and dist > 120 and r.random() < 0.12 * downtown:
        floors = int(r.integers(10, 22))  # a few towers downtown, none near the take-off park
    floors = min(floors, 24)
    if floors >= 9:
        style = r.choice(["facade_glass", "facade_strip", "facade_plaster"], p=[0.55, 0.3, 0.15])
    else:
        style = r.choice(["facade_glass", "facade_brick", "facade_plaster", "facade_strip"], p=[0.1, 0.35, 0.4, 0.15])
    tint = FACADE_TINTS[style][r.integers(len(FACADE_TINTS[style]))]
    tint = tuple(float(c) * r.uniform(0.92, 1.05) for c in tint)
    height = floors * FLOOR_H
    z1 = z + height
    bay = FACADE_BAY_M[style]
    layer = LAYER[style]
    v_start = float(r.integers(0, 4)) / 4  # which of the tile's 4 floors is on top: hides the repeat
    for a, c in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
        length = float(np.hypot(c[0] - a[0], c[1] - a[1]))
        bays = max(1, round(length / bay))
        b.add_wall(a, c, z, z1, layer, bays / 4, floors / 4, tint, v_top=v_start)
    pitched = floors <= 3 and downtown < 0.3 and r.random() < 0.6 and min(w, d) < 16
    if pitched:
        _gable_roof(b, r, x0, x1, y0, y1, z1, layer, tint, bay)
    else:
        roof_tint = (r.uniform(0.7, 1.1),) * 3
        b.add_rect(x0, y0, x1, y1, z1, LAYER["roof_flat"], (12, 12), tint=roof_tint)
        _parapet(b, x0, x1, y0, y1, z1, tint)
        if r.random() < 0.6 and w > 10 and d > 10:  # stair/lift housing or plant room
            hw, hd = r.uniform(2, min(6, w / 3)), r.uniform(2, min(6, d / 3))
            cx, cy = r.uniform(x0 + hw + 1, x1 - hw - 1), r.uniform(y0 + hd + 1, y1 - hd - 1)
            b.add_box(
                cx - hw,
                cy - hd,
                z1,
                cx + hw,
                cy + hd,
                z1 + r.uniform(2, 3.5),
                LAYER["curb"],
                LAYER["roof_flat"],
                tile=3.0,
            )
    return None


def _parapet(b: WorldBuilder, x0, x1, y0, y1, z1, tint):
    """A low wall round a flat roof: its outside continues the facade line, its inside faces the roof."""
    h, t = 0.9, 0.3
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    inner = [(x0 + t, y0 + t), (x1 - t, y0 + t), (x1 - t, y1 - t), (x0 + t, y1 - t)]
    for i in range(4):
        a, c = corners[i], corners[(i + 1) % 4]
        length = float(np.hypot(c[0] - a[0], c[1] - a[1]))
        b.add_wall(a, c, z1, z1 + h, LAYER["curb"], length / 2, h / 2, tint)
        ia, ic = inner[i], inner[(i + 1) % 4]
        b.add_wall(ic, ia, z1, z1 + h, LAYER["curb"], length / 2, h / 2, tint)
        # the top closes the parapet: without it a ray could fall between the walls onto a culled back face
        b.add_quad(
            [(a[0], a[1], z1 + h), (c[0], c[1], z1 + h), (ic[0], ic[1], z1 + h), (ia[0], ia[1], z1 + h)],
            [(0, 0), (length / 2, 0), (length / 2, 0.15), (0, 0.15)],
            LAYER["curb"],
            tint,
            facing=(0, 0, 1),
        )


def _gable_roof(b: WorldBuilder, r, x0, x1, y0, y1, z1, layer, tint, bay):
    """A tiled roof sloping down to the two long walls, and the two gable triangles that close its ends."""
    along_x = (x1 - x0) >= (y1 - y0)
    span = (y1 - y0) if along_x else (x1 - x0)
    rise = span / 2 * r.uniform(0.5, 0.9)
    zt = z1 + rise
    roof_tint = [(1, 1, 1), (0.7, 0.6, 0.6), (0.5, 0.5, 0.55), (0.9, 0.75, 0.6)][r.integers(4)]
    slope = float(np.hypot(span / 2, rise))
    if along_x:
        ym = (y0 + y1) / 2
        length = x1 - x0
        b.add_quad(
            [(x0, y0, z1), (x1, y0, z1), (x1, ym, zt), (x0, ym, zt)],
            [(0, slope / 3), (length / 3, slope / 3), (length / 3, 0), (0, 0)],
            LAYER["roof_tiles"],
            roof_tint,
            facing=(0, -1, 1),
        )
        b.add_quad(
            [(x1, y1, z1), (x0, y1, z1), (x0, ym, zt), (x1, ym, zt)],
            [(0, slope / 3), (length / 3, slope / 3), (length / 3, 0), (0, 0)],
            LAYER["roof_tiles"],
            roof_tint,
            facing=(0, 1, 1),
        )
        gables = [((x0, y1), (x0, y0), (x0, ym), (-1, 0, 0)), ((x1, y0), (x1, y1), (x1, ym), (1, 0, 0))]
    else:
        xm = (x0 + x1) / 2
        length = y1 - y0
        b.add_quad(
            [(x1, y0, z1), (x1, y1, z1), (xm, y1, zt), (xm, y0, zt)],
            [(0, slope / 3), (length / 3, slope / 3), (length / 3, 0), (0, 0)],
            LAYER["roof_tiles"],
            roof_tint,
            facing=(1, 0, 1),
        )
        b.add_quad(
            [(x0, y1, z1), (x0, y0, z1), (xm, y0, zt), (xm, y1, zt)],
            [(0, slope / 3), (length / 3, slope / 3), (length / 3, 0), (0, 0)],
            LAYER["roof_tiles"],
            roof_tint,
            facing=(-1, 0, 1),
        )
        gables = [((x0, y0), (x1, y0), (xm, y0), (0, -1, 0)), ((x1, y1), (x0, y1), (xm, y1), (0, 1, 0))]
    tile_w, tile_h = 4 * bay, 4 * FLOOR_H
    for a, c, m, facing in gables:
        tri = np.array([(a[0], a[1], z1), (c[0], c[1], z1), (m[0], m[1], zt)])
        w = float(np.hypot(c[0] - a[0], c[1] - a[1]))
        uv = np.array([(0, 0.75 + rise / tile_h), (w / tile_w, 0.75 + rise / tile_h), (w / 2 / tile_w, 0.75)])
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        if np.dot(n, facing) < 0:
            tri, uv = tri[::-1], uv[::-1]
        b.add_triangles(tri[None], uv[None], LAYER["facade_plaster"], tint)


# -- instanced things -----------------------------------------------------


# -- instanced cars and trees ------------------------------------------------


def _box_template(boxes) -> InstanceTemplate:
    """Boxes (x0, y0, z0, x1, y1, z1, side_layer, end_layer, top_layer, tinted_side, tinted_end) without bottoms."""
    b = WorldBuilder()
    tinted = []
    for x0, y0, z0, x1, y1, z1, side, end, top, t_side, t_end in boxes:
        # long sides (along x) get u 0..1 along, v 0..1 top->bottom; ends get the end layer
        b.add_wall((x0, y0), (x1, y0), z0, z1, side, 1.0, 1.0)  # right side (y0), outside faces -y
        b.add_wall((x1, y1), (x0, y1), z0, z1, side, 1.0, 1.0)
        b.add_wall((x1, y0), (x1, y1), z0, z1, end, 1.0, 1.0)
        b.add_wall((x0, y1), (x0, y0), z0, z1, end, 1.0, 1.0)
        b.add_rect(x0, y0, x1, y1, z1, top, (x1 - x0, y1 - y0), uv_origin=(x0, y1))
        tinted += [t_side, t_side, t_end, t_end, True]
    return b.template(np.repeat(np.array(tinted), 2))  # two triangles per quad


def car_template() -> InstanceTemplate:
    body, glass, white = LAYER["car_body"], LAYER["car_glass"], LAYER["white"]
    t = _box_template(
        [
            (-2.2, -0.88, 0.1, 2.2, 0.88, 0.85, body, white, white, True, True),
            (-1.25, -0.78, 0.85, 0.95, 0.78, 1.42, glass, glass, white, False, False),
        ]
    )
    # the cabin roof is paint, not glass
    return t


def _icosphere(subdivisions: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: 12 vertices / 20 faces, or 42 / 80 with one subdivision; outward-wound."""
    p = (1 + 5**0.5) / 2
    v = [
        (-1, p, 0),
        (1, p, 0),
        (-1, -p, 0),
        (1, -p, 0),
        (0, -1, p),
        (0, 1, p),
        (0, -1, -p),
        (0, 1, -p),
        (p, 0, -1),
        (p, 0, 1),
        (-p, 0, -1),
        (-p, 0, 1),
    ]
    f = [
        (0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8),
        (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1),
    ]  # fmt: skip
    verts = [np.array(x, dtype=float) / np.linalg.norm(x) for x in v]
    mid: dict[tuple[int, int], int] = {}

    def midpoint(a, b):
        k = (min(a, b), max(a, b))
        if k not in mid:
            m = verts[a] + verts[b]
            verts.append(m / np.linalg.norm(m))
            mid[k] = len(verts) - 1
        return mid[k]

    faces = list(f)
    for _ in range(subdivisions):
        new = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return np.array(verts), np.array(faces)


def crown_template(rng) -> InstanceTemplate:
    # 20 faces: trees are the most numerous objects, and vertex work bounds the frame rate on CPU renderers
    v, f = _icosphere(0)
    pos = v[f]
    return InstanceTemplate(
        pos=pos,
        nrm=pos.copy(),  # smooth normals: a soft, leafy look
        uv=np.zeros((len(f), 3, 2)),
        layer=np.full(len(f), float(LAYER["leaves"])),
        tinted=np.ones(len(f), bool),
        vertex_ids=f,
        jitter=0.18,
        rng=rng,
    )


def trunk_template() -> InstanceTemplate:
    k = 6
    a = np.linspace(0, 2 * np.pi, k + 1)
    pos, nrm, uv = [], [], []
    for i in range(k):
        c0, c1 = np.array([np.cos(a[i]), np.sin(a[i]), 0]), np.array([np.cos(a[i + 1]), np.sin(a[i + 1]), 0])
        up = np.array([0, 0, 1.0])
        quad = [c0, c1, c1 * 0.7 + up, c0 * 0.7 + up]  # tapering
        n = [c0, c1, c1, c0]
        q_uv = [(i / k, 2.0), ((i + 1) / k, 2.0), ((i + 1) / k, 0.0), (i / k, 0.0)]
        for tri in ((0, 1, 2), (0, 2, 3)):
            pos.append([quad[j] for j in tri])
            nrm.append([n[j] for j in tri])
            uv.append([q_uv[j] for j in tri])
    t = len(pos)
    return InstanceTemplate(
        np.array(pos), np.array(nrm), np.array(uv), np.full(t, float(LAYER["bark"])), np.zeros(t, bool)
    )
