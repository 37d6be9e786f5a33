"""The comparison report: one self-contained ``report.html`` (inline CSS, plots as embedded PNGs).

Sections, following the paper's presentation:

1. the paper's deployment table (params, FPS, latency, δ1, RMSE), with every model's FPS timed the same
   way on this machine when ``compare --bench`` ran (:mod:`flights.model_bench`);
2. accuracy table (Abs Rel, Sq Rel, RMSE, RMSE log ↓; δ<1.25, 1.25², 1.25³ ↑), best value in bold (none on a
   tie), with each model's spread over frames (the middle half of its per-frame Abs Rel);
3. speed and consistency table (params, GFLOPs, latency, FPS as measured in flight or replay, drops,
   temporal consistency and its pair counts);
4. δ1-vs-FPS and RMSE-vs-FPS scatter plots on axes from zero (δ1 0..1), each point with its spread over
   frames, so two models within each other's noise do not look ranked;
5. error along the route: a map of the flown path coloured by Abs Rel, and Abs Rel over time;
6. a contact sheet every N frames: image | each model's depth | reference | each model's error
   (the rows :func:`flights.compare.compare` kept; the record is not read again).

Models whose card says their weights are untrained are marked on *every*
table with a note saying the numbers measure the pipeline, not the method.
The PNGs are also written next to the HTML for reuse.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from flights.common.depth_colours import colourize_depth

if TYPE_CHECKING:
    from flights.compare import Comparison, ModelComparison

ACCURACY = (
    ("abs_rel", "Abs Rel", False),
    ("sq_rel", "Sq Rel", False),
    ("rmse", "RMSE", False),
    ("rmse_log", "RMSE log", False),
    ("a1", "δ<1.25", True),
    ("a2", "δ<1.25²", True),
    ("a3", "δ<1.25³", True),
)

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1200px;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:1em 0}th,td{padding:4px 10px;text-align:right;border-bottom:1px solid #ddd}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}caption{caption-side:bottom;text-align:left;
font-size:.85em;color:#555;padding-top:4px}.warn{background:#fff4d6;border:1px solid #e0b84f;padding:8px 12px}
img{max-width:100%}.meta td{text-align:left}.note{color:#a05a00;font-weight:600}
"""


