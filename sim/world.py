"""The world the sim camera sees: the :class:`World` type, :class:`WorldBuilder` that makes one, and mesh files.

A :class:`World` is what the renderer needs and nothing more: one interleaved
float32 vertex array in **ENU metres around home** (x east, y north, z up)
with a uint32 index array of its triangles, a texture array with one layer per
material, and the triangles grouped into spatial chunks (runs of the index
array) so the renderer can cull whole chunks outside the view.  Each vertex carries::

    position (3) | normal (3) | uv (2, in texture tiles, repeats) | layer (1) | tint (3, RGB multiplier)

:class:`WorldBuilder` is the small mesh-building API: the procedural city
(:func:`sim.city.build_city`) is made with it, and tests use it to build
analytic scenes (a plane, boxes).

:func:`load_mesh_world` turns an OBJ/GLB/... file (via trimesh) into a World,
keeping its UV textures or colours.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flights.common.errors import UserError
from flights.common.frames import DEFAULT_HOME, GeoPoint
from sim.world_textures import LAYERS, TEXTURE_SIZE

# The procedural city `uavdepth sim --camera` and `uavdepth render` show without --world.  (The demo spec
# flies city 7: its route follows that city's streets; see flights/specs/demo.yaml.)
DEFAULT_WORLD_SEED = 0

VERTEX_FLOATS = 12  # position 3, normal 3, uv 2, layer 1, tint 3
CHUNK_M = 100.0  # chunk size for view culling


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

    def add_instances(self, template: InstanceTemplate, origins, yaws, scales, tints, world_uv: float | None = None):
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

    def template(self, tinted) -> InstanceTemplate:
        """Everything added so far as a template for :meth:`add_instances`; ``tinted``: (T,) bool per triangle."""
        self._flush_quads()
        tris = np.concatenate(self._parts)
        return InstanceTemplate(
            pos=tris[..., 0:3].astype(np.float64),
            nrm=tris[..., 3:6].astype(np.float64),
            uv=tris[..., 6:8].astype(np.float64),
            layer=tris[:, 0, 8].astype(np.float64),
            tinted=np.asarray(tinted, bool),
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
class InstanceTemplate:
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
