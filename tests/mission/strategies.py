"""Hypothesis strategies: routes with every item type, fence shapes and rally points."""

from hypothesis import strategies as st

from flights.common.frames import GeoPoint
from mission import Route
from mission.mavlink import MODELLED
from mission.spec import (
    CameraItem,
    FenceCircle,
    FencePolygon,
    Geofence,
    LandItem,
    LoiterItem,
    MavlinkItem,
    RallyPoint,
    RtlItem,
    SpeedItem,
    TakeoffItem,
    WaypointItem,
)


def _f(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


homes = st.builds(GeoPoint, _f(-70, 70), _f(-170, 170), _f(-100, 3000))


@st.composite
def near(draw, home):
    return home.lat + draw(_f(-0.01, 0.01)), home.lon + draw(_f(-0.01, 0.01))


@st.composite
def items(draw, home):
    kind = draw(st.sampled_from(["takeoff", "waypoint", "loiter", "speed", "camera", "land", "rtl", "mavlink"]))
    if kind == "takeoff":
        if draw(st.booleans()):
            lat, lon = draw(near(home))
            return TakeoffItem(alt=draw(_f(1, 1000)), lat=lat, lon=lon)
        return TakeoffItem(alt=draw(_f(1, 1000)))
    if kind == "waypoint":
        lat, lon = draw(near(home))
        kw = dict(
            lat=lat,
            lon=lon,
            alt=draw(_f(-500, 10000)),
            alt_mode=draw(st.sampled_from(["relative", "amsl"])),
            speed=draw(st.none() | _f(0.1, 40)),
            acceptance_radius=draw(_f(0, 100)),
            hold=draw(_f(0, 3600)),
        )
        yaw = draw(st.sampled_from(["next", "fixed", "poi"]))
        if yaw == "fixed":
            kw.update(yaw_mode="fixed", heading_deg=draw(_f(-360, 360)))
        elif yaw == "poi":
            plat, plon = draw(near(home))
            kw.update(yaw_mode="poi", poi_lat=plat, poi_lon=plon, poi_alt=draw(_f(-100, 500)))
        return WaypointItem(**kw)
    if kind == "loiter":
        lat, lon = draw(near(home))
        by_time = draw(st.booleans())
        return LoiterItem(
            lat=lat,
            lon=lon,
            alt=draw(_f(0, 1000)),
            alt_mode=draw(st.sampled_from(["relative", "amsl"])),
            time=draw(_f(0, 36000)) if by_time else None,
            turns=None if by_time else draw(_f(0, 1000)),
            radius=draw(_f(0, 10000)),
            clockwise=draw(st.booleans()),
        )
    if kind == "speed":
        return SpeedItem(speed=draw(_f(0.1, 40)))
    if kind == "camera":
        return CameraItem(mode=draw(st.sampled_from(["distance", "interval"])), value=draw(st.just(0.0) | _f(0, 1e5)))
    if kind == "land":
        if draw(st.booleans()):
            lat, lon = draw(near(home))
            return LandItem(lat=lat, lon=lon)
        return LandItem()
    if kind == "rtl":
        return RtlItem()
    command = draw(st.integers(0, 65535).filter(lambda c: c not in MODELLED))
    return MavlinkItem(
        command=command,
        frame=draw(st.sampled_from([0, 2, 3])),
        params=tuple(draw(st.none() | _f(-1e6, 1e6)) for _ in range(4)),
        x=draw(_f(-90, 90)),
        y=draw(_f(-180, 180)),
        z=draw(_f(-1e4, 1e4)),
        autocontinue=draw(st.booleans()),
    )


@st.composite
def routes(draw, max_items=25):
    home = draw(homes)
    its = draw(st.lists(items(home), min_size=1, max_size=max_items))
    polygons, circles = [], []
    for _ in range(draw(st.integers(0, 2))):
        lat, lon = draw(near(home))
        d = draw(_f(0.001, 0.01))
        square = ((lat - d, lon - d), (lat - d, lon + d), (lat + d, lon + d), (lat + d, lon - d))
        polygons.append(FencePolygon(square, draw(st.booleans())))
    for _ in range(draw(st.integers(0, 2))):
        lat, lon = draw(near(home))
        circles.append(FenceCircle(lat, lon, draw(_f(1, 5000)), draw(st.booleans())))
    rally = []
    for _ in range(draw(st.integers(0, 2))):
        lat, lon = draw(near(home))
        rally.append(RallyPoint(lat=lat, lon=lon, alt=draw(_f(0, 500))))
    return Route(
        home,
        tuple(its),
        geofence=Geofence(tuple(polygons), tuple(circles), max_alt=draw(st.none() | _f(1, 10000))),
        rally=tuple(rally),
        cruise_speed=draw(_f(0.5, 40)),
        max_speed=draw(_f(0.5, 40)),
        endurance=draw(st.none() | _f(1, 1e5)),
    )


# Raw MAVLink items as other tools write them: every command we model, in and out of our exact form.
_special = st.sampled_from([0.0, 1.0, -1.0, 2.0, float("nan"), -0.0])


@st.composite
def mav_items(draw, home):
    from mission.mavlink import MODELLED, MavItem

    command = draw(st.sampled_from(sorted(MODELLED) + [183, 189, 3000]))
    frame = draw(st.sampled_from([0, 2, 3, 10]))
    params = tuple(draw(_special | _f(-1e4, 1e4)) for _ in range(4))
    if draw(st.booleans()):
        x, y = draw(near(home))
    else:
        x, y = 0.0, 0.0
    z = draw(st.just(0.0) | _f(-100, 1000))
    return MavItem(command, frame, params, x, y, z, draw(st.booleans()))
