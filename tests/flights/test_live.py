"""The live view's gate: Origin allow-list, client cap, the SDK's subprotocol, one log line per kind of refusal,
and bounded memory with clients that subscribe and never read."""

from __future__ import annotations

import json
import logging
import os
import time

import numpy as np
import pytest

from flights.live import LiveOptions
from flights.record import RecordWriter
from tests.helpers import free_tcp_port, wait_for, ws_handshake, ws_read_frame, ws_send_json


@pytest.fixture
def writer(tmp_path):
    opened = []

    def make(**options):
        w = RecordWriter(tmp_path / f"live{len(opened)}.mcap", live=LiveOptions(port=free_tcp_port(), **options))
        opened.append(w)
        return w

    yield make
    for w in opened:
        w.close()


def _status(port, **kw) -> str:
    s, head, _ = ws_handshake(port, **kw)
    s.close()
    return head.split("\r\n")[0]


def _gate_lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "flights.live"]


def test_browsers_from_other_origins_are_refused_once_logged(writer, caplog):
    caplog.set_level(logging.WARNING, "flights.live")
    w = writer(origins=("http://10.0.0.*:8080",))
    port = w.live_port
    assert _status(port, origin="https://app.foxglove.dev").startswith("HTTP/1.1 101")
    assert _status(port, origin="http://localhost:5173").startswith("HTTP/1.1 101")
    assert _status(port, origin="http://10.0.0.7:8080").startswith("HTTP/1.1 101")  # --live-origin
    assert _status(port).startswith("HTTP/1.1 101")  # no Origin: a native client (Foxglove desktop, a script)
    for _ in range(20):  # a page the operator opened, retrying
        assert _status(port, origin="https://evil.example").startswith("HTTP/1.1 403")
    lines = _gate_lines(caplog)
    assert len(lines) == 1 and "'https://evil.example' is not allowed" in lines[0]
    assert w._server.gate.refused["origin"] == 20


def test_a_client_offering_only_the_old_subprotocol_is_refused_in_one_line(writer, caplog):
    caplog.set_level(logging.INFO)
    w = writer()
    for _ in range(48):
        assert _status(w.live_port, protocols=("foxglove.websocket.v1",)).startswith("HTTP/1.1 400")
    assert [line for line in _gate_lines(caplog) if "subprotocol" in line or "offers" in line] == [
        "live view: refused a client: the client offers foxglove.websocket.v1, not foxglove.sdk.v1 (use a current "
        "Foxglove app) (further refusals of this kind are only counted)"
    ]
    assert not [r for r in caplog.records if r.name.startswith("foxglove") and r.levelno >= logging.ERROR]


def test_clients_beyond_the_cap_are_refused_and_a_free_place_is_taken_again(writer):
    w = writer(max_clients=3)
    kept = [ws_handshake(w.live_port) for _ in range(3)]
    assert all(head.startswith("HTTP/1.1 101") for _, head, _ in kept)
    assert _status(w.live_port).startswith("HTTP/1.1 503")
    kept[0][0].close()
    wait_for(lambda: w._server.gate.clients == 2, 5, "a viewer to leave")
    assert _status(w.live_port).startswith("HTTP/1.1 101")
    for s, _, _ in kept[1:]:
        s.close()


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def test_fifty_clients_that_subscribe_and_never_read_keep_memory_bounded(writer):
    """Once 303 MB -> 3.7 GB in 15 s; the SDK's per-client backlog (LIVE_BACKLOG) now drops their oldest."""
    w = writer(max_clients=50, rates=())  # every image reaches the live view: the SDK backlog is what is under test
    rng = np.random.default_rng(0)
    w.log_image(0, rng.integers(0, 255, (192, 640, 3), np.uint8))  # the channel exists, so it is advertised
    clients = []
    for _ in range(50):
        s, head, buf = ws_handshake(w.live_port)
        assert head.startswith("HTTP/1.1 101")
        channel = None
        while channel is None:
            op, payload, buf = ws_read_frame(s, buf)
            if op == 1:
                msg = json.loads(payload)
                if msg.get("op") == "advertise":
                    channel = next((c["id"] for c in msg["channels"] if c["topic"] == "/camera/image"), None)
        ws_send_json(s, {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel}]})
        clients.append(s)  # ... and never read again
    before = _rss_mb()
    noise = rng.integers(0, 255, (192, 640, 3), np.uint8)  # incompressible: ~300 KB a JPEG
    t0 = time.monotonic()
    for i in range(1, 401):
        w.log_image(i * 33_000_000, noise)
        time.sleep(0.005)
    w.flush()
    grown = _rss_mb() - before
    for s in clients:
        s.close()
    # all 400 images kept for 50 clients would be ~4 GB (1,024 kept each, the SDK default: 1.2 GB and growing);
    # the bound is 50 x LIVE_BACKLOG images and what the kernel buffers
    assert grown < 500, f"grew {grown:.0f} MB in {time.monotonic() - t0:.1f} s"


