"""The base of every navigator mode: entered with ``on_activation()``, run with ``on_active(dt) -> Setpoint``.

As PX4's ``NavigatorMode`` (src/modules/navigator/navigator_mode.h): the
navigator calls :meth:`on_activation` once when the mode is entered and
:meth:`on_active` every 50 Hz tick while it is the active mode, in the air
or spinning up on the ground.  A mode keeps its own state on itself; what
modes hand to one another (the point to hold, the mission speed) lives on the
:class:`~sim.autopilot.navigator.Navigator`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sim.control import Setpoint

if TYPE_CHECKING:
    from sim.autopilot.navigator.navigator import Navigator


class NavigatorMode:
    def __init__(self, nav: Navigator):
        self.nav = nav
        self.status = nav.status
        self.est = nav.est
        self.params = nav.params

    def on_activation(self) -> None:
        """Called once when the mode is entered."""

    def on_active(self, dt: float) -> Setpoint:
        """Called every 50 Hz tick while the mode flies: the setpoint for the position controller."""
        raise NotImplementedError

    def idles_on_ground(self) -> bool:
        """On the ground and armed: whether the motors idle (True) rather than fly this mode."""
        return False
