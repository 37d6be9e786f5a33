"""The ``uavdepth`` subcommands of the mission package: ``plan`` and ``mission``.

``uavdepth plan SPEC|PLAN`` plans/reads a route, validates it, prints a
summary and writes exports; ``uavdepth mission ACTION --connect URL [FILE]``
drives a vehicle through :mod:`mission.autopilot`.  Heavy imports stay inside
the handlers so ``uavdepth --help`` is fast.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import time
from pathlib import Path

from flights.common.errors import UserError

DEFAULT_URL = "udpin://0.0.0.0:14540"

# A YAML with a ``mission:`` section is a whole flight spec, whose other sections (vehicle, camera, ...)
# belong to the flights package: it sets this checker when it registers its commands, so ``uavdepth plan``
# refuses a spec that ``uavdepth spec``/``fly`` would refuse (a misspelt top-level key among them) while
# mission itself knows nothing of those sections.
check_flight_spec = None  # Callable[[Path], object] | None


def register(subparsers) -> None:
    """Add this package's subcommands to the ``uavdepth`` parser."""
    p = subparsers.add_parser(
        "plan",
        help="plan and check a route; export it to .plan/.waypoints/.geojson/.yaml and PNG",
        description="Plan a route from a flight spec or mission YAML (planners expanded), or read a QGC .plan or "
        "WPL file; print a summary, check it against the geofence and limits, and export it. "
        "Exits 2 when the route has errors (or warnings, with --strict).",
    )
    p.add_argument(
        "source", metavar="SPEC|PLAN", help="flight spec / mission .yaml, QGC .plan, or .waypoints (QGC WPL 110)"
    )
    p.add_argument(
        "--export",
        action="append",
        default=[],
        metavar="FILE",
        help="write the route; the extension picks the format: .plan, .waypoints, .geojson, .yaml (repeatable)",
    )
    p.add_argument("--png", metavar="FILE", help="draw the route (local metres, fence, numbered items) to a PNG")
    p.add_argument("--strict", action="store_true", help="treat warnings as errors")
    _terrain_option(p)
    p.add_argument("--items", action="store_true", help="also list every item")
    p.set_defaults(func=_plan)

    m = subparsers.add_parser(
        "mission",
        help="upload, download, start, pause, resume, rtl or land a mission on a vehicle over MAVLink",
        description="Drive a MAVLink autopilot (PX4, ArduPilot, or `uavdepth sim`) through MAVSDK.",
    )
    actions = m.add_subparsers(dest="action", metavar="ACTION", required=True)
    helps = {
        "upload": "check a route file and upload it (mission, fence, rally points)",
        "download": "download the vehicle's mission; print it, or write it to FILE",
        "start": "wait for health, arm and start the uploaded mission; follow its progress to the end",
        "pause": "hold position",
        "resume": "continue the mission from the current item",
        "rtl": "return to launch",
        "land": "land where the vehicle is",
    }
    for action, text in helps.items():
        a = actions.add_parser(action, help=text, description=text)
        if action == "upload":
            a.add_argument(
                "file", metavar="FILE", help="route file: .plan, .waypoints or .yaml (flight spec or mission)"
            )
            a.add_argument("--strict", action="store_true", help="refuse a route with warnings too")
            _terrain_option(a)
        if action == "download":
            a.add_argument(
                "file", nargs="?", metavar="FILE", help="write the mission here (.plan, .waypoints or .yaml)"
            )
        if action == "start":
            a.add_argument("--no-wait", action="store_true", help="return once started instead of following progress")
        a.add_argument(
            "--connect",
            default=DEFAULT_URL,
            metavar="URL",
            help=f"MAVLink URL (default {DEFAULT_URL}): udpin://, udpout://, tcpin://, tcpout://, serial://",
        )
        a.add_argument(
            "--timeout", type=float, default=10.0, metavar="S", help="seconds to wait for the vehicle (default 10)"
        )
        a.set_defaults(func=_mission)


def _terrain_option(parser) -> None:
    parser.add_argument(
        "--terrain",
        choices=["flat"],
        help="read altitudes above terrain (QGC AltitudeMode 3, MAV_FRAME_GLOBAL_TERRAIN_ALT) as above home, "
        "the ground taken flat at home's altitude; without it such a file is refused (there is no terrain data)",
    )


# ---------------------------------------------------------------------------
# uavdepth plan
# ---------------------------------------------------------------------------


def _load(source: str, terrain: str | None = None):
    from mission.plan import plan_route

    p = Path(source)
    if not p.exists():
        raise UserError(f"{p}: no such file")
    if check_flight_spec is not None and p.suffix.lower() in (".yaml", ".yml") and _is_flight_spec(p):
        check_flight_spec(p)
    return plan_route(p, terrain)


