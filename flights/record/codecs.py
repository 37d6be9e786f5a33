"""The record's codecs: camera images to JPEG/PNG and back, depth maps to ``log16z`` (the default), ``log16`` or ``32FC1``.

Images are RGB uint8 in code and JPEG or PNG bytes in the record (OpenCV,
which wants BGR, converts at this edge).

``log16`` stores a depth map as a ``foxglove.CompressedImage`` whose ``format``
is ``"png"`` and whose data is a 16-bit single-channel PNG (OpenCV, compression
level 3) of a logarithmic code::

    code 0        +inf  (sky, nothing hit)
    code 1        nan   (unknown); also every d <= 0 and -inf
    code k >= 2   d = min_m * exp(step * (k - 2)),  min_m = 0.01 m, step = 0.0019

Encoding is ``k = round(ln(d / min_m) / step) + 2`` clipped to 2..65535, so
the codes span 0.01 m .. 0.01·exp(0.0019·65533) m (~1e52 m): every finite
float32 of 0.01 m or more encodes without clipping, and decodes with a relative
error of at most ``expm1(step / 2)`` (0.095 %, 7.6 cm at 80 m) plus float32's
rounding (:data:`DEPTH_MAX_REL_ERROR`).  Depths in (0, 0.01) m read back as
0.01 m; codes beyond float32's range (never written) read back as float32's
largest value.

``log16z`` (the default) stores the same codes, so the same error bound, in
fewer bytes than the PNG (``bench/record.py``: RTS-Mono-XS's 320x96 map 12.8
against 20.7 KB, 0.6 against 2.1 ms; the sim's 640x192 truth 19.7 against
23.8 KB, at zstd level 9 for truth, see :data:`LOG16Z_TRUTH_ZSTD_LEVEL`): each code
minus its planar prediction ``left + up - up_left`` (a plane, which most of a
depth map's log code locally is, predicts exactly), the residual as int16
zig-zagged to unsigned, its high bytes then its low bytes, compressed with
zstd.  Decoding is two cumulative sums.  The payload is ``b"L16Z"``, width and
height (uint16, little-endian) and the zstd frame, in a
``foxglove.CompressedImage`` of ``format`` ``x-log16z``, which Foxglove's image
panel cannot show: records therefore also carry a colourised picture of each
depth channel a few times a second (``/depth/<model>/preview``,
``/truth/depth/preview``: JPEG, magma inverse depth as in the report), and
``record.depth_codec: log16`` keeps the viewable PNG of the code.

The codec is named in the depth channel's metadata, so a reader never guesses:
``depth_codec`` = ``{"name": "log16", "min_m": 0.01, "step": 0.0019}`` (JSON),
and :func:`decode_log16` uses the values it finds there.  A PNG viewer (and
Foxglove's image panel) shows the code, not metres: brighter is farther, but
the grey levels are not metric.

``32FC1`` is the record's original depth format: a ``foxglove.RawImage`` with
float32 pixels (rounded to 12 mantissa bits by default, see
:func:`round_mantissa`), 2-7x larger per depth map after lz4
(``bench/record.py``: a model's 2.3x, the sim's truth 6.6x); it is kept for
writers that need lossless or sub-centimetre depth and read for old records.

OpenCV is imported inside the functions that use it, so importing the record
package (as every CLI command does) does not load it.
"""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np

from flights.common.errors import UserError

# -- depth: log16 -----------------------------------------------------------

DEPTH_CODECS = ("log16z", "log16", "32FC1")
LOG16_MIN_M = 0.01
LOG16_STEP = 0.0019
LOG16_PNG_COMPRESSION = 3
LOG16Z_MAGIC = b"L16Z"
LOG16Z_FORMAT = "x-log16z"  # the CompressedImage format of a log16z depth map
# zstd's level: a network's map gains 2 % from level 9 (320x96: 1.6 against 0.7 ms; 640x192: 12.5 against 4.4),
# the sim's truth, all planes and long runs, 13 % (480x270: 20.6 KB in 4.6 ms against 23.7 KB in 1.9 ms, the
# demo's frames).  Levels 12 and up cost 3x more time again for 5 %.
LOG16Z_ZSTD_LEVEL = 3
LOG16Z_TRUTH_ZSTD_LEVEL = 9
# half a code step in log space, plus float32 rounding of the decoded value
DEPTH_MAX_REL_ERROR = float(np.expm1(LOG16_STEP / 2) + 2.0**-23)

CODEC_METADATA_KEY = "depth_codec"


def log16_metadata(min_m: float = LOG16_MIN_M, step: float = LOG16_STEP, name: str = "log16") -> dict[str, str]:
    """The channel metadata that names the codec (``log16`` or ``log16z``) and its parameters."""
    return {CODEC_METADATA_KEY: json.dumps({"name": name, "min_m": min_m, "step": step})}


