"""The world the sim camera sees: a procedural city from a seed, or a user's mesh.

A :class:`World` is what the renderer needs and nothing more: one interleaved
float32 vertex array of triangles (non-indexed) in **ENU metres around home**
(x east, y north, z up), a texture array with one layer per material, and the
triangles grouped into spatial chunks so the renderer can cull whole chunks
outside the view.  Each vertex carries::

    position (3) | normal (3) | uv (2, in texture tiles, repeats) | layer (1) | tint (3, RGB multiplier)

:func:`build_city` lays out a ~1 x 1 km city deterministically from a seed:
a road grid (2- and 4-lane roads with markings and zebra crossings at the
intersections), blocks with raised sidewalks and kerbs, buildings of varied
footprint and height with facade textures (whole bays and floors on every
wall), flat roofs with rooftop housings or tiled gable roofs, parked and
standing cars, street and park trees, parks with paths, plazas and parking
lots, and farmland around the city out to 4 km.  Home (the ENU origin) sits in
an open park so a vehicle can take off there.  Ground surfaces partition the
plane (nothing is coplanar-overlapping), so there is no z-fighting.

:func:`load_mesh_world` turns an OBJ/GLB/... file (via trimesh) into a World,
keeping its UV textures or colours.

:class:`WorldBuilder` is the small mesh-building API both use; tests use it to
build analytic scenes (a plane, boxes).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flights.common.errors import UserError
from flights.common.frames import GeoPoint
from sim.world_textures import LAYER, LAYERS, TEXTURE_SIZE, road_width, texture_layers

# PX4 SITL's default home, which is also the demo spec's.
DEFAULT_HOME = GeoPoint(47.397742, 8.545594, 488.0)

VERTEX_FLOATS = 12  # position 3, normal 3, uv 2, layer 1, tint 3
CHUNK_M = 100.0  # chunk size for view culling
FLOOR_H = 3.2  # storey height, metres
KERB_H = 0.15
SIDEWALK_W = 3.5
OUTER_GROUND_M = 4000.0  # farmland reaches this far from home


@dataclass
class World:
    """Triangles, textures and culling chunks of a scene in ENU metres around ``home``."""

    vertices: np.ndarray  # (V, 12) float32, unique vertices
    indices: np.ndarray  # (3T,) uint32, triangles in chunk order
    textures: np.ndarray  # (L, S, S, 3) uint8
    chunks: np.ndarray  # (C, 2) int64: first index, index count
    chunk_bounds: np.ndarray  # (C, 2, 3) float32: min, max corner
    home: GeoPoint = DEFAULT_HOME
    seed: int | None = None
    size_m: float = 0.0
    layer_names: tuple[str, ...] = LAYERS
    cull_backfaces: bool = True  # our meshes are closed and consistently wound; user meshes may not be
    sun_direction: tuple[float, float, float] = (0.45, -0.35, 0.82)  # ENU, towards the sun
    info: dict = field(default_factory=dict)
    chunk_detail: np.ndarray | None = None  # (C,) bool: the chunk holds small objects (cars, trees)

    @property
    def triangles(self) -> int:
        return len(self.indices) // 3

    @property
    def nbytes(self) -> int:
        """Bytes of geometry and textures (what the renderer uploads, before mipmaps)."""
        return self.vertices.nbytes + self.indices.nbytes + self.textures.nbytes

    @property
    def positions(self) -> np.ndarray:
        """(T, 3, 3) triangle corners, ENU metres."""
        return self.vertices[self.indices, 0:3].reshape(-1, 3, 3)

    def bounds(self) -> np.ndarray:
        p = self.vertices[:, 0:3]
        return np.stack([p.min(axis=0), p.max(axis=0)])

    def fingerprint(self) -> str:
        """SHA-256 of geometry and textures: equal fingerprints mean identical worlds."""
        h = hashlib.sha256()
        for a in (self.vertices, self.indices, self.textures, self.chunks):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    def far_detail_chunks(self, eye_enu, detail_distance_m: float | None) -> np.ndarray:
        """(C,) bool: detail chunks (cars, trees) whose nearest point is beyond ``detail_distance_m`` from the eye.

        The renderer skips these; :meth:`to_trimesh` can leave out the same ones.
        """
        if detail_distance_m is None or self.chunk_detail is None:
            return np.zeros(len(self.chunks), bool)
        b = self.chunk_bounds.astype(np.float64)
        eye = np.asarray(eye_enu, dtype=np.float64)
        dist = np.linalg.norm(np.clip(eye, b[:, 0], b[:, 1]) - eye, axis=1)
        return self.chunk_detail & (dist > detail_distance_m)

    def to_trimesh(self, eye_enu=None, detail_distance_m: float | None = None):
        """The geometry as one ``trimesh.Trimesh`` (for ray-cast checks and export).

        With ``eye_enu`` and ``detail_distance_m``: without the far detail
        chunks, i.e. exactly what a Renderer with that detail distance draws there.
        """
        import trimesh

        faces = self.indices.reshape(-1, 3).astype(np.int64)
        if eye_enu is not None and detail_distance_m is not None:
            keep = np.ones(len(faces), bool)
            for (first, count), far in zip(self.chunks, self.far_detail_chunks(eye_enu, detail_distance_m)):
                if far:
                    keep[first // 3 : (first + count) // 3] = False
            faces = faces[keep]
        p = self.vertices[:, 0:3].astype(np.float64)
        return trimesh.Trimesh(vertices=p, faces=faces, process=False)


# ---------------------------------------------------------------------------
# Building meshes
# ---------------------------------------------------------------------------


class WorldBuilder:
    """Accumulates textured triangles; :meth:`build` sorts them into chunks and makes a World."""

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []
        self._detail: list[bool] = []  # per part: small objects (cars, trees) a renderer may skip far away
        self._quads: list[tuple] = []

    def add_triangles(self, pos, uv, layer, tint=(1.0, 1.0, 1.0), normals=None, detail: bool = False) -> None:
        """Triangles ``pos`` (T, 3, 3) with ``uv`` (T, 3, 2); ``layer``/``tint`` per triangle or scalar.

        Without ``normals`` each triangle gets its face normal from its winding
        (counter-clockwise seen from the front).
        """
        pos = np.asarray(pos, dtype=np.float64).reshape(-1, 3, 3)
        t = len(pos)
        if t == 0:
            return
        if normals is None:
            n = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
            n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-30
            normals = np.repeat(n[:, None, :], 3, axis=1)
        out = np.empty((t, 3, VERTEX_FLOATS), dtype=np.float32)
        out[..., 0:3] = pos
        out[..., 3:6] = np.asarray(normals, dtype=np.float64).reshape(t, 3, 3)
        out[..., 6:8] = np.asarray(uv, dtype=np.float64).reshape(t, 3, 2)
        out[..., 8] = np.broadcast_to(np.asarray(layer, dtype=np.float64).reshape(-1, 1), (t, 3))
        tint = np.asarray(tint, dtype=np.float64)
        if tint.ndim == 2 and len(tint) == t:  # one per triangle
            tint = tint[:, None, :]
        elif tint.ndim == 2:  # one per vertex
            tint = tint.reshape(t, 3, 3)
        out[..., 9:12] = np.broadcast_to(tint, (t, 3, 3))
        self._parts.append(out)
        self._detail.append(bool(detail))

    def add_quad(self, corners, uvs, layer, tint=(1.0, 1.0, 1.0), facing=None) -> None:
        """A planar quad from 4 corners in order around it; ``facing`` (a vector) picks the front side.

        Quads are collected and turned into triangles in one vectorised step
        (a city has tens of thousands of them).
        """
        self._quads.append((corners, uvs, layer, tint, (np.nan, np.nan, np.nan) if facing is None else facing))

    def _flush_quads(self) -> None:
        if not self._quads:
            return
        c = np.array([q[0] for q in self._quads], dtype=np.float64).reshape(-1, 4, 3)
        uv = np.array([q[1] for q in self._quads], dtype=np.float64).reshape(-1, 4, 2)
        layer = np.array([q[2] for q in self._quads], dtype=np.float64)
        tint = np.array([q[3] for q in self._quads], dtype=np.float64).reshape(-1, 3)
        facing = np.array([q[4] for q in self._quads], dtype=np.float64).reshape(-1, 3)
        self._quads = []
        n = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
        flip = np.einsum("ij,ij->i", n, np.nan_to_num(facing)) < 0
        c[flip], uv[flip] = c[flip, ::-1], uv[flip, ::-1]
        idx = np.array([0, 1, 2, 0, 2, 3])
        tris = c[:, idx].reshape(-1, 3, 3)
        self.add_triangles(tris, uv[:, idx].reshape(-1, 3, 2), np.repeat(layer, 2), np.repeat(tint, 2, axis=0))

    def add_rect(self, x0, y0, x1, y1, z, layer, tile=(1.0, 1.0), tint=(1.0, 1.0, 1.0), uv_origin=(0.0, 0.0)) -> None:
        """An upward-facing horizontal rectangle; uv = world metres / ``tile`` (so textures stay to scale)."""
        ox, oy = uv_origin
        u0, u1 = (x0 - ox) / tile[0], (x1 - ox) / tile[0]
        v0, v1 = (oy - y0) / tile[1], (oy - y1) / tile[1]  # texture rows run "south"
        self.add_quad(
            [(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)],
            [(u0, v0), (u1, v0), (u1, v1), (u0, v1)],
            layer,
            tint,
            facing=(0, 0, 1),
        )

    def add_wall(self, a, b, z0, z1, layer, u_span, v_span, tint=(1.0, 1.0, 1.0), v_top=0.0) -> None:
        """A vertical wall from ground point ``a`` to ``b`` (outside on the right going a->b, seen from above).

        The texture's u runs 0..``u_span`` along the wall and v runs from
        ``v_top`` at z1 down to ``v_top + v_span`` at z0 (texture rows go down).
        """
        (ax, ay), (bx, by) = a, b
        outward = np.array([by - ay, -(bx - ax), 0.0])
        self.add_quad(
            [(ax, ay, z0), (bx, by, z0), (bx, by, z1), (ax, ay, z1)],
            [(0, v_top + v_span), (u_span, v_top + v_span), (u_span, v_top), (0, v_top)],
            layer,
            tint,
            facing=outward,
        )

    def add_box(self, x0, y0, z0, x1, y1, z1, side_layer, top_layer, tint=(1.0, 1.0, 1.0), tile=4.0) -> None:
        """An axis-aligned box without a bottom, textures to scale (``tile`` metres per texture tile)."""
        w, d, h = x1 - x0, y1 - y0, z1 - z0
        for a, b, length in (
            ((x0, y0), (x1, y0), w),
            ((x1, y0), (x1, y1), d),
            ((x1, y1), (x0, y1), w),
            ((x0, y1), (x0, y0), d),
        ):
            # going counter-clockwise seen from above, the outside is on the right
            self.add_wall(a, b, z0, z1, side_layer, length / tile, h / tile, tint)
        self.add_rect(x0, y0, x1, y1, z1, top_layer, (tile, tile), tint)

    def add_instances(self, template: _Template, origins, yaws, scales, tints, world_uv: float | None = None):
        """Copies of ``template``: scaled, turned by ``yaws`` (rad, about up, from east) and moved to ``origins``."""
        m = len(origins)
        if m == 0:
            return
        origins = np.asarray(origins, dtype=np.float64).reshape(m, 1, 1, 3)
        scales = np.broadcast_to(np.asarray(scales, dtype=np.float64), (m, 3)).reshape(m, 1, 1, 3)
        c, s = np.cos(yaws), np.sin(yaws)
        rot = np.zeros((m, 3, 3))
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
        local = template.pos[None] * scales  # (m, T, 3, 3)
        if template.jitter is not None:
            local = local * template.jitter_for(m)
        pos = np.einsum("mij,mtkj->mtki", rot, local) + origins
        nrm = template.nrm[None] / scales
        nrm = np.einsum("mij,mtkj->mtki", rot, nrm)
        nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True) + 1e-30
        if world_uv is not None:  # uv from world position: no seams on blobby shapes (tree crowns)
            uv = np.stack([pos[..., 0] + 0.6 * pos[..., 2], pos[..., 1] - 0.6 * pos[..., 2]], axis=-1) / world_uv
        else:
            uv = np.broadcast_to(template.uv[None], (m, *template.uv.shape))
        tints = np.broadcast_to(np.asarray(tints, dtype=np.float64), (m, 3))
        tri_tint = np.where(template.tinted[None, :, None], tints[:, None, :], 1.0)  # (m, T, 3)
        layer = np.broadcast_to(template.layer[None], (m, len(template.layer)))
        self.add_triangles(
            pos.reshape(-1, 3, 3),
            uv.reshape(-1, 3, 2),
            layer.reshape(-1),
            tri_tint.reshape(-1, 3),
            nrm.reshape(-1, 3, 3),
            detail=True,
        )

    def build(
        self,
        textures: np.ndarray,
        home: GeoPoint = DEFAULT_HOME,
        seed: int | None = None,
        size_m: float = 0.0,
        layer_names: tuple[str, ...] = LAYERS,
        cull_backfaces: bool = True,
        info: dict | None = None,
    ) -> World:
        self._flush_quads()
        if not self._parts:
            raise ValueError("a world needs at least one triangle")
        tris = np.concatenate(self._parts).reshape(-1, 3, VERTEX_FLOATS)
        detail = np.concatenate([np.full(len(p), d) for p, d in zip(self._parts, self._detail)])
        # Sort triangles into CHUNK_M squares by centroid, structure before detail (stable: deterministic order).
        cen = tris[:, :, 0:2].mean(axis=1)
        cell = np.floor(cen / CHUNK_M).astype(np.int64)
        cell -= cell.min(axis=0)
        key = (cell[:, 0] * (cell[:, 1].max() + 1) + cell[:, 1]) * 2 + detail
        order = np.argsort(key, kind="stable")
        tris, key = tris[order], key[order]
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        counts = np.diff(np.r_[starts, len(key)])
        chunks = np.stack([starts * 3, counts * 3], axis=1).astype(np.int64)
        chunk_detail = (key[starts] % 2).astype(bool)
        bounds = np.stack(
            [
                np.stack([tris[s : s + c, :, 0:3].reshape(-1, 3).min(0), tris[s : s + c, :, 0:3].reshape(-1, 3).max(0)])
                for s, c in zip(starts, counts)
            ]
        ).astype(np.float32)
        # Share identical vertices (quads, smooth meshes): the GPU (and llvmpipe) then shades each once.
        flat = np.ascontiguousarray(tris.reshape(-1, VERTEX_FLOATS))
        rows = flat.view(np.dtype((np.void, flat.dtype.itemsize * VERTEX_FLOATS))).ravel()
        _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
        # keep vertices in order of first use, so index locality follows chunk order
        order_of_use = np.argsort(first, kind="stable")
        rank = np.empty_like(order_of_use)
        rank[order_of_use] = np.arange(len(order_of_use))
        vertices = np.ascontiguousarray(flat[first[order_of_use]])
        indices = rank[inverse.ravel()].astype(np.uint32)
        return World(
            vertices,
            indices,
            textures,
            chunks,
            bounds,
            home,
            seed,
            size_m,
            layer_names,
            cull_backfaces,
            info=info or {},
            chunk_detail=chunk_detail,
        )


@dataclass
class _Template:
    """A small mesh to instance: triangles in a local frame (x forward, y left, z up, origin on the ground)."""

    pos: np.ndarray  # (T, 3, 3)
    nrm: np.ndarray  # (T, 3, 3)
    uv: np.ndarray  # (T, 3, 2)
    layer: np.ndarray  # (T,)
    tinted: np.ndarray  # (T,) bool: takes the instance tint
    vertex_ids: np.ndarray | None = None  # (T, 3) shared-vertex ids, for per-instance jitter
    jitter: float | None = None
    rng: np.random.Generator | None = None

    def jitter_for(self, m: int) -> np.ndarray:
        nv = int(self.vertex_ids.max()) + 1
        j = 1.0 + self.jitter * self.rng.uniform(-1, 1, (m, nv))
        return j[:, self.vertex_ids][..., None]


def _box_template(boxes) -> _Template:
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
    b._flush_quads()
    tris = np.concatenate(b._parts)
    return _Template(
        pos=tris[..., 0:3].astype(np.float64),
        nrm=tris[..., 3:6].astype(np.float64),
        uv=tris[..., 6:8].astype(np.float64),
        layer=tris[:, 0, 8].astype(np.float64),
        tinted=np.repeat(np.array(tinted), 2),
    )


def _car_template() -> _Template:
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


def _crown_template(rng) -> _Template:
    # 20 faces: trees are the most numerous objects, and vertex work bounds the frame rate on CPU renderers
    v, f = _icosphere(0)
    pos = v[f]
    return _Template(
        pos=pos,
        nrm=pos.copy(),  # smooth normals: a soft, leafy look
        uv=np.zeros((len(f), 3, 2)),
        layer=np.full(len(f), float(LAYER["leaves"])),
        tinted=np.ones(len(f), bool),
        vertex_ids=f,
        jitter=0.18,
        rng=rng,
    )


def _trunk_template() -> _Template:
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
    return _Template(np.array(pos), np.array(nrm), np.array(uv), np.full(t, float(LAYER["bark"])), np.zeros(t, bool))


# ---------------------------------------------------------------------------
# The procedural city
# ---------------------------------------------------------------------------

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
            self.building(px0, px1, py0, py1, z, downtown, dist)

    def building(self, x0, x1, y0, y1, z, downtown, dist):
        b, r = self.b, self.rng
        inset = r.uniform(0.2, 1.0) if downtown > 0.4 else r.uniform(0.8, 3.5)
        x0, x1, y0, y1 = x0 + inset, x1 - inset, y0 + inset, y1 - inset
        w, d = x1 - x0, y1 - y0
        if w < 5 or d < 5:
            self.trees.append(((x0 + x1) / 2, (y0 + y1) / 2, r.uniform(0.7, 1.1)))
            return
        floors = 2 + int(r.gamma(2.0, 0.8 + 2.2 * downtown))
        if downtown > 0.25 and dist > 120 and r.random() < 0.12 * downtown:
            floors = int(r.integers(10, 22))  # a few towers downtown, none near the take-off park
        floors = min(floors, 24)
        if floors >= 9:
            style = r.choice(["facade_glass", "facade_strip", "facade_plaster"], p=[0.55, 0.3, 0.15])
        else:
            style = r.choice(
                ["facade_glass", "facade_brick", "facade_plaster", "facade_strip"], p=[0.1, 0.35, 0.4, 0.15]
            )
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
        self.buildings += 1
        pitched = floors <= 3 and downtown < 0.3 and r.random() < 0.6 and min(w, d) < 16
        if pitched:
            self.gable_roof(x0, x1, y0, y1, z1, layer, tint, bay)
        else:
            roof_tint = (r.uniform(0.7, 1.1),) * 3
            b.add_rect(x0, y0, x1, y1, z1, LAYER["roof_flat"], (12, 12), tint=roof_tint)
            self.parapet(x0, x1, y0, y1, z1, tint)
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

    def parapet(self, x0, x1, y0, y1, z1, tint):
        """A low wall round a flat roof: its outside continues the facade line, its inside faces the roof."""
        b, h, t = self.b, 0.9, 0.3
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

    def gable_roof(self, x0, x1, y0, y1, z1, layer, tint, bay):
        b, r = self.b, self.rng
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
            self.b.add_instances(_car_template(), c, yaws, sizes, np.array([col for *_, col in self.cars]))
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
                _trunk_template(),
                base,
                r.uniform(0, 2 * np.pi, m),
                np.c_[trunk_r, trunk_r, trunk_h + 0.5 * crown],
                np.ones((m, 3)),
            )
            centre = base + np.c_[np.zeros(m), np.zeros(m), trunk_h + crown * stretch * 0.85]
            tints = np.array(LEAF_TINTS)[r.integers(len(LEAF_TINTS), size=m)] * r.uniform(0.85, 1.1, (m, 1))
            self.b.add_instances(
                _crown_template(r),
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


# ---------------------------------------------------------------------------
# User meshes
# ---------------------------------------------------------------------------


def load_mesh_world(path, home: GeoPoint = DEFAULT_HOME, up: str = "auto") -> World:
    """A World from a mesh file trimesh reads (OBJ, GLB/glTF, PLY, STL, ...), in metres around home.

    ``up`` names the file's up axis: "z" (ENU as it is), "y" (glTF's and most
    exporters' y-up; x stays east and -z becomes north) or "auto" (y for
    .glb/.gltf, z otherwise).  UV textures are kept (each image becomes a
    texture layer, resampled to the layer size); untextured parts take their
    vertex or material colour.  Faces are drawn from both sides, since files
    are not always consistently wound.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise UserError(f"--world-mesh {path}: no such file; give an OBJ/GLB/PLY/STL mesh")
    try:
        scene = trimesh.load(str(path), force="scene")
        meshes = [g for g in scene.dump(concatenate=False) if isinstance(g, trimesh.Trimesh)]
    except Exception as err:  # trimesh raises many types for unreadable files
        raise UserError(f"--world-mesh {path}: cannot read it as a mesh ({type(err).__name__}: {err})") from None
    meshes = [m for m in meshes if len(m.faces)]
    if not meshes:
        raise UserError(f"--world-mesh {path}: the file has no triangles")
    if up == "auto":
        up = "y" if path.suffix.lower() in (".glb", ".gltf") else "z"
    if up not in ("y", "z"):
        raise UserError(f"mesh up axis must be 'y', 'z' or 'auto', not {up!r}")
    layers = [np.full((TEXTURE_SIZE, TEXTURE_SIZE, 3), 255, np.uint8)]
    b = WorldBuilder()
    for m in meshes:
        v = np.asarray(m.vertices, dtype=np.float64)
        if up == "y":
            v = v[:, [0, 2, 1]] * [1, -1, 1]
        f = np.asarray(m.faces)
        # area-weighted smooth vertex normals (a face's own normal where vertices are not shared)
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        vn = np.zeros_like(v)
        for k in range(3):
            np.add.at(vn, f[:, k], fn)
        vn /= np.linalg.norm(vn, axis=1, keepdims=True) + 1e-30
        uv = np.zeros((len(v), 2))
        layer, tint = 0, np.ones((len(v), 3))
        vis = m.visual
        image = None
        if getattr(vis, "kind", None) == "texture" and getattr(vis, "uv", None) is not None:
            mat = vis.material
            image = getattr(mat, "baseColorTexture", None) or getattr(mat, "image", None)
            uv = np.asarray(vis.uv, dtype=np.float64) * [1, -1] + [0, 1]  # files put v=0 at the bottom
            if image is None:
                colour = getattr(mat, "main_color", None)
                if colour is not None:
                    tint[:] = np.asarray(colour[:3], dtype=float) / 255
        elif getattr(vis, "kind", None) in ("vertex", "face"):
            tint = np.asarray(vis.vertex_colors[:, :3], dtype=float) / 255
        if image is not None:
            import cv2

            img = np.asarray(image.convert("RGB"))
            layers.append(cv2.resize(img, (TEXTURE_SIZE, TEXTURE_SIZE), interpolation=cv2.INTER_AREA))
            layer = len(layers) - 1
        b.add_triangles(v[f], uv[f], layer, tint[f].reshape(-1, 3), vn[f])
    names = ("white",) + tuple(f"mesh_texture_{i}" for i in range(1, len(layers)))
    return b.build(
        np.stack(layers), home, None, 0.0, names, cull_backfaces=False, info={"mesh": str(path), "meshes": len(meshes)}
    )
