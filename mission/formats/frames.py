"""Altitude frames of imported items: the ``_INT`` twins, and altitudes above terrain.

A route's altitudes are above home or AMSL (:mod:`mission.route`); there is
no terrain model.  An item that flies a height above terrain
(``MAV_FRAME_GLOBAL_TERRAIN_ALT(_INT)``, or a QGC item with ``AltitudeMode``
3, "calculated above terrain", whose AMSL altitude QGC never got) is
therefore refused with a message that says so, unless the user chooses
``--terrain flat``: the ground is flat at home's altitude, so "above
terrain" is "above home".  Reading such a height as 0 m AMSL (or dropping
the item's position) would fly the vehicle into the ground.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from flights.common.errors import UserError
from mission.mavlink import FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, MavItem

TERRAIN_CHOICES = ("flat",)
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_TERRAIN, FRAME_TERRAIN_INT = 5, 6, 10, 11
_SAME = {FRAME_GLOBAL_INT: FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT}
TERRAIN_FRAMES = {FRAME_TERRAIN, FRAME_TERRAIN_INT}


def check_terrain(terrain: str | None) -> None:
    if terrain is not None and terrain not in TERRAIN_CHOICES:
        raise UserError(f"--terrain {terrain}: unknown terrain model; use {', '.join(TERRAIN_CHOICES)}")


def no_terrain(height: float, why: str) -> str:
    """Why an above-terrain altitude cannot be flown without terrain data, and what to do."""
    return (
        f"altitude {height:g} m is above terrain ({why}); uavdepth has no terrain data to tell its height "
        "above home — save the plan with relative or AMSL altitudes, or give --terrain flat "
        "(the ground flat at home's altitude)"
    )


def resolve_frames(mav: list[MavItem], terrain: str | None, where: Callable[[int], str]) -> list[MavItem]:
    """``mav`` with ``_INT`` frames as their float twins and terrain frames resolved (``where(k)`` names item k)."""
    check_terrain(terrain)
    out = []
    for k, m in enumerate(mav):
        if m.frame in _SAME:
            m = dataclasses.replace(m, frame=_SAME[m.frame])
        elif m.frame in TERRAIN_FRAMES:
            if terrain is None:
                raise UserError(f"{where(k)}: {no_terrain(m.z, f'frame {m.frame}, MAV_FRAME_GLOBAL_TERRAIN_ALT')}")
            m = dataclasses.replace(m, frame=FRAME_GLOBAL_RELATIVE_ALT)  # flat: above terrain is above home
        out.append(m)
    return out
