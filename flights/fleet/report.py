"""The fleet report: every flight's scores in one table, overall metrics with confidence intervals, breakdowns.

Input: each flight's ``metrics.json`` (as ``uavdepth compare`` writes it) and its
record's ``tags`` (a batch flight's overrides).  Output in ``out/``:

* ``metrics.json`` — ``flights`` (one row per flight and model), ``overall``
  (per model and metric: mean across flights, its 95 % bootstrap confidence
  interval — flights resampled, 10,000 times, seed 0 — and n), and ``by_factor``
  (per sweep factor with more than one value: each value's mean per model);
* ``abs_rel_by_flight.png`` and ``abs_rel_by_<factor>.png``;
* ``report.html`` with the tables and the plots, linking each flight's own report.

A flight counts once whatever its length: the question a fleet answers is how
a model does across flights, so frames of a long flight do not outvote others.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

METRICS = ("abs_rel", "rmse", "a1")  # lower, lower, higher is better
BOOTSTRAP = 10_000


def flight_rows(results) -> list[dict]:
    """One row per (flight, model): the flight's name, factors, node and the model's overall scores."""
    rows = []
    for r in results:
        if r.status != "done" or not r.metrics:
            continue
        m, tags = r.metrics, r.metrics.get("tags", {})
        name = Path(r.record.rstrip("/")).parent.name or Path(r.record).stem
        for model, s in m["models"].items():
            o = s.get("overall") or {}
            rows.append({"flight": name, "record": r.record, "report": r.out, "model": model,
                         "factors": tags.get("overrides") or {}, "node_id": tags.get("node_id"),
                         "frames": s.get("frames_scored"), "fps_model": s.get("fps_model"),
                         "tc_abs_rel": (s.get("temporal_consistency") or {}).get("tc_abs_rel"),
                         **{k: o.get(k) for k in METRICS}})  # fmt: skip
    return rows


def mean_ci(values, seed: int = 0) -> dict:
    """Mean, 95 % bootstrap interval (None below two values) and n of the finite ``values``."""
    v = np.array([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "ci95": None, "n": 0}
    ci = None
    if v.size > 1:
        means = v[np.random.default_rng(seed).integers(0, v.size, (BOOTSTRAP, v.size))].mean(1)
        ci = [float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))]
    return {"mean": float(v.mean()), "ci95": ci, "n": int(v.size)}


def summarise(rows: list[dict]) -> dict:
    models = sorted({r["model"] for r in rows})
    overall = {
        m: {k: mean_ci([r[k] for r in rows if r["model"] == m]) for k in (*METRICS, "fps_model")} for m in models
    }
    factors = sorted({f for r in rows for f in r["factors"]})
    by_factor = {}
    for f in factors:
        values = sorted({json.dumps(r["factors"].get(f)) for r in rows})
        if len(values) < 2:
            continue
        by_factor[f] = {v: {m: mean_ci([r["abs_rel"] for r in rows if r["model"] == m
                                        and json.dumps(r["factors"].get(f)) == v]) for m in models}
                        for v in values}  # fmt: skip
    return {"models": models, "overall": overall, "by_factor": by_factor}


def _plot_by_flight(rows, models, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    flights = sorted({r["flight"] for r in rows})
    fig, ax = plt.subplots(figsize=(max(5, 0.5 * len(flights) * len(models)), 3.2))
    width = 0.8 / max(1, len(models))
    for i, m in enumerate(models):
        vals = [next((r["abs_rel"] for r in rows if r["flight"] == f and r["model"] == m), np.nan) for f in flights]
        ax.bar(np.arange(len(flights)) + i * width, vals, width, label=m)
    ax.set_xticks(np.arange(len(flights)) + 0.4 - width / 2, flights, rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("Abs Rel ↓")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_factor(factor, table, models, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(table)
    decoded = [json.loads(k) for k in keys]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in decoded)
    xs = np.array(decoded, dtype=float) if numeric else np.arange(len(keys))
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for i, m in enumerate(models):
        x = xs if numeric else xs + (i - (len(models) - 1) / 2) * 0.08  # categories: side by side, no lines
        mean = np.array([np.nan if table[k][m]["mean"] is None else table[k][m]["mean"] for k in keys])
        lo = np.array([(table[k][m]["ci95"] or [np.nan])[0] for k in keys])
        hi = np.array([(table[k][m]["ci95"] or [np.nan, np.nan])[1] for k in keys])
        order = np.argsort(xs)
        ax.errorbar(x[order], mean[order], yerr=np.nan_to_num([mean - lo, hi - mean])[:, order], marker="o",
                    capsize=3, label=m, linestyle="-" if numeric else "none")  # fmt: skip
    if not numeric:
        ax.set_xticks(xs, [str(v) for v in decoded], fontsize=8)
    ax.set_xlabel(factor)
    ax.set_ylabel("Abs Rel ↓ (mean over flights, 95 % CI)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v, digits=3) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _fmt_ci(v: dict) -> str:
    """``mean [lo, hi]`` of a :func:`mean_ci` result (dashes where there is none)."""
    lo, hi = v["ci95"] or (None, None)
    return f"{_fmt(v['mean'])} [{_fmt(lo)}, {_fmt(hi)}]"


def write_fleet_report(results, out: str | Path) -> tuple[Path, Path]:
    """metrics.json, the plots and report.html in ``out``; returns (metrics.json, report.html)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = flight_rows(results)
    s = summarise(rows)
    failed = [{"record": r.record, "error": r.error} for r in results if r.status == "failed"]
    metrics = {"flights": rows, "overall": s["overall"], "by_factor": s["by_factor"], "failed": failed,
               "ci": f"95 % bootstrap over flights ({BOOTSTRAP} resamples, seed 0)"}  # fmt: skip
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=2, default=str))
    plots = []
    if rows:
        _plot_by_flight(rows, s["models"], out / "abs_rel_by_flight.png")
        plots.append("abs_rel_by_flight.png")
    for factor, table in s["by_factor"].items():
        name = "abs_rel_by_" + "".join(c if c.isalnum() else "_" for c in factor) + ".png"
        _plot_factor(factor, table, s["models"], out / name)
        plots.append(name)
    e = html.escape
    overall = "".join(
        f"<tr><td>{e(m)}</td>" + "".join(
            f"<td>{_fmt_ci(s['overall'][m][k])}</td>" for k in METRICS) + f"<td>{s['overall'][m]['abs_rel']['n']}</td></tr>"
        for m in s["models"])  # fmt: skip
    per_flight = "".join(
        f"<tr><td><a href='{e(str(Path(r['report'] or '.') / 'report.html'))}'>{e(r['flight'])}</a></td>"
        f"<td>{e(r['model'])}</td><td>{e(json.dumps(r['factors']))}</td><td>{_fmt(r['abs_rel'])}</td>"
        f"<td>{_fmt(r['a1'])}</td><td>{_fmt(r['fps_model'], 1)}</td><td>{e(str(r['node_id'] or '')[:8])}</td></tr>"
        for r in rows)  # fmt: skip
    fails = "".join(f"<li>{e(f['record'])}: {e(str(f['error']))}</li>" for f in failed)
    page = (f"<!doctype html><meta charset='utf-8'><title>Fleet report</title>"
            f"<style>body{{font-family:sans-serif;margin:2em}}td,th{{padding:2px 8px;text-align:right}}"
            f"td:first-child,th:first-child{{text-align:left}}</style><h1>Fleet report: {len(results)} flights</h1>"
            f"<h2>Overall (mean across flights, {e(metrics['ci'])})</h2><table><tr><th>model</th><th>Abs Rel ↓</th>"
            f"<th>RMSE ↓</th><th>δ&lt;1.25 ↑</th><th>flights</th></tr>{overall}</table>"
            + "".join(f"<p><img src='{p}'></p>" for p in plots)
            + f"<h2>Every flight</h2><table><tr><th>flight</th><th>model</th><th>factors</th><th>Abs Rel</th>"
            f"<th>δ1</th><th>FPS</th><th>node</th></tr>{per_flight}</table>"
            + (f"<h2>Failed</h2><ul>{fails}</ul>" if fails else ""))  # fmt: skip
    html_path = out / "report.html"
    html_path.write_text(page)
    return metrics_path, html_path


def print_fleet_summary(metrics: dict) -> None:
    import sys

    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"fleet: {len({r['flight'] for r in metrics['flights']})} flights scored, mean [95 % CI]")
    for col in ("model", "Abs Rel ↓", "RMSE ↓", "δ<1.25 ↑", "flights"):
        table.add_column(col, justify="left" if col == "model" else "right")
    for m, v in metrics["overall"].items():
        table.add_row(m, *(_fmt_ci(v[k]) for k in METRICS), str(v["abs_rel"]["n"]))
    Console(width=None if sys.stdout.isatty() else 160).print(table)
    for f in metrics["failed"]:
        print(f"failed: {f['record']}: {f['error']}")
