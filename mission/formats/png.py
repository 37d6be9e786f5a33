"""A picture of a route: matplotlib (Agg), local metres east/north of home on a grid.

Shows the flown path, numbered positioned items, home, rally points and
the fence (inclusion zones outlined green, exclusion zones filled red);
under the path, what the spec's planners cover (a survey's polygon, a
corridor's band, an orbit's circle); item violations from validation, if
given, are circled in red.  Item numbers are placed only where they do not
land on one already drawn (:data:`LABEL_GAP_PX` apart on the picture), so a
survey's hundred close waypoints leave a readable subset rather than a smudge.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mission.route import Route

LABEL_GAP_PX = 16  # least distance between two item numbers' anchors on the picture (7-pt text is ~10 px tall)


def write_png(route: Route, path: str | Path, violations=(), title: str | None = None) -> None:
    import matplotlib.pyplot as plt

    fig, _ = route_figure(route, violations, title)
    fig.savefig(path)
    plt.close(fig)


def _draw_areas(ax, route: Route) -> None:
    """The planners' areas, under everything else."""
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as MplPolygon
    from shapely.geometry import LineString

    for a in route.areas:
        pts = np.asarray(route.east_north([p[0] for p in a.points], [p[1] for p in a.points])).reshape(-1, 2)
        if a.kind == "survey":
            ax.add_patch(MplPolygon(pts, closed=True, fc="tab:orange", alpha=0.15, ec="tab:orange", lw=1.5,
                                    label="survey area", zorder=0))  # fmt: skip
        elif a.kind == "corridor":
            band = LineString(pts).buffer(a.size / 2.0, cap_style="flat")
            ax.add_patch(MplPolygon(np.asarray(band.exterior.coords), closed=True, fc="tab:cyan", alpha=0.15,
                                    ec="tab:cyan", lw=1, label="corridor", zorder=0))  # fmt: skip
            ax.plot(pts[:, 0], pts[:, 1], "--", color="tab:cyan", lw=1, zorder=0)
        elif a.kind == "orbit":
            ax.add_patch(Circle(tuple(pts[0]), a.size, fill=False, ec="tab:olive", ls=":", lw=1.5, label="orbit",
                                zorder=0))  # fmt: skip
            ax.plot(*pts[0], "+", color="tab:olive", ms=10, zorder=0)


def _label_items(ax, points: list[tuple[int, float, float]]) -> None:
    """Number the items at (east, north), skipping any whose anchor is within LABEL_GAP_PX of a placed one."""
    ax.figure.canvas.draw()  # fixes the limits (aspect "equal" on a datalim) so display positions are final
    placed = np.empty((0, 2))
    for i, e, n in points:
        xy = ax.transData.transform((e, n))
        if placed.size and np.min(np.hypot(*(placed - xy).T)) < LABEL_GAP_PX:
            continue
        placed = np.vstack([placed, xy])
        ax.annotate(str(i), (e, n), textcoords="offset points", xytext=(4, 4), fontsize=7)


def route_figure(route: Route, violations=(), title: str | None = None):
    """The route's picture as a matplotlib (figure, axes); :func:`write_png` saves it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as MplPolygon

    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    _draw_areas(ax, route)
    for poly in route.geofence.polygons:
        pts = route.east_north([p[0] for p in poly.points], [p[1] for p in poly.points])
        if poly.inclusion:
            ax.add_patch(
                MplPolygon(pts, closed=True, fill=False, ec="tab:green", ls="--", lw=1.5, label="fence (inclusion)")
            )
        else:
            ax.add_patch(
                MplPolygon(pts, closed=True, fc="tab:red", alpha=0.25, ec="tab:red", label="fence (exclusion)")
            )
    for c in route.geofence.circles:
        centre = route.east_north(c.lat, c.lon)
        if c.inclusion:
            ax.add_patch(Circle(centre, c.radius, fill=False, ec="tab:green", ls="--", lw=1.5))
        else:
            ax.add_patch(Circle(centre, c.radius, fc="tab:red", alpha=0.25, ec="tab:red"))
    if route.geofence.max_distance:
        ax.add_patch(Circle((0, 0), route.geofence.max_distance, fill=False, ec="tab:gray", ls=":", lw=1))
    track = route.path_ned()
    ax.plot(track[:, 1], track[:, 0], "-", color="tab:blue", lw=1.5, label="path")
    numbered = []
    for i, item in enumerate(route.items):
        p = route.ned(item)
        if p is None:
            continue
        ax.plot(p[1], p[0], "o", color="tab:blue", ms=4)
        numbered.append((i, p[1], p[0]))
    for r in route.rally:
        e = route.east_north(r.lat, r.lon)
        ax.plot(e[0], e[1], "^", color="tab:purple", ms=8, label="rally")
    for v in violations:
        if v.coords is not None:
            e = route.east_north(v.coords[0], v.coords[1])
            ax.plot(e[0], e[1], "o", ms=14, mfc="none", mec="red", mew=2)
    ax.plot(0, 0, "*", color="black", ms=14, label="home")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.4)
    ax.set_xlabel("east of home (m)")
    ax.set_ylabel("north of home (m)")
    ax.set_title(title or f"{route.name or 'route'}: {route.length_m():.0f} m, {route.duration_s() / 60:.1f} min")
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), loc="best", fontsize=8)
    fig.tight_layout()
    _label_items(ax, numbered)
    return fig, ax