def _is_flight_spec(path: Path) -> bool:
    from flights.common.config import load_yaml

    data = load_yaml(path).data
    return isinstance(data, dict) and "mission" in data


def _summary_table(route, violations):
    from rich.table import Table

    from mission.validate import errors

    n_err = len(errors(violations))
    n_warn = len(violations) - n_err
    counts: dict[str, int] = {}
    for item in route.items:
        counts[item.TYPE] = counts.get(item.TYPE, 0) + 1
    fence = route.geofence
    shapes = len(fence.polygons) + len(fence.circles)
    limits = []
    if fence.max_alt is not None:
        limits.append(f"max alt {fence.max_alt:g} m")
    if fence.max_distance is not None:
        limits.append(f"max distance {fence.max_distance:g} m")
    status = "ok" if n_err == 0 else f"{n_err} error{'s' * (n_err != 1)}"
    if n_warn:
        status += f", {n_warn} warning{'s' * (n_warn != 1)}"
    t = Table(title=f"route {route.name}" if route.name else "route", show_header=False)
    t.add_column("", style="bold")
    t.add_column("")
    t.add_row("home", f"{route.home.lat:.7f}, {route.home.lon:.7f}, {route.home.alt:.1f} m AMSL")
    t.add_row("items", f"{len(route.items)} (" + ", ".join(f"{v} {k}" for k, v in counts.items()) + ")")
    t.add_row("length", f"{route.length_m():.0f} m")
    dur = route.duration_s()
    t.add_row("duration", f"{dur:.0f} s ({dur / 60:.1f} min) at {route.cruise_speed:g} m/s cruise")
    t.add_row("max altitude", f"{route.max_alt():.1f} m above home")
    t.add_row("fence", f"{shapes} zone{'s' * (shapes != 1)}; " + ("; ".join(limits) or "no limits"))
    t.add_row("rally points", str(len(route.rally)))
    t.add_row("check", status)
    return t


def _items_table(route):
    from rich.table import Table

    t = Table(title="items")
    for col in ("#", "type", "lat", "lon", "alt (m, rel)", "details"):
        t.add_column(col)
    for i, item in enumerate(route.items):
        p = route.point(item)
        lat = f"{p.lat:.7f}" if p else ""
        lon = f"{p.lon:.7f}" if p else ""
        alt = f"{route.alt_relative(item):.1f}" if hasattr(item, "alt") else ""
        details = ", ".join(
            f"{f.name}={getattr(item, f.name)}"
            for f in dataclasses.fields(item)
            if f.name not in ("lat", "lon", "alt", "north", "east", "alt_mode") and getattr(item, f.name) != f.default
        )
        t.add_row(str(i), item.TYPE, lat, lon, alt, details)
    return t


def _plan(args: argparse.Namespace) -> int:
    from rich.console import Console

    from mission.formats import WRITE_SUFFIXES, save_route
    from mission.validate import errors, validate_route

    for target in args.export:
        if Path(target).suffix.lower() not in WRITE_SUFFIXES or Path(target).suffix.lower() == ".png":
            raise UserError(
                f"--export {target}: unknown format; use .plan, .waypoints, .geojson or .yaml (and --png for a picture)"
            )
    route = _load(args.source, args.terrain)
    violations = validate_route(route, strict=args.strict)
    console = Console()
    console.print(_summary_table(route, violations))
    if args.items:
        console.print(_items_table(route))
    if args.png:
        save_route(route, args.png, violations)
        console.print(f"wrote {args.png}")
    bad = errors(violations)
    for v in violations:
        if v.severity == "warning":
            console.print(f"[yellow]{v}[/yellow]")
    if bad:
        lines = "\n".join(f"  {v}" for v in bad)
        raise UserError(f"{args.source}: {len(bad)} error{'s' * (len(bad) != 1)} — not exported:\n{lines}")
    for target in args.export:
        save_route(route, target)
        console.print(f"wrote {target}")
    return 0


# ---------------------------------------------------------------------------
# uavdepth mission
# ---------------------------------------------------------------------------


def _mission(args: argparse.Namespace) -> int:
    return asyncio.run(_mission_async(args))


