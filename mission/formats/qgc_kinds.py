"""Which QGroundControl documents, and plans for which vehicles, the ``.plan`` reader takes.

Refused, each naming what the file is and what to do: QGC's old ``.mission``
JSON (``fileType: Mission``, or none, with its items at the top level: what
QGC wrote before ``.plan``); a version-1 mission layout; and a plan whose
``vehicleType`` (a MAVLink ``MAV_TYPE``) is not a multicopter — a fixed wing,
VTOL, rover, boat or sub takes off, turns and lands in ways a copter does not.
"""

from __future__ import annotations

import json

from flights.common.errors import UserError

ARDUPILOT_FIRMWARE = 3  # MAV_AUTOPILOT_ARDUPILOTMEGA: the plan is flown with ArduPilot's semantics
# MAV_TYPE values a multicopter plan may carry (0: QGC's offline "generic", 4: a helicopter flies as a copter).
MULTICOPTER_TYPES = {0, 2, 3, 4, 13, 14, 15, 29, 35}
VEHICLE_NAMES = {1: "fixed wing", 10: "ground rover", 11: "surface boat", 12: "submarine", 16: "flapping wing"}
VEHICLE_NAMES.update({k: "VTOL" for k in range(19, 26)})


def _show(v) -> str:
    try:
        return json.dumps(v)[:40]
    except (TypeError, ValueError):
        return repr(v)[:40]


def check_document(source: str, doc: dict) -> None:
    """Refuse QGC's ``.mission`` format, naming it (the ``.plan`` checks name anything else)."""
    ftype = doc.get("fileType")
    if ftype == "Mission" or (ftype is None and ("items" in doc or "MAV_AUTOPILOT" in doc or "complexItems" in doc)):
        raise UserError(
            f"{source}: this is QGroundControl's old .mission format (version {_show(doc.get('version'))}, "
            f"{'fileType Mission' if ftype else 'no fileType'}), which .plan replaced; uavdepth reads .plan — "
            "open the file in QGroundControl and save it as a .plan"
        )


def check_mission(source: str, mission: dict) -> None:
    """Refuse a version-1 mission layout, and a plan for a vehicle that does not fly as a multicopter does."""
    if mission.get("version") == 1:  # QGC's first layout: complex items apart, home as an item
        raise UserError(
            f"{source}: mission.version: 1 is QGroundControl's version-1 mission layout, which uavdepth does not "
            "read — open the file in QGroundControl and save it again (it writes version 2)"
        )
    kind = mission.get("vehicleType")
    if kind is None:
        return
    if isinstance(kind, bool) or not isinstance(kind, int):
        raise UserError(f"{source}: mission.vehicleType: expected an integer (a MAV_TYPE), got {_show(kind)}")
    if kind in MULTICOPTER_TYPES:
        return
    name = VEHICLE_NAMES.get(kind, f"MAV_TYPE {kind}")
    raise UserError(
        f"{source}: mission.vehicleType: {_show(kind)} is a plan for a {name}, not a multicopter — its take-offs, "
        "turns and landings are not what a copter flies; plan it again in QGroundControl for a multi-rotor"
    )
