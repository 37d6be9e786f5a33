"""Fleets: sweeps of simulated flights, replays and comparisons over many records, on Ray.

* :mod:`flights.fleet.sweep` — a sweep file: a base spec and the overrides that make it many flights;
* :mod:`flights.fleet.batch` — ``uavdepth batch``: each flight one Ray task, resumable;
* :mod:`flights.fleet.fanout` — ``replay`` / ``compare`` over many records, one task per record;
* :mod:`flights.fleet.report` — the fleet report: per flight, overall with CIs, by sweep factor;
* :mod:`flights.fleet.engine` — starting or joining Ray, and the progress board;
* :mod:`flights.fleet.view` — the terminal view of a batch.

Ray is imported only by the commands that use it.
"""

from flights.fleet.batch import FlightResult, run_batch
from flights.fleet.fanout import RecordResult, compare_many, find_records, replay_many
from flights.fleet.report import write_fleet_report
from flights.fleet.sweep import FlightJob, Sweep, load_sweep

__all__ = ["FlightJob", "FlightResult", "RecordResult", "Sweep", "compare_many", "find_records", "load_sweep",
           "replay_many", "run_batch", "write_fleet_report"]  # fmt: skip
