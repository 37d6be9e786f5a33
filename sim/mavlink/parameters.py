"""The parameter protocol: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET and how values are encoded.

PX4: INT32 values travel bytewise in the float field (announced with
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); a PARAM_SET whose bytewise reading is not a valid value is
tried as a C cast, so pymavlink scripts that send ``2.0`` for an INT32 work too.  ArduPilot: the flavour's
aliases (ArduPilot names and units), values C-cast to float.  An unknown name gets no answer (the client
times out), as both autopilots do.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as M

from sim.params import DEFS


def param_name(raw) -> str:
    """A PARAM_* message's param_id as text (NUL-padded bytes or str)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()


def names(ep) -> list[str]:
    """The parameters in the order the vehicle lists them (the flavour's names)."""
    return ep.flavour.params(ep.ap.params.names())


def value_message(ep, name: str, index: int, count: int):
    """PARAM_VALUE for ``name`` (a flavour's name), encoded as the flavour encodes."""
    params = ep.ap.params
    alias = ep.flavour.param_aliases.get(name)
    if alias is not None:  # ArduPilot: its name and unit, the value C-cast to float
        v = alias.from_px4(params[alias.px4])
        ptype = M.MAV_PARAM_TYPE_INT8 if alias.values else M.MAV_PARAM_TYPE_REAL32
        return M.MAVLink_param_value_message(name.encode(), float(v), ptype, count, index)
    d = DEFS[name]
    v = params[name]
    if d.kind is int:
        fv = struct.unpack("<f", struct.pack("<i", int(v)))[0]
        ptype = M.MAV_PARAM_TYPE_INT32
    else:
        fv, ptype = float(v), M.MAV_PARAM_TYPE_REAL32
    return M.MAVLink_param_value_message(name.encode(), fv, ptype, count, index)


def request_list(ep, lk, msg) -> None:
    listed = names(ep)
    for i, name in enumerate(listed):
        lk.send(value_message(ep, name, i, len(listed)))


def request_read(ep, lk, msg) -> None:
    listed = names(ep)
    if msg.param_index < 0:
        name = param_name(msg.param_id)
    else:
        name = listed[msg.param_index] if msg.param_index < len(listed) else None
    if name in listed:
        lk.send(value_message(ep, name, listed.index(name), len(listed)))


def param_set(ep, lk, msg) -> None:
    """Set a parameter and answer with its value (the old one where the new one is refused: out of range, NaN)."""
    name = param_name(msg.param_id)
    params = ep.ap.params
    aliases = ep.flavour.param_aliases
    if aliases:
        alias = aliases.get(name)
        if alias is None:
            return  # an unknown name: no answer, the client times out (as both autopilots do)
        value = alias.to_px4(msg.param_value)
        if value is not None and math.isfinite(value):
            d = DEFS[alias.px4]
            params.set(alias.px4, round(value) if d.kind is int else value)
        listed = names(ep)
        lk.send(value_message(ep, name, listed.index(name), len(listed)))
        return
    d = DEFS.get(name)
    if d is None:
        return  # PX4 stays silent for an unknown name; the client times out
    value = msg.param_value
    if d.kind is int:
        as_int = struct.unpack("<i", struct.pack("<f", value))[0]
        if not params.set(name, as_int):
            params.set(name, value)  # a C-cast sender
    else:
        params.set(name, value)  # out of range / NaN: refused; the reply carries the old value
    listed = params.names()
    lk.send(value_message(ep, name, listed.index(name), len(listed)))


MESSAGES = {"PARAM_REQUEST_LIST": request_list, "PARAM_REQUEST_READ": request_read, "PARAM_SET": param_set}
