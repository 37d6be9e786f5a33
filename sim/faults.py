"""Fault injection specs: ``NAME[:ARG][@T]`` strings parsed into :class:`Fault` (light: no JSBSim import).

Kept apart from the simulator so a flight spec can be checked (``uavdepth spec``) without starting one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flights.common.errors import UserError

FAULTS = ("gps-loss", "motor-failure", "battery-drop", "link-loss")


@dataclass(frozen=True)
class Fault:
    name: str
    arg: float | None = None
    at_s: float | None = None
    after_arming: bool = False  # at_s counts from the vehicle's first arming, not from sim start


def parse_fault(spec: str) -> Fault:
    """'NAME[:ARG][@T]' -> Fault, e.g. gps-loss@40, motor-failure:3@20, battery-drop:0.1@60, link-loss:30@10.

    T is seconds of sim time from sim start (the sim's clock starts at 0 when it does, long before anyone
    arms); ``@arm+T`` counts T from the vehicle's first arming instead (motor-failure:3@arm+30).  ARG: the motor (1..8); the fraction of charge left; the length of the link loss in
    *wall* seconds (GCS link loss is judged on wall-clock heartbeats, so its length is too; no ARG:
    for good).  gps-loss has no ARG: the receiver stays lost.
    """
    text = spec.strip()
    at = None
    after_arming = False
    if "@" in text:
        text, at_s = text.rsplit("@", 1)
        at_s = at_s.strip()
        if at_s.startswith("arm+"):
            after_arming, at_s = True, at_s[4:]
        try:
            at = float(at_s)
        except ValueError:
            raise UserError(
                f"--fault {spec!r}: the time after '@' must be seconds of sim time from sim start (gps-loss@40) "
                "or from arming (gps-loss@arm+40)"
            ) from None
        if not math.isfinite(at) or at < 0:
            raise UserError(f"--fault {spec!r}: the time must be >= 0 s")
    name, _, arg_s = text.partition(":")
    if " " in name:  # "motor-failure 3"
        name, arg_s = name.split(None, 1)
    if name not in FAULTS:
        raise UserError(f"--fault {spec!r}: unknown fault {name!r}; choose from {', '.join(FAULTS)}")
    arg = None
    if arg_s:
        try:
            arg = float(arg_s)
        except ValueError:
            raise UserError(f"--fault {spec!r}: {arg_s!r} is not a number") from None
    if name == "motor-failure" and arg is not None and (arg != int(arg) or not 1 <= arg <= 8):
        raise UserError(f"--fault {spec!r}: the motor number must be 1..8")
    if name == "battery-drop" and arg is not None and not 0 <= arg <= 1:
        raise UserError(f"--fault {spec!r}: battery-drop takes the fraction left, 0..1 (e.g. battery-drop:0.1)")
    return Fault(name, arg, at, after_arming)
