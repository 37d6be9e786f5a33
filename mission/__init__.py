"""mission: what to fly (routes, planners, validation, file formats) and how to make an autopilot fly it.

Public API::

    from mission import Route, route_from_spec, plan_route, load_route, save_route
    from mission.validate import validate_route
    from mission.autopilot import Autopilot

Heavier modules (shapely planners, file formats, MAVSDK) load on first use.
"""

from flights.common.lazy import lazy_getattr
from mission.route import Route
from mission.spec import Home, MissionSpec

_LAZY = {
    "route_from_spec": "mission.plan",
    "plan_route": "mission.plan",
    "load_route": "mission.formats",
    "save_route": "mission.formats",
    "validate_route": "mission.validate",
}
__getattr__ = lazy_getattr(__name__, _LAZY)


__all__ = [
    "Home",
    "MissionSpec",
    "Route",
    "load_route",
    "plan_route",
    "route_from_spec",
    "save_route",
    "validate_route",
]
