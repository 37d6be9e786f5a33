"""The procedural city: deterministic per seed, textured, consistently wound, laid out like a city."""

from __future__ import annotations

import numpy as np
import pytest

from flights.common.errors import UserError
from sim.city import build_city
from sim.world import load_mesh_world
from sim.world_textures import LAYER


@pytest.fixture(scope="module")
def city():
    return build_city(7)


def test_same_seed_same_world_other_seed_other_world(city):
    from sim.city import _build_city

    again = _build_city(7, 1000.0, city.home)  # built afresh, not the cached one
    assert again.fingerprint() == city.fingerprint()
    assert np.array_equal(again.vertices, city.vertices) and np.array_equal(again.textures, city.textures)
    assert build_city(8).fingerprint() != city.fingerprint()


def test_city_has_the_parts_of_a_city(city):
    info = city.info
    assert info["buildings"] > 300 and info["cars"] > 300 and info["trees"] > 300
    assert info["roads_ns"] >= 5 and info["roads_ew"] >= 5
    layers = np.unique(city.vertices[:, 8]).astype(int)
    for name in ("road2", "road4", "crossing", "sidewalk", "curb", "grass", "leaves", "bark", "car_body", "roof_flat"):
        assert LAYER[name] in layers, name
    assert any(LAYER[n] in layers for n in ("facade_glass", "facade_brick", "facade_plaster", "facade_strip"))
    lo, hi = city.bounds()
    assert lo[2] == 0.0 and 25.0 < hi[2] < 120.0  # varied heights, towers below 120 m
    assert np.all(lo[:2] <= -3000) and np.all(hi[:2] >= 3000)  # farmland to the horizon


def test_every_surface_is_textured(city):
    """Photometric self-supervision needs texture: no material layer is flat colour."""
    used = np.unique(city.vertices[:, 8]).astype(int)
    for i in used:
        if city.layer_names[i] == "white":  # plain paint on car ends/roofs, tinted per car
            continue
        tex = city.textures[i].astype(float)
        assert tex.std() > 4.0, city.layer_names[i]


def test_triangles_wound_outwards_and_home_is_clear(city):
    """Winding matches the normals (back-face culling depends on it); nothing stands at the take-off spot."""
    tri = city.positions.astype(np.float64)
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vert_n = city.vertices[city.indices, 3:6].reshape(-1, 3, 3).mean(axis=1)
    area = np.linalg.norm(face_n, axis=1)
    ok = area > 1e-9
    agree = np.einsum("ij,ij->i", face_n[ok], vert_n[ok]) > 0
    assert agree.mean() > 0.999, f"{np.count_nonzero(~agree)} triangles wound against their normals"
    near = np.linalg.norm(tri.mean(axis=1)[:, :2], axis=1) < 15
    assert tri[near][..., 2].max() <= 0.2  # only ground and kerbs within 15 m of home


def test_chunks_cover_every_triangle_once(city):
    first, count = city.chunks[:, 0], city.chunks[:, 1]
    assert first[0] == 0 and np.all(first[1:] == first[:-1] + count[:-1])
    assert first[-1] + count[-1] == len(city.indices)
    tri = city.positions
    for (f, c), (lo, hi) in zip(city.chunks, city.chunk_bounds):
        p = tri[f // 3 : (f + c) // 3].reshape(-1, 3)
        assert np.all(p >= lo - 1e-3) and np.all(p <= hi + 1e-3)


def test_user_mesh_obj_and_glb(tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=(10, 20, 5))
    box.apply_translation((0, 30, 2.5))
    obj = tmp_path / "scene.obj"
    box.export(obj)
    w = load_mesh_world(obj)
    assert w.triangles == 12 and not w.cull_backfaces
    np.testing.assert_allclose(w.bounds(), [[-5, 20, 0], [5, 40, 5]], atol=1e-6)
    glb = tmp_path / "scene.glb"
    box.export(glb)
    wy = load_mesh_world(glb)  # glTF is y-up: the file's y becomes up and its -z north
    np.testing.assert_allclose(wy.bounds(), [[-5, -5, 20], [5, 0, 40]], atol=1e-5)


@pytest.mark.parametrize("content", [None, b"this is not a mesh\n", b""])
def test_bad_mesh_file_is_a_user_error(tmp_path, content):
    path = tmp_path / "bad.obj"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(UserError, match="bad.obj"):
        load_mesh_world(path)
