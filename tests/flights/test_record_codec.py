"""Depth codecs of the record: log16z and log16 round-trip within their stated bound; older records (log16 PNG,
32FC1) still read, replay and compare; each depth channel's colourised preview."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flights.common.errors import UserError
from flights.compare import compare
from flights.record import RecordReader, RecordWriter, depth_from_msg
from flights.record.codecs import (
    DEPTH_MAX_REL_ERROR,
    LOG16_MIN_M,
    LOG16_STEP,
    decode_log16,
    encode_log16,
    encode_log16z,
    log16_codes,
    log16z_codes,
)
from flights.synthetic import write_synthetic_record

F32_MAX = float(np.finfo(np.float32).max)
LOG16Z = {"name": "log16z", "min_m": LOG16_MIN_M, "step": LOG16_STEP}
# each log-code codec as (encode, decode) of one depth map
ROUND_TRIPS = {
    "log16": (encode_log16, decode_log16),
    "log16z": (encode_log16z, lambda data: decode_log16(data, LOG16Z)),
}


def _rel_err(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    return np.abs(got.astype(np.float64) / want.astype(np.float64) - 1.0)


def test_the_bound_is_half_a_step_plus_float32_rounding():
    assert DEPTH_MAX_REL_ERROR == pytest.approx(np.expm1(LOG16_STEP / 2) + 2.0**-23)
    assert DEPTH_MAX_REL_ERROR <= 0.001  # the target: <= 0.1 % relative, <= 8 cm at 80 m
    assert 80.0 * DEPTH_MAX_REL_ERROR < 0.08


@pytest.mark.parametrize("codec", ROUND_TRIPS)
def test_random_depths_across_the_range_round_trip_within_the_bound(codec):
    encode, decode = ROUND_TRIPS[codec]
    rng = np.random.default_rng(1)
    # log-uniform over all of float32 from the codec's floor up, plus the values around it that matter most
    d = np.exp(rng.uniform(np.log(LOG16_MIN_M), np.log(F32_MAX), (300, 400))).astype(np.float32)
    d[0, :8] = [LOG16_MIN_M, 0.0100001, 1.0, 80.0, 79.99, 1234.5, 1e30, F32_MAX]
    d[1, :] = rng.uniform(0.5, 120.0, d.shape[1])  # a flight's depths
    got = decode(encode(d))
    assert got.dtype == np.float32 and got.shape == d.shape
    err = _rel_err(got, d)
    assert err.max() <= DEPTH_MAX_REL_ERROR
    assert err.max() > 0.9 * np.expm1(LOG16_STEP / 2)  # the bound is tight, not a loose guess


@pytest.mark.parametrize("codec", ROUND_TRIPS)
def test_inf_nan_zero_negative_tiny_and_huge(codec):
    encode, decode = ROUND_TRIPS[codec]
    d = np.array([[np.inf, np.nan, 0.0, -0.0, -1.0, -np.inf, 1e-9, 0.004, F32_MAX, 3e38]], np.float32)
    codes = log16_codes(d)
    assert codes[0, :6].tolist() == [0, 1, 1, 1, 1, 1]  # +inf = 0 (sky); nan, d <= 0 and -inf = 1 (unknown)
    got = decode(encode(d))
    assert np.isposinf(got[0, 0])
    assert np.isnan(got[0, 1:6]).all()  # d <= 0 encodes as nan
    assert got[0, 6] == got[0, 7] == np.float32(LOG16_MIN_M)  # below 0.01 m reads as 0.01 m
    assert np.isfinite(got[0, 8:]).all()  # float32's largest value stays finite
    assert (_rel_err(got[0, 8:], d[0, 8:]) <= DEPTH_MAX_REL_ERROR).all()


def test_log16z_holds_exactly_the_codes_of_any_map_including_its_edges():
    rng = np.random.default_rng(3)
    top = int(log16_codes(np.array([[F32_MAX]], np.float32))[0, 0])  # the largest code a float32 depth makes
    assert top > 32767 + 2  # so sky (0) next to it makes a residual beyond int16: the wrap-around is exercised
    for shape in ((1, 1), (1, 7), (5, 1), (33, 65), (192, 640)):  # odd sizes, single rows and columns
        codes = rng.integers(0, top + 1, shape)
        codes.ravel()[: min(codes.size, 4)] = [0, top, 0, top][: min(codes.size, 4)]
        depth = np.minimum(LOG16_MIN_M * np.exp(LOG16_STEP * (codes - 2.0)), F32_MAX)
        depth = np.where(codes == 0, np.inf, np.where(codes == 1, np.nan, depth)).astype(np.float32)
        want = log16_codes(depth)
        assert abs(int(want.max()) - int(want.min())) > 40000 or codes.size == 1
        np.testing.assert_array_equal(log16z_codes(encode_log16z(depth)), want)


def test_log16z_refuses_a_torn_or_foreign_payload_by_name():
    good = encode_log16z(np.full((20, 30), 9.0, np.float32))
    for bad, words in [
        (b"", "does not start with"),
        (b"\x89PNG\r\n\x1a\n" + good[8:], "does not start with"),
        (good[:-5], "undecodable zstd"),
        (good[:4] + np.array([300, 400], "<u2").tobytes() + good[8:], "undecodable zstd"),  # a header that lies
        (good[:8] + b"garbage that is no zstd frame", "undecodable zstd"),
    ]:
        with pytest.raises(UserError, match=words):
            decode_log16(bad, LOG16Z)


@pytest.mark.parametrize("codec, fmt", [("log16z", "x-log16z"), ("log16", "png")])
def test_a_log16_record_decodes_within_the_bound_and_names_its_codec(tmp_path, codec, fmt):
    rng = np.random.default_rng(2)
    path = tmp_path / "new.mcap"
    truth = []
    kw = {} if codec == "log16z" else {"depth_codec": codec}  # log16z is the default
    with RecordWriter(path, block_when_full=True, **kw) as w:
        for i in range(5):
            t = 1_000_000_000 + i * 200_000_000
            d = rng.uniform(0.3, 300.0, (48, 64)).astype(np.float32)
            d[:6, :] = np.inf  # sky
            d[6, :5] = np.nan  # unknown
            truth.append(d)
            w.log_image(t, rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
            w.log_truth_depth(t, d)
            w.log_depth("m", t, d * 0.5)
    r = RecordReader(path)
    assert r.schemas_by_topic["/truth/depth"] == r.schemas_by_topic["/depth/m"] == "foxglove.CompressedImage"
    raw = next(r.raw_messages(["/truth/depth"]))
    assert json.loads(raw.channel_metadata["depth_codec"]) == {"name": codec, "min_m": 0.01, "step": 0.0019}
    msg = next(r.messages(["/depth/m"]))
    assert msg.decoded.format == fmt
    frames = list(r.frames())
    assert len(frames) == 5
    for f, d in zip(frames, truth):
        for got, want in ((f.truth_depth, d), (f.depths["m"], d * 0.5)):
            assert got.dtype == np.float32 and got.shape == (48, 64)
            np.testing.assert_array_equal(np.isposinf(got), np.isposinf(want))
            np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
            fin = np.isfinite(want)
            assert _rel_err(got[fin], want[fin]).max() <= DEPTH_MAX_REL_ERROR


@pytest.mark.parametrize("codec", ["log16z", "32FC1"])
def test_image_and_truth_encoded_on_the_callers_thread_are_stored_byte_for_byte_as_the_writers(tmp_path, codec):
    # A flight encodes its frames on the camera thread (encode_here), out of its depth worker's way; the record
    # must not tell: same bytes, same timestamps (time_offset_ns applied once), same codec metadata.
    rng = np.random.default_rng(7)
    frames = [(rng.integers(0, 255, (48, 64, 3), np.uint8), rng.uniform(0.3, 300.0, (48, 64)).astype(np.float32))
              for _ in range(4)]  # fmt: skip
    stored = {}
    for encode_here in (False, True):
        path = tmp_path / f"here-{encode_here}.mcap"
        with RecordWriter(path, block_when_full=True, depth_codec=codec) as w:
            w.time_offset_ns = 1_700_000_000_000_000_000
            for i, (img, d) in enumerate(frames):
                w.log_image(i * 100_000_000, img, encode_here=encode_here)
                w.log_truth_depth(i * 100_000_000, d, encode_here=encode_here)
        r = RecordReader(path)
        stored[encode_here] = [(m.topic, m.log_time_ns, m.data, m.channel_metadata) for m in r.raw_messages()]
        assert [f.truth_depth.shape for f in r.frames()] == [(48, 64)] * 4
    assert len(stored[True]) == 8
    assert stored[True] == stored[False]


@pytest.mark.parametrize("encode_here", [False, True])
def test_a_frame_that_cannot_be_encoded_is_reported_at_close_and_the_next_kept_either_way(tmp_path, encode_here):
    path = tmp_path / "bad.mcap"
    w = RecordWriter(path, block_when_full=True)
    w.log_image(1, np.zeros((4, 4, 7), np.uint8), encode_here=encode_here)  # 7 channels: no JPEG of it
    w.log_image(2, np.zeros((8, 8, 3), np.uint8), encode_here=encode_here)
    with pytest.raises(UserError, match="writing the record failed"):
        w.close()
    assert [m.log_time_ns for m in RecordReader(path).raw_messages(["/camera/image"])] == [2]


def test_log16_is_several_times_smaller_than_32fc1_and_log16z_smaller_still(tmp_path):
    import cv2

    yy, xx = np.mgrid[0:192, 0:640]
    rng = np.random.default_rng(4)
    d = (4.0 + 60.0 * (1 - yy / 192) + 3.0 * np.sin(xx / 23.0)).astype(np.float32)  # smooth, like a model's output
    # and its texture: smooth over a few pixels, a fraction of a code step (a network's depth on the demo's frames:
    # log16z 34 KB, log16 60 KB per 640x192 map, bench/record.py)
    d *= np.exp(cv2.GaussianBlur(rng.normal(0, 0.006, d.shape).astype(np.float32), (0, 0), 3))
    sizes = {}
    for codec in ("log16z", "log16", "32FC1"):
        path = tmp_path / f"{codec}.mcap"
        with RecordWriter(path, block_when_full=True, depth_codec=codec) as w:
            for i in range(4):
                w.log_depth("m", i, d * (1 + 0.01 * i))
        sizes[codec] = path.stat().st_size
    assert sizes["32FC1"] > 3 * sizes["log16"], sizes
    assert sizes["log16"] > 1.4 * sizes["log16z"], sizes


@pytest.fixture(scope="module")
def estimator():
    from flights.replay import load_estimators

    return load_estimators(["rtsmono-xs"])["rtsmono-xs"]


def test_an_old_32fc1_record_still_reads_replays_and_compares(tmp_path, estimator):
    from flights.replay import replay

    old = write_synthetic_record(
        tmp_path / "old.mcap", n_frames=6, models={"old": lambda d, r: d * 0.5}, depth_codec="32FC1"
    )
    r = RecordReader(old)
    assert r.schemas_by_topic["/truth/depth"] == r.schemas_by_topic["/depth/old"] == "foxglove.RawImage"
    res = compare(old, progress=False)
    assert res.models["old"].overall["abs_rel"] == pytest.approx(0.0, abs=1e-6)  # 0.5x is exact in 32FC1
    out = replay(old, ["rtsmono-xs"], tmp_path / "old.replayed.mcap", progress=False, estimators={"rtsmono-xs": estimator})  # fmt: skip
    new = RecordReader(out)
    # the old channels are carried over as they were; the replayed model's depth is written log16
    assert new.schemas_by_topic["/truth/depth"] == new.schemas_by_topic["/depth/old"] == "foxglove.RawImage"
    assert new.schemas_by_topic["/depth/rtsmono-xs"] == "foxglove.CompressedImage"
    frames = list(new.frames())
    assert len(frames) == 6 and all({"old", "rtsmono-xs"} <= set(f.depths) for f in frames)
    src_truth = [f.truth_depth for f in r.frames()]
    for f, t in zip(frames, src_truth):
        np.testing.assert_array_equal(f.truth_depth, t)  # carried over bit for bit
    res = compare(out, progress=False)
    assert set(res.models) == {"old", "rtsmono-xs"}
    assert res.models["old"].overall["abs_rel"] == pytest.approx(0.0, abs=1e-6)
    assert np.isfinite(res.models["rtsmono-xs"].overall["abs_rel"])


def _corrupt_depth_record(path, payload: bytes, metadata: dict | None) -> None:
    """A record with good truth whose /depth/m is a CompressedImage with ``payload`` (written by hand, as a foreign tool might)."""
    import foxglove
    from foxglove import channels as fc
    from foxglove import messages as fm

    from flights.record.codecs import log16_metadata

    ctx = foxglove.Context()
    with foxglove.open_mcap(path, context=ctx):
        img = fc.CompressedImageChannel("/camera/image", context=ctx)
        truth = fc.CompressedImageChannel("/truth/depth", context=ctx, metadata=log16_metadata())
        depth = fc.CompressedImageChannel("/depth/m", context=ctx, metadata=metadata)
        ts = fm.Timestamp(sec=1, nsec=0)
        good = encode_log16(np.full((8, 8), 5.0, np.float32))
        img.log(fm.CompressedImage(timestamp=ts, frame_id="camera", data=encode_jpeg(), format="jpeg"), log_time=10**9)
        truth.log(fm.CompressedImage(timestamp=ts, frame_id="camera", data=good, format="png"), log_time=10**9)
        depth.log(fm.CompressedImage(timestamp=ts, frame_id="camera", data=payload, format="png"), log_time=10**9)


def encode_jpeg() -> bytes:
    from flights.record import encode_image

    return encode_image(np.zeros((8, 8, 3), np.uint8))


@pytest.mark.parametrize(
    "what, payload, metadata, words",
    [
        ("garbage", b"\x89PNG\r\n\x1a\nnot really", "log16", "undecodable"),
        ("empty", b"", "log16", "undecodable"),
        ("8-bit png", None, "log16", "not 16-bit single-channel"),
        ("png called log16z", None, "log16z", "format 'png'; its codec 'log16z' writes x-log16z"),
        ("no codec", None, None, "without a depth_codec"),
        ("unknown codec", None, {"depth_codec": json.dumps({"name": "zfp"})}, "'zfp' is not known"),
        ("bad codec json", None, {"depth_codec": "{"}, "not a codec description"),
    ],
)
def test_a_bad_depth_payload_is_a_clear_user_error(tmp_path, what, payload, metadata, words):
    import cv2

    if payload is None:
        png8 = cv2.imencode(".png", np.zeros((4, 4), np.uint8))[1].tobytes()
        payload = png8 if what == "8-bit png" else encode_log16(np.ones((4, 4), np.float32))
    if metadata in ("log16", "log16z"):
        from flights.record.codecs import log16_metadata

        metadata = log16_metadata(name=metadata)
    path = tmp_path / "bad.mcap"
    _corrupt_depth_record(path, payload, metadata)
    r = RecordReader(path)
    with pytest.raises(UserError, match=words) as info:
        list(r.frames())
    assert str(path) in str(info.value) and "/depth/m" in str(info.value)
    with pytest.raises(UserError, match=words):
        compare(path, progress=False)


def test_the_cli_reports_a_bad_depth_payload_in_one_line(tmp_path, capsys):
    from flights.cli import main
    from flights.record.codecs import log16_metadata

    path = tmp_path / "bad.mcap"
    _corrupt_depth_record(path, b"junk", log16_metadata())
    rc = main(["compare", str(path), "--out", str(tmp_path / "rep")])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and "undecodable" in err and len(err.strip().splitlines()) == 1


def test_depth_from_msg_without_metadata_reads_old_raw_images(tmp_path):
    d = np.array([[1.0, np.inf, np.nan]], np.float32)
    with RecordWriter(tmp_path / "o.mcap", depth_codec="32FC1", depth_mantissa_bits=None) as w:
        w.log_truth_depth(1, d)
    got = next(RecordReader(tmp_path / "o.mcap").messages(["/truth/depth"]))
    np.testing.assert_array_equal(depth_from_msg(got.decoded), d)


def test_an_unknown_codec_name_is_refused_by_the_writer(tmp_path):
    with pytest.raises(UserError, match="depth_codec 'fp16'"):
        RecordWriter(tmp_path / "x.mcap", depth_codec="fp16")
    assert not (tmp_path / "x.mcap").exists()


def test_the_spec_sets_the_depth_codec():
    from flights.spec import parse_spec

    base = "mission:\n  home: {lat: 47.4, lon: 8.5, alt: 500}\n  route:\n    - {type: takeoff, alt: 20}\n"
    assert parse_spec(base).record.depth_codec == "log16z"
    assert parse_spec(base + "record:\n  depth_codec: log16\n").record.depth_codec == "log16"
    assert parse_spec(base + "record:\n  depth_codec: 32FC1\n").record.depth_codec == "32FC1"
    with pytest.raises(UserError, match="depth_codec"):
        parse_spec(base + "record:\n  depth_codec: fp16\n")


def test_int8_calibration_takes_camera_frames_not_log16_depth_pngs(tmp_path):
    from perception.calibration import calibration_images

    path = tmp_path / "cal.mcap"
    with RecordWriter(path, image_encoding="png", block_when_full=True) as w:
        for i in range(3):
            w.log_image(i, np.full((12, 16, 3), 40 * i, np.uint8))
            w.log_truth_depth(i, np.full((12, 16), 5.0, np.float32))
            w.log_depth("m", i, np.full((12, 16), 7.0, np.float32))
    images = calibration_images(path)
    assert len(images) == 3 and all(im.shape == (12, 16, 3) for im in images)
    assert sorted(int(im[0, 0, 0]) for im in images) == [0, 40, 80]


@pytest.mark.parametrize("old_codec", ["32FC1", "log16"])
def test_depth_logged_after_a_carried_over_topic_keeps_that_codec(tmp_path, old_codec):
    """A replay resumed from an older version's partial file: raw 32FC1 or log16 messages, then new depth on the
    same topic."""
    old = tmp_path / "old.mcap"
    d = np.full((6, 8), 12.5, np.float32)
    with RecordWriter(old, depth_codec=old_codec) as w:
        w.log_image(1, np.zeros((6, 8, 3), np.uint8))
        w.log_depth("m", 1, d)
    src = RecordReader(old)
    with RecordWriter(tmp_path / "new.mcap") as w:  # log16z by default
        for raw in src.raw_messages():
            w.log_raw(raw)
        w.log_image(2, np.zeros((6, 8, 3), np.uint8))
        w.log_depth("m", 2, d * 2)
    new = RecordReader(tmp_path / "new.mcap")
    frames = list(new.frames())
    assert [float(f.depths["m"][0, 0]) for f in frames] == pytest.approx([12.5, 25.0], rel=DEPTH_MAX_REL_ERROR)
    formats = {m.decoded.format if hasattr(m.decoded, "format") else m.decoded.encoding for m in new.messages(["/depth/m"])}  # fmt: skip
    assert formats == {"32FC1" if old_codec == "32FC1" else "png"}


def test_each_depth_channel_gets_a_colourised_preview_at_its_rate_and_nothing_mistakes_it_for_depth(tmp_path):
    from flights.record import decode_image
    from perception.calibration import calibration_images

    # 10 frames at 5 Hz (1.0, 1.2 .. 2.8 s), previews at most 2 Hz: each at the first frame 0.5 s or more after
    # the last preview, so 1.0, 1.6, 2.2, 2.8 s
    path = write_synthetic_record(tmp_path / "p.mcap", n_frames=10, rate_hz=5.0, models={"m": lambda d, r: d * 0.5},
                                  depth_preview_hz=2.0)  # fmt: skip
    r = RecordReader(path)
    for depth_channel in ("/depth/m", "/truth/depth"):
        previews = list(r.messages([f"{depth_channel}/preview"]))
        assert [m.log_time_ns for m in previews] == [1_000_000_000, 1_600_000_000, 2_200_000_000, 2_800_000_000]
        raw = next(r.raw_messages([f"{depth_channel}/preview"]))
        assert raw.channel_metadata == {"preview_of": depth_channel} and "depth_codec" not in raw.channel_metadata
        img = decode_image(previews[0].decoded.data)
        assert previews[0].decoded.format == "jpeg" and img.shape == (64, 96, 3)  # narrow maps keep their size
    # the synthetic camera looks down at the ground ahead: the bottom rows are nearer, so brighter (magma, near bright)
    assert img[-8:].mean() > img[8:16].mean() + 40
    assert r.models == ["m"]  # a preview is no model
    frames = list(r.frames())
    assert len(frames) == 10 and set(frames[0].depths) == {"m"}
    assert len(calibration_images(path, limit=100)) == 10  # the camera's frames only, not the previews


def test_a_wide_depth_map_previews_at_320_px_wide(tmp_path):
    from flights.record import decode_image

    with RecordWriter(tmp_path / "w.mcap", block_when_full=True, depth_preview_hz=2.0) as w:
        w.log_depth("m", 1, np.full((192, 640), 20.0, np.float32))
    (msg,) = RecordReader(tmp_path / "w.mcap").messages(["/depth/m/preview"])
    assert decode_image(msg.decoded.data).shape == (96, 320, 3)


def test_a_replay_writes_previews_of_its_models_and_replaces_the_sources(tmp_path, estimator):
    from flights.replay import replay

    src = write_synthetic_record(tmp_path / "s.mcap", n_frames=8, rate_hz=2.0, depth_preview_hz=2.0,
                                 models={"rtsmono-xs": lambda d, r: d * 0.5, "other": lambda d, r: d})  # fmt: skip
    before = RecordReader(src).topics
    assert before["/depth/rtsmono-xs/preview"] == before["/depth/other/preview"] == 8
    out = replay(src, ["rtsmono-xs"], tmp_path / "r.mcap", progress=False, estimators={"rtsmono-xs": estimator})
    after = RecordReader(out)
    assert after.topics["/depth/rtsmono-xs/preview"] == 8  # the replayed model's own, not the source's as well
    assert after.topics["/depth/other/preview"] == after.topics["/truth/depth/preview"] == 8  # carried over
    times = [m.log_time_ns for m in after.messages(["/depth/rtsmono-xs/preview"])]
    assert times == [m.log_time_ns for m in after.messages(["/depth/rtsmono-xs"])]


def test_depth_colours_are_matplotlibs_magma_in_inverse_depth_with_sky_and_unknown_black():
    from matplotlib import colormaps

    from flights.common.depth_colours import colourize_depth

    near, far = 2.0, 200.0
    x = np.linspace(0.0, 1.0, 2001)  # evenly spaced in inverse depth, far (0) to near (1)
    depth = (1.0 / (1.0 / far + x * (1.0 / near - 1.0 / far)))[None, :]
    depth = np.concatenate([depth, [[np.inf, np.nan, -1.0] + [near] * 1998]], axis=0)
    img, n, f = colourize_depth(depth, near, far)
    assert (n, f) == (near, far) and img.shape == (2, 2001, 3) and img.dtype == np.uint8
    reference = (colormaps["magma"](x)[:, :3] * 255).astype(int)
    assert np.abs(img[0].astype(int) - reference).max() <= 1  # OpenCV's copy of the table, rounded not truncated
    assert (img[1, :3] == 0).all()  # sky, unknown and impossible depth are black
    assert img[0, -1].sum() > img[0, 0].sum() + 400  # near is bright, far dark
    _, auto_near, auto_far = colourize_depth(depth[:1])  # no range given: the 2nd and 98th percentiles
    assert near < auto_near < auto_far < far
