"""A picture of a route: matplotlib (Agg), local metres east/north of home on a grid.

Shows the flown path, numbered positioned items, home, rally points and
the fence (inclusion zones outlined green, exclusion zones filled red);
item violations from validation, if given, are circled in red.
"""

from __future__ import annotations

from pathlib import Path

from mission.route import Route


def write_png(route: Route, path: str | Path, violations=(), title: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as MplPolygon

    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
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
    k = 0
    for i, item in enumerate(route.items):
        p = route.ned(item)
        if p is None:
            continue
        ax.plot(p[1], p[0], "o", color="tab:blue", ms=4)
        k += 1
        if len(route.items) <= 150 or k % 10 == 0:
            ax.annotate(str(i), (p[1], p[0]), textcoords="offset points", xytext=(4, 4), fontsize=7)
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
    fig.savefig(path)
    plt.close(fig)
