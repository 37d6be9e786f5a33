"""Images for int8 calibration (``uavdepth models export --int8 --calibrate RECORD``), no torch.

``RECORD`` may be a folder of images (png/jpg/jpeg/bmp), a video file OpenCV
can read, or an MCAP flight record: its ``foxglove.RawImage`` (rgb8/bgr8) and
``foxglove.CompressedImage`` (jpeg/png) messages on camera channels are
decoded (depth channels, ``32FC1`` RawImages and the log16 PNGs whose channel
metadata names a ``depth_codec``, are skipped).  Frames are taken evenly
spaced, up to ``limit``; all come back as H x W x 3 uint8 RGB.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from flights.common.errors import UserError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp"}


def _spread(items: list, limit: int) -> list:
    if len(items) <= limit:
        return items
    idx = np.linspace(0, len(items) - 1, limit).round().astype(int)
    return [items[i] for i in idx]


def _from_folder(p: Path, limit: int) -> list[np.ndarray]:
    files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    out = []
    for f in _spread(files, limit):
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is not None:
            out.append(img[:, :, ::-1].copy())
    return out


def _from_video(p: Path, limit: int) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(p))
    frames = []
    try:
        while len(frames) < 50 * limit:
            ok, frame = cap.read()
            if not ok:
                break
            frames.append(frame[:, :, ::-1].copy())
    finally:
        cap.release()
    return _spread(frames, limit)


def _from_mcap(p: Path, limit: int) -> list[np.ndarray]:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    images = []
    factory, decoders = DecoderFactory(), {}
    with open(p, "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages():
            if schema is None or schema.name not in ("foxglove.RawImage", "foxglove.CompressedImage"):
                continue  # telemetry, poses, events (JSON and others): only images are decoded
            if "depth_codec" in channel.metadata or "preview_of" in channel.metadata:
                continue  # a depth map (a 16-bit PNG, log16z), or a depth map's colourised preview: not camera frames
            if schema.id not in decoders:
                decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
            msg = decoders[schema.id](message.data)
            if schema.name == "foxglove.RawImage" and msg.encoding in ("rgb8", "bgr8"):
                arr = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
                images.append(arr if msg.encoding == "rgb8" else arr[:, :, ::-1])
            elif schema.name == "foxglove.CompressedImage" and msg.format.lower() in ("jpeg", "jpg", "png"):
                img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
                if img is not None:
                    images.append(img[:, :, ::-1])
            if len(images) >= 50 * limit:
                break
    return [np.ascontiguousarray(i) for i in _spread(images, limit)]


def calibration_images(source: str | Path, limit: int = 32) -> list[np.ndarray]:
    p = Path(source)
    if not p.exists():
        raise UserError(f"--calibrate {p}: no such file or folder")
    if p.is_dir():
        images = _from_folder(p, limit)
    elif p.suffix.lower() == ".mcap":
        try:
            images = _from_mcap(p, limit)
        except Exception as exc:
            raise UserError(f"--calibrate {p}: cannot read this MCAP record ({exc})") from None
    else:
        images = _from_video(p, limit)
    if not images:
        raise UserError(
            f"--calibrate {p}: found no camera images in it (a folder of png/jpg, a video, or an .mcap record "
            "with RawImage rgb8/bgr8 or CompressedImage messages)"
        )
    return images
