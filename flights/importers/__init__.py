"""``uavdepth import``: records from flights made with other tools.

* **Video + MAVLink telemetry log (.tlog)** and **video + PX4 ULog (.ulg)** —
  the logs are read in :mod:`flights.importers.logs`, the video placed on the
  log's clock and written out in :mod:`flights.importers.video`.
* **KITTI raw** (a ``…_drive_NNNN_sync`` folder) — :mod:`flights.importers.kitti_raw`
  (the layout, calibration and projection live in :mod:`flights.kitti`,
  shared with ``uavdepth eval``).

``from flights.importers import ...`` is the public API; the submodules are
how it is organised.
"""

from flights.importers.cli import import_from_args
from flights.importers.kitti_raw import R_FRD_FLU, import_kitti, kitti_attitude
from flights.importers.logs import FlightLog, read_log, read_tlog, read_ulog
from flights.importers.video import import_video

__all__ = [
    "R_FRD_FLU",
    "FlightLog",
    "import_from_args",
    "import_kitti",
    "import_video",
    "kitti_attitude",
    "read_log",
    "read_tlog",
    "read_ulog",
]