def test_the_live_view_resizes_and_requantises_camera_images_for_a_radio_link_and_the_record_keeps_them(writer):
    import cv2

    from flights.common.types import Intrinsics
    from flights.record import RecordReader, decode_image
    from tests.helpers import LiveViewer

    w = writer(rates=(), image_scale=0.5, jpeg_quality=40)
    viewer = LiveViewer(w.live_port)
    viewer.start()
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:192, 0:640]
    img = np.clip(np.sin(xx / 9.0)[..., None] * 80 + yy[..., None] / 2 + rng.normal(100, 20, (192, 640, 3)), 0, 255)
    img = img.astype(np.uint8)
    intr = Intrinsics.from_hfov(640, 192, np.radians(90))
    t = 0
    deadline = time.monotonic() + 60
    while not {"/camera/image", "/camera/calibration"} <= set(viewer.received) and time.monotonic() < deadline:
        w.log_image(t, img)
        w.log_calibration(t, intr)
        t += 100_000_000
        time.sleep(0.1)
    path = w.path
    w.close()
    viewer.join(10)
    assert viewer.error is None
    live_img, live_cal = viewer.last("/camera/image"), viewer.last("/camera/calibration")
    assert decode_image(live_img.data).shape == (96, 320, 3)
    assert (live_cal.width, live_cal.height) == (320, 96) and live_cal.K[0] == pytest.approx(intr.fx / 2)
    rec = RecordReader(path)
    rec_img = next(rec.messages(["/camera/image"])).decoded
    rec_cal = next(rec.messages(["/camera/calibration"])).decoded
    assert decode_image(rec_img.data).shape == (192, 640, 3) and (rec_cal.width, rec_cal.height) == (640, 192)
    # quality 40 at a quarter of the pixels: far fewer bytes than the record's quality-90 image
    assert len(live_img.data) < len(rec_img.data) / 4
    small = cv2.resize(img, (320, 96), interpolation=cv2.INTER_AREA)
    assert np.abs(decode_image(live_img.data).astype(float) - small).mean() < 12  # the same picture, coarser


def test_live_scale_and_quality_out_of_range_are_one_clear_error():
    import argparse

    from flights.common.errors import UserError
    from flights.fly import _live_options

    base = {"live": True, "live_max_clients": 8, "live_rate": None, "live_host": "127.0.0.1", "live_port": 0,
            "live_origin": None, "live_scale": 1.0, "live_jpeg_quality": None}  # fmt: skip
    for bad, words in (({"live_scale": 0.0}, "--live-scale 0.0"), ({"live_scale": 2.0}, "--live-scale 2.0"),
                       ({"live_jpeg_quality": 0}, "--live-jpeg-quality 0")):  # fmt: skip
        with pytest.raises(UserError, match=words):
            _live_options(argparse.Namespace(**{**base, **bad}))
    opts = _live_options(argparse.Namespace(**{**base, "live_scale": 0.5, "live_jpeg_quality": 60}))
    assert opts.image_scale == 0.5 and opts.jpeg_quality == 60 and opts.live_image_size(640, 192) == (320, 96)


def test_a_viewer_connected_before_the_flight_gets_the_first_message_of_every_standard_channel(writer):
    """The channels every flight has are advertised when the live view starts: a viewer already there subscribes
    before their first message, so a one-off one (a mission event, the route) is not lost in the subscribe round
    trip (channels made on first use went out before their subscription arrived)."""
    from flights.record.schema import TOPIC_EVENTS, TOPIC_IMAGE, TOPIC_POSE, TOPIC_ROUTE, TOPIC_TELEMETRY, TOPIC_TF
    from tests.helpers import LiveViewer

    w = writer(rates=())
    viewer = LiveViewer(w.live_port)
    viewer.start()
    standard = {TOPIC_EVENTS, TOPIC_IMAGE, TOPIC_POSE, TOPIC_ROUTE, TOPIC_TELEMETRY, TOPIC_TF}
    wait_for(lambda: standard <= set(viewer.advertised), 30, "the standard channels advertised before any message")
    ready = w._live_ready
    wait_for(lambda: all(ready[t].has_sinks() for t in standard), 30, "the viewer subscribed to each")
    w.log_event(1_000, "mission", "uploaded 12 items")  # one message each, once
    w.log_telemetry(1_000, {"armed": False})
    w.log_pose(1_000, np.zeros(3), np.array([1.0, 0, 0, 0]))
    wait_for(lambda: {TOPIC_EVENTS, TOPIC_TELEMETRY, TOPIC_POSE} <= set(viewer.received), 30, "the first messages")
    w.close()
    viewer.join(10)
    assert viewer.error is None
    assert (
        viewer.received[TOPIC_EVENTS] == 1 and json.loads(viewer.payloads[TOPIC_EVENTS])["text"] == "uploaded 12 items"
    )
