"""`uavdepth render`: writes RGB | colourised depth for a person to judge; bad input is one clear line, exit 2."""

from __future__ import annotations

import cv2
import numpy as np
import pytest


def test_default_view_writes_rgb_and_depth_side_by_side(cli, tmp_path):
    out = tmp_path / "view.png"
    r = cli("render", "--world", "3", "--size", "160x90", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "city seed 3" in r.stdout
    img = cv2.imread(str(out))
    assert img.shape == (90 + 22, 320, 3)  # RGB | depth, and the depth colour bar below
    rgb, depth = img[:90, :160], img[:90, 160:]
    assert rgb.std() > 20 and depth.std() > 20
    # the default view looks north, level-ish: sky (black in the depth half) at the top, ground at the bottom
    assert (depth[:5].max(axis=2) == 0).mean() > 0.2 and (depth[-5:].max(axis=2) > 0).all()
    # same seed, same picture: this process renders exactly what the subprocess did
    from flights.cli import main

    again = tmp_path / "again.png"
    assert main(["render", "--world", "3", "--size", "160x90", "--out", str(again)]) == 0
    assert np.array_equal(cv2.imread(str(again)), img)


def test_pose_option_moves_the_camera(tmp_path, capsys):
    from flights.cli import main  # in-process: the same code path, without three interpreter start-ups

    a, b, d = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "d.png"
    ra = main(["render", "--world", "3", "--size", "96x54", "--pose", "47.397742,8.545594,528,0,-15", "--out", str(a)])
    rb = main(["render", "--world", "3", "--size", "96x54", "--pose", "47.3990,8.5470,560,135,-60", "--out", str(b)])
    rd = main(["render", "--world", "3", "--size", "96x54", "--out", str(d)])
    assert ra == rb == rd == 0, capsys.readouterr().err
    # the explicit pose equal to the default (home alt 488 + 40 m, north, -15 deg) gives the same picture
    assert np.array_equal(cv2.imread(str(a)), cv2.imread(str(d)))
    assert not np.array_equal(cv2.imread(str(a)), cv2.imread(str(b)))


def test_user_mesh(cli, tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=(20, 20, 20))
    box.apply_translation((0, 60, 10))
    mesh = tmp_path / "box.obj"
    box.export(mesh)
    out = tmp_path / "mesh.png"
    r = cli("render", "--world-mesh", str(mesh), "--size", "96x54", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "box.obj" in r.stdout and "12 triangles" in r.stdout


@pytest.mark.parametrize(
    "args, match",
    [
        (["--pose", "47.39,8.54,500"], "--pose"),
        (["--pose", "47.39,8.54,500,0,abc"], "LAT,LON,ALT,YAW,PITCH"),
        (["--pose", "147.39,8.54,500,0,-15"], "latitude"),
        (["--out", "/nonexistent-dir/view.png"], "does not exist"),
        (["--out", "view.txt"], ".png"),
        (["--size", "big"], "WIDTHxHEIGHT"),
        (["--world-mesh", "/nonexistent/scene.glb"], "scene.glb"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(cli, tmp_path, args, match):
    r = cli("render", "--size", "64x36", *args, cwd=tmp_path)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and lines[0].startswith("uavdepth render: error:")


def test_unreadable_mesh_and_unwritable_out(cli, tmp_path):
    import os

    import trimesh

    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    r = cli("render", "--world-mesh", str(bad), "--out", str(tmp_path / "x.png"))
    assert r.returncode == 2 and "broken.glb" in r.stderr and "Traceback" not in r.stderr
    mesh = tmp_path / "box.obj"
    trimesh.creation.box(extents=(5, 5, 5)).export(mesh)
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        target = locked / "v.png"
    else:  # root may write into any folder, but not create files in /proc
        target = "/proc/uavdepth-render-test.png"
    r = cli("render", "--world-mesh", str(mesh), "--size", "64x36", "--out", str(target))
    assert r.returncode == 2 and "cannot write" in r.stderr and "Traceback" not in r.stderr
