"""The flight record: one MCAP file with Foxglove schemas — writer, reader, and recovery of unfinished files.

Channels (all stamped with the flight clock in ns as MCAP ``log_time``, and the
same time in each message's ``timestamp``; frame-bound channels carry the
frame's *capture* time, so everything about one frame shares one log time):

=========================  ==========================  ===========================================
topic                      schema                      what
=========================  ==========================  ===========================================
/camera/image              foxglove.CompressedImage    JPEG or PNG, frame_id ``camera``
/camera/calibration        foxglove.CameraCalibration  intrinsics (plumb_bob)
/tf                        foxglove.FrameTransform     map→world (ENU→NED), world→base_link, base_link→camera
/pose                      foxglove.PoseInFrame        vehicle pose interpolated to the frame time
/gps                       foxglove.LocationFix        WGS84 fix
/telemetry                 JSON                        battery, mode, armed, speeds
/depth/<model>             foxglove.CompressedImage    metric depth (m) as a log16 PNG, nan = unknown
/depth/<model>/stats       JSON                        latency, scale, drops
/truth/depth               foxglove.CompressedImage    sim only, log16 PNG; inf = sky
/truth/pose                foxglove.PoseInFrame        sim only
/mission/events            JSON                        item reached, mode changes, failsafes
=========================  ==========================  ===========================================

Frames: ``world`` is local NED at home, ``base_link`` body FRD, ``camera`` the
optical frame; ``map`` is the same place as ENU (z up), the parent of ``world``,
so Foxglove's 3D panel with display frame ``map`` shows the vehicle above its
ground grid (``docs/foxglove/uavdepth.json`` does so).  Metadata records: ``uavdepth`` (what made the file, clock),
``spec``, ``software``, ``camera``, ``model/<name>`` (model cards).

Writing (:class:`RecordWriter`) goes through foxglove-sdk's MCAP writer (Rust,
lz4 chunks by default) on one background thread fed by a bounded queue; ``log_*`` calls
only enqueue, so the flight loop never waits on disk or compression.  A full
queue drops the message and counts it (``RecordWriter.dropped``) rather than
block.  The writer thread closes the current chunk every ``flush_interval_s``
(0.5 s by default): foxglove streams a chunk's body with a placeholder length
and patches it on close, so an unclosed chunk is unreadable, and periodic
flushes bound what a SIGKILL can lose to that interval plus the queue.

Depth channels (``record.depth_codec``, :mod:`flights.record.codecs`): ``log16z``
(the default) holds the log code described next, zstd-compressed after a planar
prediction, in a ``foxglove.CompressedImage`` of ``format`` ``x-log16z`` — 1.8x
smaller than ``log16`` on a network's depth, and not shown by Foxglove, so each
depth channel also gets a colourised JPEG preview ``<channel>/preview`` at
``depth_preview_hz`` (2 Hz of flight time in ``fly`` and ``replay``).  ``log16``
is a ``foxglove.CompressedImage`` with ``format`` ``png`` holding
a 16-bit single-channel PNG of a log code (0 = +inf, 1 = nan, k >= 2 =
0.01 m·exp(0.0019·(k-2))), relative error ≤ 0.095 %
(:data:`~flights.record.codecs.DEPTH_MAX_REL_ERROR`, 7.6 cm at 80 m) for every
depth from 0.01 m up; the channel's metadata ``depth_codec`` =
``{"name": "log16", "min_m": 0.01, "step": 0.0019}`` says so, and readers decode
with those values.  Foxglove shows such a channel as a grey image of the *code*
(brighter = farther), not of metres.  ``32FC1`` is the original format, a
``foxglove.RawImage`` 32FC1 rounded to 12 mantissa bits (relative error ≤
0.012 %, see :func:`round_mantissa`; ``depth_mantissa_bits=None`` keeps it
lossless); readers take both, so old records read, replay and compare as
before (a replay of one writes its new depth as log16, next to the old
channels carried over as they were).  Measured (``bench/record.py``, rendered
640x192 frames of JPEG + truth + RTS-Mono-XS depth): 137 against 364 KB per
frame, the truth map 6.6x and the model's 2.3x smaller (a network's depth has
texture above the code's 0.19 % step, which the code keeps); a demo-spec flight
(480x270): 125 against 464 KB per frame.  The price is the writer's CPU: PNG
deflate takes it from ~140 to ~70 frames/s of that frame.
Chunks are lz4 unless ``record.compression`` says ``zstd``: on the demo
flight's 32FC1 depth maps zstd packs 1.6x tighter (ratio 5.3 against 3.3) but
costs the writer thread ~1.7x the CPU (~190 against ~300 frames/s of image
+ two 480x270 depth maps), and on two cores that CPU is taken from inference:
replay ran 5-15 % slower with zstd in the same run.  Disk is the cheaper of
the two on a companion computer.

Reading (:class:`RecordReader`) streams the file record by record (mcap's
``StreamReader``) instead of trusting the summary, so an unfinished file — no
footer, a torn last chunk — reads up to its last complete chunk and says so
(``complete``, ``damage``).  :func:`recover` writes such a file out as a
finalized copy.

The package, one job a module:

==================  ===========================================================================
:mod:`.schema`      topic names, frame ids, JSON schemas, Foxglove message pieces
:mod:`.codecs`      camera images (JPEG/PNG) and depth maps (log16z, log16, 32FC1) to bytes and back
:mod:`.channels`    the Foxglove channels and messages written (record and live view alike)
:mod:`.writer`      :class:`RecordWriter`: the background writer thread and its failure report
:mod:`.failures`    a failed write's reason in words, said once (foxglove's per-message warnings kept quiet)
:mod:`.reader`      :class:`RecordReader`: frames and messages of a finished or unfinished file
:mod:`.recovery`    :func:`recover`: a cut file copied into a finalized one (``uavdepth repair``)
==================  ===========================================================================

Callers import from here (``from flights.record import RecordWriter``); the depth codecs' own names
(``DEPTH_MAX_REL_ERROR``, ``log16_metadata``, ...) from :mod:`flights.record.codecs`.
"""