def _fmt(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return html.escape(str(v))


def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _img_tag(png: bytes, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def _untrained_note(result: Comparison) -> str:
    names = [m for m, r in result.models.items() if r.untrained]
    if not names:
        return ""
    return (
        f'<p class="note">† untrained weights: {", ".join(map(html.escape, names))} — these numbers measure the '
        "pipeline, not the method; trained weights come with a later release.</p>"
    )


def _label(name: str, r: ModelComparison) -> str:
    return html.escape(name) + (" †" if r.untrained else "")


def spread(r: ModelComparison, key: str) -> tuple[float, float] | None:
    """The middle half (25th to 75th percentile) of a model's per-frame ``key`` over all its scored frames."""
    v = np.asarray([p[key] for p in r.per_frame if p.get(key) is not None], dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return None
    lo, hi = np.percentile(v, [25, 75])
    return float(lo), float(hi)


def _bench_fps(r: ModelComparison) -> float | None:
    return (r.bench or {}).get("fps")


def deployment_table(result: Comparison) -> str:
    """The paper's deployment table: params, FPS and latency on this machine, δ1 and RMSE on this flight."""
    rows = []
    for name, r in result.models.items():
        b = r.bench or {}
        lat = (b.get("latency_ms") or {}).get("p50")
        why = b.get("skipped")
        fps = _fmt(b.get("fps"), 1) if not why else f'<span title="{html.escape(why)}">–</span>'
        rows.append(
            f"<tr><td>{_label(name, r)}</td><td>{_fmt(_params_m(r.card), 2)}</td>"
            f"<td>{_input_size(r.card)}</td><td>{fps}</td><td>{_fmt(lat, 1)}</td>"
            f"<td>{_fmt(r.overall.get('a1'))}</td><td>{_fmt(r.overall.get('rmse'))}</td>"
            f"<td>{html.escape(b.get('backend') or r.backend or '–')}</td>"
            f"<td>{_fmt(r.fps_model, 1)} ({html.escape(r.measured_in)})</td></tr>"
        )
    if result.bench:
        how = (f"FPS and latency (p50, the network alone on one frame) timed for every model the same way, one after "
               f"another, on {html.escape(result.bench['machine'])} with {result.bench['threads']} threads "
               f"({result.bench['seconds']:g} s each) when this report was made.")  # fmt: skip
    else:
        how = (
            "No bench ran for this report (compare --bench 0): only the FPS as measured where each model ran is known."
        )
    caption = (
        f"{how} The last column is the FPS each model had where it ran (in flight it shares the CPU with the sim, "
        f"renderer and recorder; a replay has the machine to itself), which is not comparable across models. "
        f"δ1 and RMSE as in the accuracy table. {_untrained_note(result)}"
    )
    return (
        "<table><tr><th>Model</th><th>Params (M)</th><th>input</th><th>FPS</th><th>latency ms</th><th>δ<1.25 ↑</th>"
        "<th>RMSE ↓</th><th>backend</th><th>FPS where it ran</th></tr>"
        f"{''.join(rows)}<caption>{caption}</caption></table>"
    )


def accuracy_table(result: Comparison) -> str:
    models = result.models
    best = {}  # the one best value of each metric; a tie (at the printed precision) has no bold
    for key, _, higher in ACCURACY:
        vals = [round(v, 3) for r in models.values() if (v := r.overall.get(key)) is not None and np.isfinite(v)]
        if vals:
            b = max(vals) if higher else min(vals)
            if vals.count(b) == 1:
                best[key] = b
    head = "".join(f"<th>{t} {'↑' if hi else '↓'}</th>" for _, t, hi in ACCURACY)
    rows = []
    for name, r in models.items():
        cells = []
        for key, _, _ in ACCURACY:
            v = r.overall.get(key)
            s = _fmt(v)
            if len(models) > 1 and v is not None and np.isfinite(v) and best.get(key) == round(v, 3):
                s = f"<b>{s}</b>"
            cells.append(f"<td>{s}</td>")
        sp = spread(r, "abs_rel")
        cells.append(f"<td>{_fmt(sp[0])}–{_fmt(sp[1])}</td>" if sp else "<td>–</td>")
        rows.append(f"<tr><td>{_label(name, r)}</td>{''.join(cells)}</tr>")
    ref = "ground truth (simulator)" if result.reference == "truth" else f"reference model {result.reference}"
    caption = (
        f"Eigen metrics against {html.escape(ref)}; depth capped at {result.cap_m:g} m, per-frame median scaling; "
        f"mean over the {result.frames_common} frames every model has depth for (every {result.every}; "
        "metrics.json also has each model over all its frames). Spread: the middle half (25th–75th percentile) "
        "of the model's per-frame Abs Rel over all its frames; means whose spreads overlap this much are not a "
        "ranking. "
        f"{_untrained_note(result)}"
    )
    return (f"<table><tr><th>Model</th>{head}<th>Abs Rel spread</th></tr>{''.join(rows)}"
            f"<caption>{caption}</caption></table>")  # fmt: skip


def speed_table(result: Comparison) -> str:
    rows = []
    for name, r in result.models.items():
        card = r.card
        lat = r.latency_ms
        d = r.drops
        rows.append(
            "<tr>"
            f"<td>{_label(name, r)}</td><td>{_fmt(_params_m(card), 2)}</td>"
            f"<td>{_input_size(card)}</td><td>{_fmt(card.get('gflops'), 2)}</td>"
            f"<td>{_fmt(lat['mean'], 1)}</td><td>{_fmt(lat['p95'], 1)}</td>"
            f"<td>{_fmt(r.fps_model, 1)}</td><td>{html.escape(r.measured_in)}</td><td>{html.escape(r.backend or '–')}</td>"
            f"<td>{_fmt(r.fps_achieved, 1)}</td>"
            f"<td>{_fmt(d.get('frames_dropped'))}/{_fmt(d.get('frames_in'))}</td>"
            f"<td>{_fmt(r.temporal_consistency['tc_abs_rel'])}</td><td>{r.temporal_consistency['pairs']}</td>"
            "</tr>"
        )
    floor = result.reference_temporal_consistency
    caption = (
        "Latency is the model's total (pre + inference + post) per frame as recorded — during the flight (sharing the "
        "CPU with everything else) or during a replay (batched) — and FPS (model) = 1000 / mean latency, so compare "
        "FPS between models measured in the same way. Depth frames/s: frames that got depth per second of record. "
        "Drops: frames the flight's worker skipped because "
        f"inference was busy. Temporal consistency ↓ (each model's consecutive depth frames, ≤ 0.5 s apart, moved onto "
        f"each other with the recorded poses): {_fmt(floor)} for the reference itself (the floor set by the "
        f"recorded poses and occlusions). {_untrained_note(result)}"
    )
    return (
        "<table><tr><th>Model</th><th>Params (M)</th><th>input</th><th>GFLOPs</th><th>latency ms</th><th>p95 ms</th>"
        "<th>FPS (model)</th><th>measured in</th><th>backend</th><th>depth frames/s</th><th>dropped</th>"
        "<th>TC Abs Rel ↓</th><th>TC pairs</th></tr>"
        f"{''.join(rows)}<caption>{caption}</caption></table>"
    )


def _software(versions: dict) -> str:
    """The record's software versions (platform, Python, ONNX Runtime, OpenVINO, ...) in one line."""
    if not versions:
        return "not recorded"
    return html.escape(", ".join(f"{k} {v}" for k, v in versions.items() if v != "not installed"))


def _input_size(card: dict) -> str:
    """The network input size a model ran at (models may run at different sizes: each at its card's)."""
    inp = card.get("input")
    size = inp.get("size") if isinstance(inp, dict) else None
    return html.escape("{}x{}".format(*size)) if size and len(size) == 2 else "–"


def _params_m(card: dict):
    """A card's parameter count in millions (its ``params_m``, or ``params`` when that is a raw count)."""
    if card.get("params_m"):
        return card["params_m"]
    p = card.get("params")
    if isinstance(p, (int, float)) and p > 1000:
        return p / 1e6
    return p


def scatter_plots(result: Comparison) -> tuple[bytes, bytes]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # FPS from the bench when every model has it (timed alike), else as measured where each ran (marked)
    benched = all(_bench_fps(r) for r in result.models.values())
    out = []
    for key, label in (("a1", "δ<1.25 (higher is better)"), ("rmse", "RMSE m (lower is better)")):
        fig, ax = plt.subplots(figsize=(5, 3.6))
        top, right = 0.0, 0.0
        for name, r in result.models.items():
            fps = _bench_fps(r) if benched else (r.fps_model or r.fps_achieved)
            v = r.overall.get(key)
            if fps is None or v is None or not np.isfinite(v):
                continue
            sp = spread(r, key)
            yerr = None if sp is None else [[max(0.0, v - sp[0])], [max(0.0, sp[1] - v)]]
            marker = "o" if benched else ("s" if r.measured_in == "replay" else "o")
            ax.errorbar([fps], [v], yerr=yerr, fmt=marker, ms=7, capsize=4)
            ax.annotate(name + (" †" if r.untrained else ""), (fps, v), textcoords="offset points", xytext=(6, 4))
            top, right = max(top, v, sp[1] if sp else v), max(right, fps)
        # Axes from zero (δ1 on all of 0..1): a zoom onto two close means would draw noise as a ranking.
        ax.set_ylim(0, 1.0 if key == "a1" else max(top * 1.15, 1e-3))
        ax.set_xlim(0, max(right * 1.3, 1.0))
        how = "bench, all models alike" if benched else "where each ran: ● in flight, ■ in replay"
        ax.set_xlabel(f"FPS ({how})")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.set_title(("Accuracy" if key == "a1" else "RMSE") + " vs FPS")
        out.append(_png(fig))
    return out[0], out[1]


def route_plots(result: Comparison, max_maps: int = 3) -> bytes | None:
    """A map of the route per model coloured by Abs Rel (one colour scale), and Abs Rel over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = result.models
    if not any(r.per_frame for r in models.values()):
        return None
    names = list(models)[:max_maps]

    def scored(p) -> bool:  # frames without depth or without valid truth pixels carry None/nan
        return p.get("abs_rel") is not None and bool(np.isfinite(p["abs_rel"]))

    all_err = [p["abs_rel"] for r in models.values() for p in r.per_frame if scored(p)]
    # One nan would make the colour scale nan (every point one colour), hence scored().  The scale ends at
    # the 90th percentile: frames on the ground (take-off, landing) score far worse than any in flight and
    # would otherwise leave the whole route one dark colour.
    vmax = max(float(np.percentile(all_err, 90)) if all_err else 1.0, 1e-6)
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(4.2 * (len(names) + 1), 4), layout="constrained")
    sc = None
    for ax, name in zip(axes, names):
        pf = [p for p in models[name].per_frame if p.get("north") is not None and scored(p)]
        if pf:
            sc = ax.scatter([p["east"] for p in pf], [p["north"] for p in pf], c=[p["abs_rel"] for p in pf],
                            cmap="viridis", vmin=0, vmax=vmax, s=12)  # fmt: skip
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("east of home (m)")
        ax.set_ylabel("north of home (m)")
        ax.set_title(f"{name}" + (" †" if models[name].untrained else ""))
    if sc is not None:
        fig.colorbar(sc, ax=list(axes[: len(names)]), label="Abs Rel", shrink=0.8)
    ax_t = axes[-1]
    for name, r in models.items():
        pts = [(p["t_s"], p["abs_rel"]) for p in r.per_frame if scored(p)]
        if pts:
            t, v = zip(*pts)
            ax_t.plot(t, v, label=name, lw=1)
    ax_t.set_xlabel("time (s)")
    ax_t.set_ylabel("Abs Rel")
    ax_t.set_title("Error over time")
    ax_t.legend()
    ax_t.grid(alpha=0.3)
    return _png(fig)


def _colorize_error(err: np.ndarray) -> np.ndarray:
    import matplotlib

    e = np.nan_to_num(np.asarray(err, dtype=np.float64), nan=0.0)
    rgb = matplotlib.colormaps["inferno"](np.clip(e / 0.5, 0, 1))[..., :3]
    return (rgb * 255).astype(np.uint8)


def contact_sheet(result: Comparison) -> bytes | None:
    """image | each model's depth | reference | each model's Abs Rel error, for the rows compare kept."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not result.sheet:
        return None
    models = list(result.models)
    cap = result.cap_m
    # Each row on its own depth range (the reference's 2nd..98th percentile, written beside the row): one
    # range for a sheet that holds a view of the ground at 3 m and one of a city at 300 m shows neither.
    rows = []
    for row in result.sheet:
        ref = row.reference
        preds = [row.depths[m] for m in models]
        with np.errstate(divide="ignore", invalid="ignore"):
            errs = [np.abs(p - ref) / ref for p in preds]
        finite = ref[np.isfinite(ref) & (ref > 0)]
        near, far = np.percentile(finite, [2, 98]) if finite.size else (1.0, cap)
        far = max(min(far, cap), near * 1.01)
        tiles = [row.image] + [colourize_depth(d, near, far)[0] for d in (*preds, ref)]
        tiles += [_colorize_error(e) for e in errs]
        rows.append((f"frame {row.index}\n{near:.0f}–{far:.0f} m", tiles))
    titles = ["image"] + [f"{m}" for m in models] + [result.reference] + [f"error {m}" for m in models]
    ncol = len(titles)
    h, w = rows[0][1][0].shape[:2]
    fig, axes = plt.subplots(
        len(rows) + 1, ncol, figsize=(2.6 * ncol, 2.6 * h / w * (len(rows) + 0.25) + 0.4), squeeze=False,
        gridspec_kw={"height_ratios": [1.0] * len(rows) + [0.25]},
    )  # fmt: skip
    for r, (idx, tiles) in enumerate(rows):
        for c, tile in enumerate(tiles):
            ax = axes[r][c]
            ax.imshow(tile)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(titles[c], fontsize=9)
            if c == 0:
                ax.set_ylabel(idx, fontsize=8)
    # the key: the depth colours (under the depth tiles) and the error colours (under the error tiles)
    for ax in axes[-1]:
        ax.axis("off")
    depth_key = fig.add_subplot(axes[-1][1].get_gridspec()[-1, 1 : 2 + len(models)])
    depth_key.imshow(
        colourize_depth(np.geomspace(1.0, 100.0, 400)[None, :].repeat(22, 0), 1.0, 100.0)[0], aspect="auto"
    )
    depth_key.set_axis_off()
    depth_key.set_title("depth: inverse, from the row's near (bright) to its far (dark)", fontsize=8)
    error_key = fig.add_subplot(axes[-1][1].get_gridspec()[-1, 2 + len(models) :])
    error_key.imshow(_colorize_error(np.linspace(0, 0.5, 400)[None, :].repeat(22, 0)), aspect="auto")
    error_key.set_axis_off()
    error_key.set_title("error 0 … 0.5", fontsize=8)
    fig.subplots_adjust(wspace=0.02, hspace=0.05)
    return _png(fig)


def write_report(result: Comparison, out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pngs: dict[str, bytes] = {}
    pngs["accuracy_vs_fps.png"], pngs["rmse_vs_fps.png"] = scatter_plots(result)
    route = route_plots(result)
    if route is not None:
        pngs["error_along_route.png"] = route
    sheet = contact_sheet(result)
    if sheet is not None:
        pngs["contact_sheet.png"] = sheet
    for name, data in pngs.items():
        (out_dir / name).write_bytes(data)

    warn = ""
    if any(r.untrained for r in result.models.values()):
        warn = '<p class="warn">Some models run with <b>untrained</b> weights (marked †). Their accuracy is meaningless until trained weights are installed; the report shows the pipeline works end to end.</p>'  # fmt: skip
    if not result.record_complete:
        warn += '<p class="warn">The record was unfinished (the recorder stopped without closing it); this report covers what could be read.</p>'  # fmt: skip
    bench_row = ""
    if result.bench:
        bench_row = f"<tr><td>bench</td><td>{html.escape(result.bench['machine'])}, {result.bench['threads']} threads</td></tr>"  # fmt: skip
    meta = (
        '<table class="meta">'
        f"<tr><td>record</td><td>{html.escape(result.record)}</td></tr>"
        f"<tr><td>frames</td><td>{result.frames} ({result.frames_scored} scored, every {result.every})</td></tr>"
        f"<tr><td>duration</td><td>{result.duration_s:.1f} s</td></tr>"
        f"<tr><td>reference</td><td>{html.escape(result.reference)}</td></tr>"
        f"<tr><td>software</td><td>{_software(result.software)}</td></tr>" + bench_row + "</table>"
    )
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>uavdepth comparison — {html.escape(Path(result.record).name)}</title>",
        f"<style>{CSS}</style></head><body>",
        "<h1>Depth model comparison</h1>",
        meta,
        warn,
        "<h2>Deployment</h2>",
        deployment_table(result),
        "<h2>Accuracy</h2>",
        accuracy_table(result),
        "<h2>Speed and temporal consistency</h2>",
        speed_table(result),
        "<h2>Accuracy and RMSE vs FPS</h2>",
        _img_tag(pngs["accuracy_vs_fps.png"], "accuracy vs FPS"),
        _img_tag(pngs["rmse_vs_fps.png"], "RMSE vs FPS"),
        "<p>Bars: the middle half (25th–75th percentile) of each model's per-frame values. Axes start at zero.</p>",
        _untrained_note(result),
    ]
    if route is not None:
        parts += ["<h2>Error along the route</h2>", _img_tag(route, "error along the route"), _untrained_note(result)]
    if sheet is not None:
        parts += [
            f"<h2>Contact sheet (every {result.sheet_every} frames)</h2>",
            "<p>Depth drawn as inverse depth (near is bright) after median scaling, each row from its near to its far "
            "depth (in metres beside the row; the keys are below); error is |d − d*| / d* (0 to 0.5).</p>",
            _img_tag(sheet, "contact sheet"),
            _untrained_note(result),
        ]
    parts.append("</body></html>")
    path = out_dir / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
