"""flights: a flight as a whole — the spec, running it, the record (MCAP), replay, compare, and the CLI.

::

    from flights import fly, FlightOptions, RecordReader, replay, run_compare
    rec = RecordReader("out/demo/record.mcap")        # reads finished and unfinished records
    for frame in rec.frames(): frame.image, frame.depths, frame.pose, frame.truth_depth
    replay("out/demo/record.mcap", ["litemono"], "out/demo/replayed.mcap")
    run_compare("out/demo/replayed.mcap", out_dir="out/demo/report")

The public API is loaded lazily (PEP 562): ``flights.common`` is imported by
every package, and importing it must not pull in the flight pipeline (nor
``mission``, which would be circular).
"""

from flights.common.lazy import lazy_getattr

_API = {
    "FlightSpec": "flights.spec",
    "load_spec": "flights.spec",
    "parse_spec": "flights.spec",
    "load_demo_spec": "flights.spec",
    "RecordWriter": "flights.record",
    "RecordReader": "flights.record",
    "recover": "flights.record",
    "PoseBuffer": "flights.poses",
    "open_camera": "flights.camera",
    "PerceptionWorker": "flights.perception_worker",
    "FlightOptions": "flights.fly",
    "FlightEnd": "flights.flight",
    "fly": "flights.fly",
    "replay": "flights.replay",
    "compare": "flights.compare",
    "run_compare": "flights.compare",
    "evaluate": "flights.evaluate",
    "run_demo": "flights.demo",
    "import_video": "flights.importers",
    "import_kitti": "flights.importers",
}

__all__ = sorted(_API)
__getattr__ = lazy_getattr(__name__, _API)
