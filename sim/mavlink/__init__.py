"""The vehicle's MAVLink 2 endpoint, speaking like PX4 SITL (pymavlink's common dialect), or as ArduCopter.

Links: two UDP links, as PX4 SITL has: "API" (default 14540, for MAVSDK/offboard code) and "GCS"
(default 14550, for QGroundControl).  Each binds an ephemeral port on ``bind`` and sends to
``bind:port`` (PX4's ``udpout``); clients listen there (``udpin://127.0.0.1:14540``) and reply to the
source address.  Optionally a serial line (a pseudo-terminal or a tty device: a flight controller's TELEM
port, for hardware-in-the-loop) and a TCP server (ArduPilot SITL's 5760), both at the API's rates.
Sysid 1 (MAV_SYS_ID), compid 1 (autopilot).  MAVLink 2 signing when given a key.

Timing: HEARTBEAT at 1 Hz of *wall* time (MAVSDK drops a link after 3 s of wall time without one,
whatever the sim speed); every other stream runs on sim time at PX4-like rates (:data:`API_RATES`,
:data:`GCS_RATES`; changeable with SET_MESSAGE_INTERVAL), and every ``time_boot_ms``/``time_usec`` is sim
time since sim start, so companion code can align telemetry with camera frames stamped on the same
clock.  Pose messages carry the *estimate*; HIL_STATE_QUATERNION carries truth.

Robustness: every incoming datagram is parsed in robust mode and handled inside ``try``; an unknown
command gets COMMAND_ACK UNSUPPORTED, bad parameters DENIED, a bad mission item a MISSION_ACK with the
MAV_MISSION error naming the field; nothing raises into the sim loop.

Parameters: INT32 values travel bytewise in the float field (PX4's encoding, announced with
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); a PARAM_SET whose bytewise reading is not a valid value is
tried as a C cast, so pymavlink scripts that send ``2.0`` for an INT32 work too.

The modules, one job each::

    transports.py        the byte carriers: UDP, serial line, TCP server
    link.py              one link: transport, parser, stream rates, signing; the default rates
    dispatch.py          incoming messages to handlers by type, commands by MAV_CMD (unknown: UNSUPPORTED)
    commands.py          the MAV_CMD handlers, SET_MODE and offboard setpoints
    mission_protocol.py  mission / fence / rally upload (with item validation), download, clear, set current
    parameters.py        the parameter protocol and its value encoding
    telemetry.py         one builder per telemetry message, from snapshots
    flavours.py          what changes when it speaks as ArduCopter (modes, mission item 0 = home, parameters)
    endpoint.py          MavlinkEndpoint: the links serviced by the sim loop
"""

import os

# pymavlink.mavutil (used by the flavours) picks MAVLink 1 unless this is set before its import
os.environ.setdefault("MAVLINK20", "1")

from sim.mavlink.endpoint import MavlinkEndpoint  # noqa: E402
from sim.mavlink.flavours import FLAVOURS, Flavour  # noqa: E402
from sim.mavlink.link import API_RATES, GCS_RATES, Link, signing_key_from_passphrase  # noqa: E402
from sim.mavlink.mission_protocol import validate_item  # noqa: E402
from sim.mavlink.telemetry import BatterySnapshot, EstimateSnapshot, Snapshot, TruthSnapshot  # noqa: E402
from sim.mavlink.transports import BAUD_RATES, SerialTransport, TcpServerTransport, UdpTransport  # noqa: E402

__all__ = [
    "API_RATES",
    "BAUD_RATES",
    "FLAVOURS",
    "GCS_RATES",
    "BatterySnapshot",
    "EstimateSnapshot",
    "Flavour",
    "Link",
    "MavlinkEndpoint",
    "SerialTransport",
    "Snapshot",
    "TcpServerTransport",
    "TruthSnapshot",
    "UdpTransport",
    "signing_key_from_passphrase",
    "validate_item",
]
