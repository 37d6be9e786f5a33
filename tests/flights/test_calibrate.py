"""uavdepth calibrate on checkerboard images our own renderer drew with known intrinsics, and calibration files in specs.

The board is real geometry in a sim World (white and black squares on a white margin), rendered through
:class:`sim.render.Renderer` with an ideal pinhole ``K`` from many poses: what calibration recovers must be
that ``K``.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from flights.calibrate import read_calibration
from flights.common.errors import UserError

W, H = 480, 360
K_TRUE = np.array([[420.0, 0.0, 236.0], [0.0, 420.0, 182.0], [0.0, 0.0, 1.0]])
SQUARE = 0.1  # m; a board of 10 x 7 squares has 9x6 inner corners


def _board_world():
    from sim.world import WorldBuilder
    from sim.world_textures import LAYER, texture_layers

    b = WorldBuilder()
    b.add_rect(-0.3, -0.3, 10 * SQUARE + 0.3, 7 * SQUARE + 0.3, -0.001, LAYER["white"], tint=(0.9, 0.9, 0.9))
    for i in range(10):
        for j in range(7):
            if (i + j) % 2 == 0:
                x, y = i * SQUARE, j * SQUARE
                b.add_rect(x, y, x + SQUARE, y + SQUARE, 0.0, LAYER["white"], tint=(0.03, 0.03, 0.03))
    return b.build(texture_layers(0))


def _look_at(eye, target, roll):
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


@pytest.fixture(scope="module")
def board_frames(tmp_path_factory):
    """18 views of the board from 1.3-2 m, tilted up to ~35 degrees, as PNGs in a folder."""
    from sim.render import Lighting, Renderer

    folder = tmp_path_factory.mktemp("board")
    rng = np.random.default_rng(5)
    centre = np.array([0.5, 0.35, 0.0])
    with Renderer(_board_world(), W, H, near=0.05, far=50.0, lighting=Lighting(shadows=False)) as r:
        for k in range(18):
            az, tilt = rng.uniform(0, 2 * np.pi), rng.uniform(0.0, 0.6)
            dist = rng.uniform(1.3, 2.0)
            eye = centre + dist * np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
            target = centre + np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 0.0])  # off-centre too
            rgb, _ = r.render(K_TRUE, _look_at(eye, target, rng.uniform(-0.5, 0.5)))
            cv2.imwrite(str(folder / f"view{k:02d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return folder


def test_calibrate_recovers_the_renderers_intrinsics_and_a_spec_uses_the_file(cli, board_frames, tmp_path):
    out = tmp_path / "camera.yaml"
    r = cli("calibrate", str(board_frames), "--board", "9x6", "--square", str(SQUARE), "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "RMS reprojection error" in r.stdout
    rms = float(r.stdout.split("RMS reprojection error ")[1].split()[0])
    assert rms < 0.5, r.stdout
    got = read_calibration(out)
    assert (got.width, got.height) == (W, H)
    assert abs(got.fx - 420.0) / 420.0 < 0.02 and abs(got.fy - 420.0) / 420.0 < 0.02, got
    assert abs(got.cx - 236.0) < 4.0 and abs(got.cy - 182.0) < 4.0, got
    assert max(abs(d) for d in got.distortion) < 0.1  # an ideal pinhole rendered
    # the same file in a flight spec, the camera run at half the size: intrinsics scale with it
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump({"mission": {"home": {"lat": 47.4, "lon": 8.5, "alt": 488.0}},
                                    "camera": {"source": "0", "width": 240, "height": 180, "calibration": str(out)}}))  # fmt: skip
    from flights.spec import load_spec

    half = load_spec(spec).camera.camera_intrinsics()
    assert (half.width, half.height) == (240, 180) and abs(half.fx - got.fx / 2) < 1e-6
    assert abs(half.cx - ((got.cx + 0.5) / 2 - 0.5)) < 1e-6


def test_ros_camera_info_round_trip_and_both_formats_read_the_same(cli, board_frames, tmp_path):
    ros = tmp_path / "camera_info.yaml"
    r = cli("calibrate", str(board_frames), "--square", str(SQUARE), "--format", "ros", "--out", str(ros))
    assert r.returncode == 0, r.stderr
    doc = yaml.safe_load(ros.read_text())
    assert doc["distortion_model"] == "plumb_bob" and len(doc["projection_matrix"]["data"]) == 12
    a = read_calibration(ros)
    opencv = tmp_path / "camera.yaml"
    assert cli("calibrate", str(board_frames), "--square", str(SQUARE), "--out", str(opencv)).returncode == 0
    b = read_calibration(opencv)
    assert np.allclose(a.K, b.K) and np.allclose(a.distortion, b.distortion)


def test_a_video_of_the_board_calibrates_too(cli, board_frames, tmp_path):
    video = tmp_path / "board.avi"
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (W, H))
    for f in sorted(board_frames.iterdir()):
        out.write(cv2.imread(str(f)))
    out.release()
    r = cli("calibrate", str(video), "--square", str(SQUARE), "--every", "2", "--out", str(tmp_path / "c.yaml"))
    assert r.returncode == 0, r.stderr
    found, seen = (int(v) for v in r.stdout.split("found in ")[1].split(" frames")[0].split(" of "))
    assert seen == 9 and found >= 5  # every 2nd of 18; a view with the board partly outside the image is skipped
    assert abs(read_calibration(tmp_path / "c.yaml").fx - 420.0) / 420.0 < 0.03


@pytest.mark.parametrize(
    "args, words",
    [
        (["--board", "9"], "--board '9': expected inner corners COLSxROWS"),
        (["--board", "7x5"], "the 7x5 board was found in 0 of 18 frames, fewer than the 5 views"),
        (["--square", "-1"], "--square -1.0: the side of one square in metres"),
    ],
)
def test_bad_calibration_input_is_one_message(cli, board_frames, tmp_path, args, words):
    base = ["calibrate", str(board_frames), "--square", str(SQUARE), "--out", str(tmp_path / "c.yaml")]
    r = cli(*base, *args)
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "c.yaml").exists()


def test_bad_sources_and_files(cli, tmp_path):
    r = cli("calibrate", str(tmp_path / "nope.mp4"), "--square", "0.02")
    assert r.returncode == 2 and "no such video file or folder" in r.stderr
    (tmp_path / "empty").mkdir()
    r = cli("calibrate", str(tmp_path / "empty"), "--square", "0.02")
    assert r.returncode == 2 and "no images" in r.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("image_width: 640\n")
    with pytest.raises(UserError, match="not an OpenCV or ROS camera_info calibration"):
        read_calibration(bad)
    good = tmp_path / "ok.yaml"
    good.write_text(yaml.safe_dump({"image_width": 640, "image_height": 480,
                                    "camera_matrix": {"data": [500, 0, 320, 0, 500, 240, 0, 0, 1]}}))  # fmt: skip
    with pytest.raises(UserError, match="another aspect ratio is a crop"):
        read_calibration(good, 640, 360)