def codec_of(channel_metadata: dict | None) -> dict | None:
    """The ``depth_codec`` parameters of a channel's metadata, or None when it names none."""
    text = (channel_metadata or {}).get(CODEC_METADATA_KEY)
    if text is None:
        return None
    try:
        codec = json.loads(text)
        if not isinstance(codec, dict) or "name" not in codec:
            raise ValueError("not an object with a name")
    except ValueError as exc:
        raise UserError(f"depth channel metadata {CODEC_METADATA_KEY}={text!r} is not a codec description ({exc})") from None  # fmt: skip
    return codec


def log16_codes(depth: np.ndarray, min_m: float = LOG16_MIN_M, step: float = LOG16_STEP) -> np.ndarray:
    """H x W depth (m) -> H x W uint16 log codes (0 = +inf, 1 = nan or d <= 0)."""
    d = np.asarray(depth, dtype=np.float64)  # float64: float32's log would miss the half-step bound
    ok = np.isfinite(d) & (d > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.rint(np.log(np.where(ok, d, min_m) / min_m) * (1.0 / step))
    codes = np.clip(k, 0, 65533).astype(np.uint16) + np.uint16(2)
    codes[~ok] = 1
    codes[d == np.inf] = 0
    return codes


@lru_cache(maxsize=8)
def _table(min_m: float, step: float) -> np.ndarray:
    k = np.arange(65536, dtype=np.float64)
    with np.errstate(over="ignore"):
        values = min_m * np.exp(step * (k - 2))
    table = np.minimum(values, np.finfo(np.float32).max).astype(np.float32)
    table[0], table[1] = np.inf, np.nan
    table.flags.writeable = False
    return table


def log16_depth(codes: np.ndarray, min_m: float = LOG16_MIN_M, step: float = LOG16_STEP) -> np.ndarray:
    """H x W uint16 log codes -> H x W float32 metres (inf and nan restored)."""
    return _table(float(min_m), float(step))[codes]


def encode_log16(depth: np.ndarray) -> bytes:
    """H x W depth (m) -> 16-bit single-channel PNG bytes of its log codes."""
    import cv2

    ok, buf = cv2.imencode(".png", log16_codes(depth), [cv2.IMWRITE_PNG_COMPRESSION, LOG16_PNG_COMPRESSION])
    if not ok:
        raise ValueError("OpenCV could not encode the depth PNG")
    return buf.tobytes()


def encode_log16z(depth: np.ndarray, level: int = LOG16Z_ZSTD_LEVEL) -> bytes:
    """H x W depth (m) -> log16z bytes: the log codes' planar-prediction residuals, byte planes, zstd at ``level``."""
    codes = log16_codes(depth)
    h, w = codes.shape
    if h > 65535 or w > 65535:
        raise ValueError(f"depth map {w}x{h}: log16z holds at most 65535 x 65535")
    # residual = code - (left + up - up_left), mod 2**16: the 2-D second difference of the codes
    r = np.diff(np.diff(codes, axis=0, prepend=np.uint16(0)), axis=1, prepend=np.uint16(0)).view(np.int16)
    r32 = r.astype(np.int32)
    zz = ((r32 << 1) ^ (r32 >> 31)).astype(np.uint16)  # zig-zag: small magnitudes -> small numbers
    planes = np.concatenate([(zz >> 8).astype(np.uint8).ravel(), (zz & 0xFF).astype(np.uint8).ravel()])
    head = LOG16Z_MAGIC + np.array([w, h], "<u2").tobytes()
    return head + _zstd_compressor(level).compress(planes.tobytes())


def log16z_codes(data: bytes) -> np.ndarray:
    """log16z bytes -> H x W uint16 log codes; anything else is a :class:`UserError`."""
    import zstandard

    if len(data) < 8 or data[:4] != LOG16Z_MAGIC:
        raise UserError(f"log16z depth map: the payload ({len(data)} bytes) does not start with {LOG16Z_MAGIC!r}")
    w, h = (int(v) for v in np.frombuffer(data[4:8], "<u2"))
    try:
        # the frame states its size (we write it so): check it before zstd allocates what a torn header says
        size = zstandard.frame_content_size(data[8:])
        if size != 2 * w * h:
            raise zstandard.ZstdError(f"frame of {size} bytes, expected {2 * w * h}")
        planes = zstandard.ZstdDecompressor().decompress(data[8:])
    except zstandard.ZstdError as exc:
        raise UserError(f"log16z depth map {w}x{h}: undecodable zstd data ({exc})") from None
    if len(planes) != 2 * w * h:
        raise UserError(f"log16z depth map {w}x{h}: {len(planes)} bytes of residuals, expected {2 * w * h}")
    p = np.frombuffer(planes, np.uint8)
    zz = (p[: w * h].astype(np.uint16) << 8) | p[w * h :]
    r = ((zz >> 1) ^ (0 - (zz & 1))).astype(np.uint16).reshape(h, w)  # un-zig-zag, still mod 2**16
    return np.cumsum(np.cumsum(r, axis=0, dtype=np.uint16), axis=1, dtype=np.uint16)


@lru_cache(maxsize=4)
def _zstd_compressor(level: int):
    import zstandard

    return zstandard.ZstdCompressor(level=level)


def decode_log16(data: bytes, codec: dict | None = None) -> np.ndarray:
    """log16 (16-bit PNG) or log16z bytes of log codes -> float32 metres; ``codec`` is the channel's ``depth_codec``
    (log16's defaults if None).

    A payload that is not what the codec says (a 16-bit single-channel PNG, a log16z frame) is a :class:`UserError`.
    """
    import cv2

    codec = codec or {"name": "log16", "min_m": LOG16_MIN_M, "step": LOG16_STEP}
    if codec.get("name") not in ("log16", "log16z"):
        raise UserError(f"depth codec {codec.get('name')!r} is not known here (this version reads {', '.join(DEPTH_CODECS)})")  # fmt: skip
    try:
        min_m, step = float(codec["min_m"]), float(codec["step"])
    except (KeyError, TypeError, ValueError):
        raise UserError(f"depth codec {codec!r}: needs numeric min_m and step") from None
    if codec["name"] == "log16z":
        return log16_depth(log16z_codes(bytes(data)), min_m, step)
    buf = np.frombuffer(data, np.uint8)
    codes = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    if codes is None or codes.dtype != np.uint16 or codes.ndim != 2:
        what = "undecodable" if codes is None else f"a {codes.dtype} image of shape {codes.shape}"
        raise UserError(f"log16 depth image: the PNG payload ({len(data)} bytes) is {what}, not 16-bit single-channel")
    return log16_depth(codes, min_m, step)


# -- depth: 32FC1 -----------------------------------------------------------

DEPTH_MANTISSA_BITS = 12


def round_mantissa(depth: np.ndarray, bits: int | None) -> np.ndarray:
    """float32 rounded to ``bits`` mantissa bits (relative error <= 2**-(bits+1)); inf/nan kept as they are.

    Depth is stored this way by default (12 bits: <= 0.012 %, 1 cm at 80 m — far below any depth
    network's or renderer's precision) because float32 noise in the low bits makes depth nearly
    incompressible: rounding lets lz4 shrink depth 3-5x, which keeps records a few hundred MB.
    ``None`` stores depth losslessly.
    """
    if bits is None or bits >= 23:
        return depth
    drop = 23 - bits
    u = depth.view(np.uint32)
    half = np.uint32(1 << (drop - 1))
    mask = np.uint32((0xFFFFFFFF << drop) & 0xFFFFFFFF)
    rounded = ((u + half) & mask).view(np.float32)
    return np.where(np.isfinite(depth), rounded, depth)


# -- camera images -----------------------------------------------------------


def encode_image(rgb: np.ndarray, encoding: str = "jpeg", quality: int = 90) -> bytes:
    """RGB uint8 -> JPEG/PNG bytes (OpenCV wants BGR)."""
    import cv2

    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    if encoding == "jpeg":
        # optimised Huffman tables: the same pixels in 2 % fewer bytes, for 0.8 ms more at 480x270 (progressive
        # would save 7 % but doubles the decode time that replay and training pay on every frame)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality), cv2.IMWRITE_JPEG_OPTIMIZE, 1])
    elif encoding == "png":
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        raise ValueError(f"image encoding {encoding!r}: expected 'jpeg' or 'png'")
    if not ok:
        raise ValueError("OpenCV could not encode the image")
    return buf.tobytes()


def decode_image(data: bytes) -> np.ndarray:
    """JPEG/PNG bytes -> RGB uint8."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("not a decodable JPEG/PNG image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


__all__ = [
    "DEPTH_CODECS",
    "DEPTH_MANTISSA_BITS",
    "DEPTH_MAX_REL_ERROR",
    "LOG16_MIN_M",
    "LOG16_STEP",
    "LOG16Z_FORMAT",
    "codec_of",
    "decode_image",
    "decode_log16",
    "encode_image",
    "encode_log16",
    "encode_log16z",
    "log16z_codes",
    "log16_codes",
    "log16_depth",
    "log16_metadata",
    "round_mantissa",
]
