"""``QGC WPL 110`` waypoint files (Mission Planner / QGC legacy text format).

First line ``QGC WPL 110``; then one tab-separated line per item:
``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE``.
As Mission Planner writes them, line 0 is the home position (NAV_WAYPOINT,
frame GLOBAL, AMSL altitude, CURRENT 1) and the mission items follow from
index 1, so pymavlink's ``mavwp.MAVWPLoader`` and ArduPilot tools read them
as they are.  Numbers are written with ``repr`` (shortest exact form), so
a route survives a round trip bit for bit; NaN is written ``nan``.

A WPL file holds only home and the mission items: fence, rally points and
limits take their defaults on import.
"""

from __future__ import annotations

from pathlib import Path

from flights.common.config import read_text_file
from flights.common.errors import UserError
from flights.common.frames import GeoPoint
from mission.mavlink import FRAME_GLOBAL, NAV_WAYPOINT, MavItem, from_mavlink, to_mavlink
from mission.route import Route

HEADER = "QGC WPL 110"


def _num(v: float) -> str:
    return repr(float(v))


def dumps_wpl(route: Route) -> str:
    h = route.home
    rows = [[0, 1, FRAME_GLOBAL, NAV_WAYPOINT, 0.0, 0.0, 0.0, 0.0, h.lat, h.lon, h.alt, 1]]
    for k, m in enumerate(to_mavlink(route.items, route.home), start=1):
        rows.append([k, 0, m.frame, m.command, *m.params, m.x, m.y, m.z, int(m.autocontinue)])
    lines = [HEADER]
    for r in rows:
        lines.append("\t".join([str(r[0]), str(r[1]), str(r[2]), str(r[3]), *(_num(v) for v in r[4:11]), str(r[11])]))
    return "\n".join(lines) + "\n"


def write_wpl(route: Route, path: str | Path) -> None:
    Path(path).write_text(dumps_wpl(route), encoding="utf-8")


def loads_wpl(text: str, source: str = "<wpl>") -> Route:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].strip().startswith("QGC WPL"):
        first = lines[0][:30] if lines else ""
        raise UserError(f"{source}:1: expected the header 'QGC WPL 110', got {first!r} — is this a waypoint file?")
    version = lines[0].split()[-1]
    if version != "110":
        raise UserError(f"{source}:1: WPL version {version} is not supported (expected 110)")
    rows = []
    for n, ln in enumerate(lines[1:], start=2):
        f = ln.split("\t") if "\t" in ln else ln.split()
        if len(f) != 12:
            raise UserError(f"{source}:{n}: expected 12 tab-separated fields, got {len(f)}")
        try:
            idx, cur, frame, cmd = (int(v) for v in f[:4])
            nums = [float(v) for v in f[4:11]]
            auto = int(f[11])
        except ValueError as exc:
            raise UserError(f"{source}:{n}: not a number ({exc})") from None
        rows.append((n, idx, cur, frame, cmd, nums, auto))
    if not rows:
        raise UserError(f"{source}: no items — a WPL file needs at least the home line (index 0)")
    n, idx, _, _, _, nums, _ = rows[0]
    if idx != 0:
        raise UserError(f"{source}:{n}: the first item must be home (index 0), got index {idx}")
    try:
        home = GeoPoint(nums[4], nums[5], nums[6])
    except ValueError as exc:
        raise UserError(f"{source}:{n}: home: {exc}") from None
    mav = [
        MavItem(cmd, frame, tuple(nums[:4]), nums[4], nums[5], nums[6], bool(auto))
        for _, _, _, frame, cmd, nums, auto in rows[1:]
    ]
    return Route(home=home, items=tuple(from_mavlink(mav, home)), name=Path(source).stem)


def read_wpl(path: str | Path) -> Route:
    return loads_wpl(read_text_file(path), str(path))