async def _mission_async(args) -> int:
    from rich.console import Console

    from mission.autopilot import Autopilot

    console = Console()
    route = None
    if args.action == "upload":
        if not args.file:
            raise UserError("mission upload: give the route FILE to upload (.plan, .waypoints or .yaml)")
        from mission.validate import errors, validate_route

        route = _load(args.file, args.terrain)
        bad = errors(validate_route(route, strict=getattr(args, "strict", False)))
        if bad:
            lines = "\n".join(f"  {v}" for v in bad)
            raise UserError(f"{args.file}: {len(bad)} error{'s' * (len(bad) != 1)} — not uploaded:\n{lines}")
    if args.action == "download" and getattr(args, "file", None):
        from mission.formats import READ_SUFFIXES

        if Path(args.file).suffix.lower() not in READ_SUFFIXES:
            raise UserError(
                f"{args.file}: cannot write a route to {Path(args.file).suffix!r}; use .plan, .waypoints or .yaml"
            )
    ap = await Autopilot.connect(args.connect, timeout_s=args.timeout)
    try:
        if args.action == "upload":
            await ap.upload(route)
            console.print(f"uploaded {len(route.items)} items ({args.file}) to {args.connect}")
        elif args.action == "download":
            got = await ap.download()
            if getattr(args, "file", None):
                from mission.formats import save_route

                save_route(got, args.file)
                console.print(f"wrote {args.file}")
            console.print(_summary_table(got, []))
            console.print(_items_table(got))
        elif args.action == "start":
            await ap.wait_healthy(args.timeout)
            await ap.arm()
            await ap.start()
            console.print("mission started")
            if not getattr(args, "no_wait", False):
                await _follow(ap, console)
        elif args.action == "pause":
            await ap.pause()
            console.print("paused (holding position)")
        elif args.action == "resume":
            await ap.resume()
            console.print("resumed")
        elif args.action == "rtl":
            await ap.rtl()
            console.print("returning to launch")
        elif args.action == "land":
            await ap.land()
            console.print("landing")
    finally:
        await ap.close()
    return 0


async def _follow(ap, console) -> None:
    """Follow a started mission to its end, as a pilot watches it.

    Prints progress (a bar on a terminal; one line per item otherwise, so a log or CI shows it), mode changes
    and the autopilot's STATUSTEXTs.  Returns once the vehicle has landed and disarmed, or, for a mission that
    ends in the air, once its last item is reached (the vehicle holds there).  A vehicle that disarms without
    having flown is an error.  Ctrl-C stops following; the vehicle carries on.
    """
    from rich.progress import BarColumn, Progress, TextColumn

    from mission.mavlink import NAV_LAND, NAV_RTL

    done: asyncio.Future = asyncio.get_running_loop().create_future()

    def end(outcome: str | Exception) -> None:
        if not done.done():
            (done.set_exception if isinstance(outcome, Exception) else done.set_result)(outcome)

    bar = Progress(TextColumn("mission"), BarColumn(), TextColumn("{task.completed}/{task.total} {task.description}"),
                   console=console, disable=not console.is_terminal)  # fmt: skip

    async def progress():
        task, last = None, None
        async for p in ap.progress():
            if task is None:
                task = bar.add_task("", total=p.total)
            desc = f"next in {p.distance_to_next_m:.0f} m" if p.distance_to_next_m is not None else ""
            bar.update(task, completed=p.current, description=desc)
            if not console.is_terminal and p.current != last:
                console.print(f"item {min(p.current + 1, p.total)}/{p.total}" if not p.finished else
                              f"item {p.total}/{p.total} reached")  # fmt: skip
            last = p.current
        items = ap.mission_items
        if items and items[-1].command in (NAV_LAND, NAV_RTL):
            console.print("mission finished; waiting for the landing")
        else:
            end("mission finished; holding at its last waypoint")

    async def vehicle():
        seen_armed = flown = False
        async for armed, in_air in ap.armed_in_air():
            seen_armed, flown = seen_armed or armed, flown or in_air
            if flown and not armed and not in_air:
                return end("landed and disarmed")
            if seen_armed and not flown and not armed:
                said = ap.said_since(t0)
                return end(UserError(f"{ap.url}: the vehicle disarmed before taking off"
                                     + (f" — the autopilot says: {said}" if said else "")))  # fmt: skip

    async def mode():
        last = None
        async for m in ap.telemetry.flight_mode():
            if m.mode != last:  # the first one too: the vehicle may have switched before we were following
                console.print(f"mode {m.mode}")
            last = m.mode

    async def texts():
        async for t in ap.telemetry.status_text():
            console.print(
                f"autopilot: {t.text}" if not t.is_warning else f"[yellow]autopilot {t.severity}: {t.text}[/yellow]"
            )

    t0 = time.monotonic_ns()
    tasks = [asyncio.create_task(c()) for c in (progress, vehicle, mode, texts)]
    for t in tasks:  # a stream that fails ends the follow with its error
        t.add_done_callback(lambda t: t.cancelled() or t.exception() is None or end(t.exception()))
    try:
        with bar:
            outcome = await done
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    console.print(outcome)
