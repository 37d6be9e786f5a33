"""Routes each incoming MAVLink message to its handler by message type, and each command to its handler by MAV_CMD.

A message for another system, or a command for another component, is dropped; a message type without a
handler is ignored (MANUAL_CONTROL, SYSTEM_TIME, REQUEST_DATA_STREAM, ..., as PX4 mostly does); a command
without a handler is answered COMMAND_ACK UNSUPPORTED.  Every command gets exactly one COMMAND_ACK, then
the message its handler asked to send after it (REQUEST_MESSAGE's answer), if any.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as M

from sim.mavlink.link import COMPID, SYSID, Link

# handler(endpoint, link, msg); the endpoint is sim.mavlink.endpoint.MavlinkEndpoint
MessageHandler = Callable[..., None]
# handler(endpoint, link, command) -> MAV_RESULT
CommandHandler = Callable[..., int]


@dataclass
class Command:
    """A COMMAND_LONG or COMMAND_INT as one thing: its MAV_CMD and seven parameters (x/y/z as params 5-7)."""

    msg: object
    command: int
    params: list
    is_int: bool = False  # COMMAND_INT: params 5 and 6 are degE7 integers
    frame: int = 0  # COMMAND_INT's frame (COMMAND_LONG has none)
    then: int | None = field(default=None)  # a message id the handler wants sent after the ACK

    def latlon(self, i: int) -> float:
        """Param ``i`` (0-based) as degrees: COMMAND_INT carries degE7 integers (0 or INT32_MAX: none), COMMAND_LONG
        degrees."""
        v = self.params[i]
        if self.is_int:
            return math.nan if v in (0, 0x7FFFFFFF) else v * 1e-7
        return float(v)


class Dispatcher:
    """Handlers by message type name (``"PARAM_SET"``) and by MAV_CMD number."""

    def __init__(self, messages: dict[str, MessageHandler], commands: dict[int, CommandHandler]):
        self.messages = {"COMMAND_LONG": self._command_long, "COMMAND_INT": self._command_int, **messages}
        self.commands = dict(commands)

    def handle(self, ep, lk: Link, msg) -> None:
        handler = self.messages.get(msg.get_type())
        if handler is None:
            return
        if getattr(msg, "target_system", 0) not in (0, SYSID):  # HEARTBEAT has no target: always taken
            return
        handler(ep, lk, msg)

    def command(self, ep, lk: Link, c: Command) -> None:
        if getattr(c.msg, "target_component", 0) not in (0, COMPID):
            return
        handler = self.commands.get(c.command)
        result = M.MAV_RESULT_UNSUPPORTED if handler is None else handler(ep, lk, c)
        lk.send(M.MAVLink_command_ack_message(c.command, result, 0, 0, c.msg.get_srcSystem(), c.msg.get_srcComponent()))
        if c.then is not None:
            out = ep.message(c.then)
            if out is not None:
                lk.send(out)

    def _command_long(self, ep, lk: Link, msg) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self.command(ep, lk, Command(msg, msg.command, p, False))

    def _command_int(self, ep, lk: Link, msg) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        self.command(ep, lk, Command(msg, msg.command, p, True, frame=msg.frame))
