"""Our YAML route file: a flight spec's ``mission:`` section with every planner expanded.

Written as ``mission: {home, route: [items with lat/lon], geofence, rally, limits}``,
so an exported route is also a valid flight spec (all other sections
default).  Keys equal to their defaults are left out; floats are written
exactly (``repr``).  Read back through :mod:`flights.common.config`, so a bad
value names the file, line and key path.  Reading accepts a whole flight
spec (only its ``mission:`` section is used) or a bare mission mapping
(``home:`` at the top).
"""

from __future__ import annotations

from pathlib import Path

import yaml

from flights.common.config import Located, build, load_yaml, parse_yaml, to_plain
from flights.common.errors import UserError
from mission.route import Route
from mission.spec import Home, MissionSpec


def route_to_spec(route: Route) -> MissionSpec:
    return MissionSpec(
        home=Home(route.home.lat, route.home.lon, route.home.alt),
        route=tuple(route.items),
        cruise_speed=route.cruise_speed,
        max_speed=route.max_speed,
        min_alt=route.min_alt,
        geofence=route.geofence,
        rally=route.rally,
        endurance=route.endurance,
        reserve=route.reserve,
        accel=route.accel,
        climb_rate=route.climb_rate,
        descent_rate=route.descent_rate,
        command_cruise=False,  # the route's items are already what is flown
    )


class _Dumper(yaml.SafeDumper):
    pass


def _flow_small(dumper, data):
    # Items and points on one line each keeps a route file readable.
    flow = all(not isinstance(v, (dict, list)) for v in data.values()) if isinstance(data, dict) else True
    return dumper.represent_mapping("tag:yaml.org,2002:map", data, flow_style=flow and len(data) <= 12)


def _flow_list(dumper, data):
    flow = all(not isinstance(v, (dict, list)) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(dict, _flow_small)
_Dumper.add_representer(list, _flow_list)


def dumps_yaml(route: Route) -> str:
    body = to_plain(route_to_spec(route), drop_defaults=True)
    body["home"] = {"lat": route.home.lat, "lon": route.home.lon, "alt": route.home.alt}
    doc = {"name": route.name} if route.name else {}
    doc["mission"] = body
    head = "# uavdepth route: planners expanded, positions as lat/lon, altitudes in metres above home.\n"
    return head + yaml.dump(doc, Dumper=_Dumper, sort_keys=False, width=200)


def write_yaml(route: Route, path: str | Path) -> None:
    Path(path).write_text(dumps_yaml(route), encoding="utf-8")


def mission_spec_from(doc: Located) -> tuple[MissionSpec, str]:
    """The MissionSpec in a parsed YAML document (a flight spec or a bare mission) and its name."""
    data = doc.data
    if not isinstance(data, dict):
        raise UserError(f"{doc.source}: expected a YAML mapping with a 'mission:' section (or 'home:' and 'route:')")
    name = data.get("name") if isinstance(data.get("name"), str) else Path(doc.source).stem
    if "mission" in data:
        return build(MissionSpec, data["mission"], doc, "mission"), name
    if "home" in data:
        return build(MissionSpec, {k: v for k, v in data.items() if k != "name"}, doc, ""), name
    raise doc.error("mission", "required key is missing (a flight spec needs a 'mission:' section)")


def read_yaml(path: str | Path) -> Route:
    from mission.plan import route_from_spec

    spec, name = mission_spec_from(load_yaml(path))
    return route_from_spec(spec, name=name)


def loads_yaml(text: str, source: str = "<yaml>") -> Route:
    from mission.plan import route_from_spec

    spec, name = mission_spec_from(parse_yaml(text, source))
    return route_from_spec(spec, name=name)
