"""The ``uavdepth`` subcommands of the sim package: ``sim`` (run the simulated vehicle) and ``render``.

``sim`` runs like PX4 SITL: MAVLink on UDP 14540 (API) and 14550 (GCS).
With ``--camera`` it also serves the camera stream (see :mod:`sim.camera_stream`,
whose ``add_camera_arguments`` / ``attach_camera`` this module calls).
``render`` writes one RGB + depth view of a procedural world.
"""

from __future__ import annotations


def register(subparsers) -> None:
    _register_sim(subparsers)
    _register_render(subparsers)


# --- uavdepth sim ------------------------------------------------------------


def _register_sim(subparsers) -> None:
    """Owned by the vehicle/autopilot work (issue 3)."""


# --- uavdepth render ---------------------------------------------------------


def _register_render(subparsers) -> None:
    """Owned by the world/camera work (issue 5)."""
