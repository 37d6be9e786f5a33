"""The flight spec: one YAML document describing a whole flight, validated into typed objects.

Sections: ``mission`` (owned by :mod:`mission.spec`), ``vehicle``, ``camera``,
``perception`` and ``record``.  Every key has a default except the mission's
home, so a spec says only what differs.  The embedded default lives in
``flights/specs/demo.yaml`` (commented) and is what ``make demo`` flies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

from flights.common.config import Located, build, parse_yaml, read_text_file
from flights.common.errors import UserError
from flights.common.frames import CameraMount
from flights.common.types import (
    DEFAULT_CAMERA_HEIGHT,
    DEFAULT_CAMERA_HFOV_DEG,
    DEFAULT_CAMERA_PITCH_DEG,
    DEFAULT_CAMERA_WIDTH,
    Intrinsics,
)
from flights.record.schema import DEPTH_PREVIEW_HZ
from mission.spec import MissionSpec

# The demo's city: flights/specs/demo.yaml follows its streets, and it is kept out of training
# (flights.training_data.HELDOUT_WORLD) so the shipped models are scored on a city they never saw.
DEMO_WORLD_SEED = 7


@dataclass(frozen=True)
class SimOptions:
    """Options of the simulated vehicle, as for ``uavdepth sim``."""

    speed: float = field(default=1.0, metadata={"range": (0.1, 1000)})  # × real time
    lockstep: bool = False  # sim time waits for the renderer, the camera stream and fly's depth worker
    wind: str | None = None  # "SPEED@DIR_DEG", e.g. "4@270" (from the west)
    gusts: bool = True
    seed: int = 0
    world_seed: int = DEMO_WORLD_SEED
    faults: tuple[str, ...] = ()  # "NAME@T" (T s from sim start) or "NAME@arm+T" (from arming): "gps-loss@arm+40"
    flavour: Literal["px4", "ardupilot"] = "px4"  # how the sim shows on the wire (sim.mavlink.flavours)
    # where the estimator's local frame has its origin, "N,E" metres from home (a real PX4: the first GPS fix)
    estimator_origin: str = "0,0"

    def __post_init__(self) -> None:
        # Checked here, by the sim's own parsers, so that `uavdepth spec` refuses what the sim child would
        # (a bad wind or fault used to surface in `fly` as the child's traceback).
        from sim.cli import parse_estimator_origin
        from sim.faults import parse_fault
        from sim.wind import parse_wind

        try:
            if self.wind:
                parse_wind(self.wind)
            for f in self.faults:
                parse_fault(f)
            parse_estimator_origin(self.estimator_origin)
        except UserError as err:
            for option in ("wind", "fault", "estimator-origin"):
                err = str(err).replace(f"--{option} ", f"{option.replace('-', '_')} ", 1)
            raise ValueError(err) from None


@dataclass(frozen=True)
class VehicleSpec:
    """How to reach the vehicle: a MAVLink URL for a real one, or ``sim`` options."""

    connect: str = "udpin://0.0.0.0:14540"
    sim: SimOptions | None = SimOptions()
    connect_timeout: float = field(default=20.0, metadata={"range": (0.5, 600)})


@dataclass(frozen=True)
class MountSpec:
    """Camera position in body FRD metres and orientation in degrees (pitch negative looks down)."""

    x: float = 0.15
    y: float = 0.0
    z: float = 0.05
    pitch_deg: float = field(default=DEFAULT_CAMERA_PITCH_DEG, metadata={"range": (-90, 90)})
    yaw_deg: float = field(default=0.0, metadata={"range": (-180, 180)})
    roll_deg: float = field(default=0.0, metadata={"range": (-180, 180)})

    def mount(self) -> CameraMount:
        return CameraMount(
            (self.x, self.y, self.z),
            math.radians(self.pitch_deg),
            math.radians(self.yaw_deg),
            math.radians(self.roll_deg),
        )


@dataclass(frozen=True)
class IntrinsicsSpec:
    fx: float = field(metadata={"range": (1, 1e5)})
    fy: float = field(metadata={"range": (1, 1e5)})
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class CameraSpec:
    """``source``: ``sim`` (the simulator's stream), a device index, a video file, or an RTSP/GStreamer URL."""

    source: str | int = "sim"
    width: int = field(default=DEFAULT_CAMERA_WIDTH, metadata={"range": (16, 8192)})
    height: int = field(default=DEFAULT_CAMERA_HEIGHT, metadata={"range": (16, 8192)})
    hfov_deg: float = field(
        default=DEFAULT_CAMERA_HFOV_DEG, metadata={"range": (10, 170)}
    )  # used when no intrinsics are given
    intrinsics: IntrinsicsSpec | None = None
    # an OpenCV or ROS camera_info YAML (`uavdepth calibrate` writes one), scaled to width x height
    calibration: str | None = None
    rate_hz: float = field(default=15.0, metadata={"range": (0.1, 240)})
    fourcc: str | None = None  # a V4L2 device's pixel format, e.g. MJPG or YUYV (devices are also asked for size/rate)
    mount: MountSpec = MountSpec()

    def __post_init__(self) -> None:
        if self.calibration is not None and self.intrinsics is not None:
            raise ValueError("camera: give intrinsics or calibration, not both")
        if self.fourcc is not None and not (len(self.fourcc) == 4 and self.fourcc.isascii()):
            raise ValueError(f"camera.fourcc {self.fourcc!r}: four ASCII characters, e.g. MJPG or YUYV")

    def camera_intrinsics(self) -> Intrinsics:
        if self.calibration is not None:
            from flights.calibrate import read_calibration

            return read_calibration(self.calibration, self.width, self.height)
        if self.intrinsics is None:
            return Intrinsics.from_hfov(self.width, self.height, math.radians(self.hfov_deg))
        i = self.intrinsics
        return Intrinsics(self.width, self.height, i.fx, i.fy, i.cx, i.cy, tuple(i.distortion))


@dataclass(frozen=True)
class PerceptionSpec:
    """Which depth models run on every frame; ``[]`` (or ``--models none``) records frames only."""

    models: tuple[str, ...] = ("rtsmono-xs",)
    # (width, height) every model runs at; null: each model at its card's input.size, which for a trained
    # built-in is the size of its shipped ONNX (runs without torch; another size is exported, needing torch).
    input_size: tuple[int, int] | None = None
    backend: Literal["auto", "onnxruntime", "openvino", "cuda", "tensorrt"] = "auto"
    providers: tuple[str, ...] = ()  # ONNX Runtime providers; empty = CPU
    # fp16: TensorRT engines in half precision (backend tensorrt); bf16: OpenVINO on CPUs with bf16 units
    precision: Literal["auto", "fp32", "bf16", "fp16"] = "auto"
    threads: int = field(default=2, metadata={"range": (1, 256)})
    max_rate_hz: float | None = field(default=None, metadata={"range": (0.1, 1000)})

    def __post_init__(self) -> None:
        if self.input_size is None:
            return
        from perception.registry import check_size

        w, h = self.input_size
        if w % 16 or h % 16 or w <= 0 or h <= 0:
            raise ValueError(f"input_size {w}x{h} must be positive multiples of 16")
        try:
            check_size(w, h, "input_size")
        except UserError as err:
            raise ValueError(str(err)) from None


@dataclass(frozen=True)
class RecordSpec:
    out: str = "out/flight"
    channels: tuple[str, ...] = ("all",)  # topic patterns to record (fnmatch: "/camera/*", "/pose"), or "all"
    image_encoding: Literal["jpeg", "png"] = "jpeg"
    jpeg_quality: int = field(default=90, metadata={"range": (1, 100)})
    every_n: int = field(default=1, metadata={"range": (1, 100000)})  # record every Nth frame
    compression: Literal["lz4", "zstd", "none"] = "lz4"  # MCAP chunks: zstd ~1.6x smaller, ~1.7x the writer CPU
    # depth channels, all but 32FC1 a log code with <= 0.095 % error: log16z = zstd of its planar residuals (the
    # smallest); log16 = 16-bit PNG (1.8x log16z's bytes; Foxglove shows it, grey); 32FC1 = float RawImage (~4x)
    depth_codec: Literal["log16z", "log16", "32FC1"] = "log16z"
    # a colourised JPEG of each depth channel this often (Hz of flight time; 0: none), for Foxglove's image panel
    depth_preview_hz: float = field(default=DEPTH_PREVIEW_HZ, metadata={"range": (0.0, 100.0)})
    # what the vehicle is told when the record cannot be written (a full disk): the flight ends either way
    on_failure: Literal["rtl", "hold"] = "rtl"


@dataclass(frozen=True)
class FlightSpec:
    mission: MissionSpec
    vehicle: VehicleSpec = VehicleSpec()
    camera: CameraSpec = CameraSpec()
    perception: PerceptionSpec = PerceptionSpec()
    record: RecordSpec = RecordSpec()
    name: str = "flight"
    source: str = field(default="<string>", compare=False)  # where it was loaded from
    text: str = field(default="", compare=False, repr=False)  # the YAML as written, for the record


def _from_located(doc: Located, text: str) -> FlightSpec:
    if not isinstance(doc.data, dict):
        raise UserError(f"{doc.source}: a flight spec must be a YAML mapping with a 'mission:' section")
    data = {k: v for k, v in doc.data.items() if k not in ("source", "text")}
    spec = build(FlightSpec, data, doc)
    return FlightSpec(
        spec.mission, spec.vehicle, spec.camera, spec.perception, spec.record, spec.name, doc.source, text
    )


def load_spec(path: str | Path) -> FlightSpec:
    """Load and validate a flight spec file; errors name the file, key path and line."""
    return parse_spec(read_text_file(path), str(path))


def parse_spec(text: str, source: str = "<string>") -> FlightSpec:
    return _from_located(parse_yaml(text, source), text)


def demo_spec_path() -> Path:
    """The embedded default spec (package data)."""
    return Path(str(resources.files("flights") / "specs" / "demo.yaml"))


def load_demo_spec() -> FlightSpec:
    return load_spec(demo_spec_path())
