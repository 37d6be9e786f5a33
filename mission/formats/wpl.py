"""``QGC WPL 110`` waypoint files (Mission Planner / QGC legacy text format).

First line ``QGC WPL 110``; then one tab-separated line per item:
``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE``.
As Mission Planner writes them, line 0 is the home position (NAV_WAYPOINT,
frame GLOBAL, AMSL altitude, CURRENT 1) and the mission items follow from
index 1, so pymavlink's ``mavwp.MAVWPLoader`` and ArduPilot tools read them
as they are.  Numbers are written with ``repr`` (shortest exact form), so
a route survives a round trip bit for bit; NaN is written ``nan``.

A WPL file holds only home and the mission items: fence, rally points and
limits take their defaults on import.  Reading refuses, naming the line: a
latitude, longitude or altitude of a global-frame item (or home) that is
``nan`` or ``inf`` (a missing position is never (0, 0)) or out of range, an
infinite param (``nan`` P1..P4 stay allowed: MAVLink's "unset"), more lines
than a route may have, and files over ``MAX_ROUTE_FILE_BYTES``; a gap or a
repeat in the item numbers (0, 1, 2, 4); home at (0, 0) (Mission Planner's
"no home"); altitudes above terrain without ``terrain="flat"``
(:mod:`mission.formats.frames`).  A JSON file (a ``.plan`` or QGC's old
``.mission``) given a WPL name is read by the ``.plan`` reader, which names
its format.

Items read as ArduPilot means them (:mod:`mission.formats.ardupilot`):
latitude/longitude 0 is the previous position, altitude 0 the current
altitude, waypoint yaw 0 unset; our writer spells real zeros ``-0.0``.
"""

from __future__ import annotations

import math
from pathlib import Path

from flights.common.config import read_text_file
from flights.common.errors import UserError
from flights.common.frames import GeoPoint
from mission.formats import MAX_ROUTE_FILE_BYTES, TOO_MANY_ITEMS
from mission.formats.ardupilot import as_ardupilot_flies, keep_home, keep_zeros, unset
from mission.formats.frames import resolve_frames
from mission.mavlink import FRAME_GLOBAL, LATLON_FRAMES, MAX_MAV_ITEMS, NAV_WAYPOINT, MavItem, from_mavlink, to_mavlink
from mission.route import Route
from mission.spec import MAX_ROUTE_ITEMS

HEADER = "QGC WPL 110"


def _num(v: float) -> str:
    return repr(float(v))


def dumps_wpl(route: Route) -> str:
    h = route.home
    rows = [[0, 1, FRAME_GLOBAL, NAV_WAYPOINT, 0.0, 0.0, 0.0, 0.0, *keep_home(h), h.alt, 1]]
    for k, m in enumerate(map(keep_zeros, to_mavlink(route.items, route.home)), start=1):
        rows.append([k, 0, m.frame, m.command, *m.params, m.x, m.y, m.z, int(m.autocontinue)])
    lines = [HEADER]
    for r in rows:
        lines.append("\t".join([str(r[0]), str(r[1]), str(r[2]), str(r[3]), *(_num(v) for v in r[4:11]), str(r[11])]))
    return "\n".join(lines) + "\n"


def write_wpl(route: Route, path: str | Path) -> None:
    Path(path).write_text(dumps_wpl(route), encoding="utf-8")


def _fields(source: str, n: int, f: list[str], home: bool = False) -> tuple[int, int, list[float], bool]:
    """(frame, command, [P1..P4, X, Y, Z], autocontinue) of line ``n``, every number checked."""
    try:
        _, _, frame, cmd = (int(v) for v in f[:4])
        nums = [float(v) for v in f[4:11]]
        auto = int(f[11])
    except ValueError as exc:
        raise UserError(f"{source}:{n}: not a number ({exc})") from None
    if not 0 <= cmd <= 65535 or not 0 <= frame <= 255:
        raise UserError(f"{source}:{n}: command {cmd} / frame {frame} is not a MAVLink command (0..65535) / frame")
    for k in range(4):  # NaN is MAVLink's "unset" (a waypoint's yaw); infinity is nothing a vehicle can fly
        if math.isinf(nums[k]):
            raise UserError(f"{source}:{n}: P{k + 1} {f[4 + k]} is not a number a vehicle can fly")
    if frame in LATLON_FRAMES or home:
        where = f"{source}:{n}: home: " if home else f"{source}:{n}: "
        for k, what, lo, hi in ((4, "latitude", -90, 90), (5, "longitude", -180, 180), (6, "altitude", None, None)):
            v = nums[k]
            if not math.isfinite(v):  # a missing position is never (0, 0)
                raise UserError(f"{where}{what} is {f[4 + k]}")
            if lo is not None and not lo <= v <= hi:
                raise UserError(f"{where}{what} {f[4 + k]} is outside [{lo}, {hi}]")
    else:
        for k, name in ((4, "X"), (5, "Y"), (6, "Z")):
            if not math.isfinite(nums[k]):
                raise UserError(f"{source}:{n}: {name} {f[4 + k]} is not a number a vehicle can fly")
    return frame, cmd, nums, bool(auto)


