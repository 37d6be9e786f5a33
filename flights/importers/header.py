"""The metadata every imported record opens with."""

from __future__ import annotations

from flights.common import frames as fr
from flights.common.types import Intrinsics
from flights.provenance import software_versions, utc_now
from flights.record import RecordWriter


def write_header(w: RecordWriter, kind: str, source: str, intr: Intrinsics, mount: fr.CameraMount, extra=None):
    w.write_metadata("uavdepth", {"kind": kind, "source": source, "created": utc_now(), "clock": "log", **(extra or {})})  # fmt: skip
    w.write_metadata("software", software_versions())
    w.write_metadata("camera", {
        "intrinsics": intr.to_dict(),
        "mount": mount.to_dict(),
    })  # fmt: skip