from flights.record.codecs import decode_image, encode_image, round_mantissa
from flights.record.reader import (
    DecodedMessage,
    MessageDecoder,
    RawMessage,
    RecordedFrame,
    RecordReader,
    depth_from_msg,
    pose_from_msg,
)
from flights.record.recovery import recover
from flights.record.schema import (
    DEPTH_PREVIEW_HZ,
    FRAME_BODY,
    FRAME_CAMERA,
    FRAME_MAP,
    FRAME_WORLD,
    TOPIC_CALIBRATION,
    TOPIC_EVENTS,
    TOPIC_GPS,
    TOPIC_IMAGE,
    TOPIC_POSE,
    TOPIC_ROUTE,
    TOPIC_TELEMETRY,
    TOPIC_TF,
    TOPIC_TRUTH_DEPTH,
    TOPIC_TRUTH_POSE,
    depth_topic,
    model_of_topic,
    preview_topic,
    stats_topic,
)
from flights.record.writer import RecordWriter

__all__ = [
    "DEPTH_PREVIEW_HZ",
    "FRAME_BODY",
    "FRAME_CAMERA",
    "FRAME_MAP",
    "FRAME_WORLD",
    "TOPIC_CALIBRATION",
    "TOPIC_EVENTS",
    "TOPIC_ROUTE",
    "TOPIC_GPS",
    "TOPIC_IMAGE",
    "TOPIC_POSE",
    "TOPIC_TELEMETRY",
    "TOPIC_TF",
    "TOPIC_TRUTH_DEPTH",
    "TOPIC_TRUTH_POSE",
    "DecodedMessage",
    "MessageDecoder",
    "RawMessage",
    "RecordReader",
    "RecordWriter",
    "RecordedFrame",
    "decode_image",
    "depth_from_msg",
    "depth_topic",
    "encode_image",
    "model_of_topic",
    "pose_from_msg",
    "preview_topic",
    "recover",
    "round_mantissa",
    "stats_topic",
]