def loads_wpl(text: str, source: str = "<wpl>", terrain: str | None = None) -> Route:
    """Parse a ``QGC WPL 110`` file; every problem is a UserError naming the file and line."""
    if text.lstrip().startswith("{"):  # JSON: a .plan, or QGC's .mission, whatever the file is called
        from mission.formats.qgc_read import loads_plan

        return loads_plan(text, source, terrain)
    lines = [(n, ln) for n, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if not lines or not lines[0][1].strip().startswith("QGC WPL"):
        first = lines[0][1][:30] if lines else ""
        raise UserError(f"{source}:1: expected the header 'QGC WPL 110', got {first!r} — is this a waypoint file?")
    version = lines[0][1].split()[-1]
    if version != "110":
        raise UserError(f"{source}:1: WPL version {version} is not supported (expected 110)")
    if len(lines) - 2 > MAX_MAV_ITEMS:  # the header and home are not items
        raise UserError(f"{source}: {len(lines) - 2} items; {TOO_MANY_ITEMS}")
    rows = []
    for n, ln in lines[1:]:
        f = ln.split("\t") if "\t" in ln else ln.split()
        if len(f) != 12:
            raise UserError(f"{source}:{n}: expected 12 tab-separated fields, got {len(f)}")
        try:
            idx = int(f[0])
        except ValueError as exc:
            raise UserError(f"{source}:{n}: not a number ({exc})") from None
        rows.append((n, idx, f))
    if not rows:
        raise UserError(f"{source}: no items — a WPL file needs at least the home line (index 0)")
    n, idx, f = rows[0]
    if idx != 0:
        raise UserError(f"{source}:{n}: the first item must be home (index 0), got index {idx}")
    _, _, nums, _ = _fields(source, n, f, home=True)
    if unset(nums[4]) and unset(nums[5]):
        raise UserError(
            f"{source}:{n}: home is at latitude 0, longitude 0 — the file has no home position (Mission Planner "
            "writes 0, 0 without one; ArduPilot sets home where it arms); put the take-off point on line 0"
        )
    home = GeoPoint(nums[4], nums[5], nums[6])
    mav = []
    for (n, idx, f), (_, prev, _) in zip(rows[1:], rows):
        if idx != prev + 1:  # a missing item may be the take-off or a waypoint: never guess
            what = f"item {prev + 1} is missing" if idx > prev + 1 else "the numbers must count up by 1"
            raise UserError(
                f"{source}:{n}: item index {idx} follows {prev} — {what} (WPL items are numbered 0, 1, 2, … "
                "without gaps; re-save the file from its planner)"
            )
        frame, cmd, nums, auto = _fields(source, n, f)
        mav.append(MavItem(cmd, frame, tuple(nums[:4]), nums[4], nums[5], nums[6], auto))
    mav = resolve_frames(mav, terrain, lambda k: f"{source}:{rows[k + 1][0]}")
    try:
        items = from_mavlink(as_ardupilot_flies(mav, home), home)
        if len(items) > MAX_ROUTE_ITEMS:
            raise UserError(f"{source}: {len(items)} route items; {TOO_MANY_ITEMS}")
        return Route(home=home, items=tuple(items), name=Path(source).stem)
    except ValueError as exc:  # the backstop (mission.route_checks): what the checks above missed
        raise UserError(f"{source}: not a route that can be flown: {exc}") from None


def read_wpl(path: str | Path, terrain: str | None = None) -> Route:
    return loads_wpl(read_text_file(path, MAX_ROUTE_FILE_BYTES), str(path), terrain)
