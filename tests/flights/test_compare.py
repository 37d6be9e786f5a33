"""compare: truth pass-through scores exactly zero, worse models score worse, no-truth records use a reference."""

import json
from html import escape as html_escape

import numpy as np
import pytest

from flights.common.errors import UserError
from flights.compare import compare, run_compare
from flights.record import RecordWriter
from flights.synthetic import write_synthetic_record


def passthrough(d, rng):
    return d.copy()


def scaled_noisy(d, rng):  # a relative model: wrong global scale (fixed by median scaling) plus 10% noise
    return 0.37 * d * (1 + rng.normal(0, 0.1, d.shape))


def half_res(d, rng):  # another resolution than the truth: resized before scoring
    return np.where(np.isfinite(d), d, 200.0)[::2, ::2] * 2.0


MODELS = {"passthrough": passthrough, "noisy": scaled_noisy, "halfres": half_res}


@pytest.fixture(scope="module")
def sim_record(tmp_path_factory):
    return write_synthetic_record(tmp_path_factory.mktemp("cmp") / "sim.mcap", n_frames=16, models=MODELS)


def test_passthrough_of_truth_scores_exactly_zero(sim_record):
    res = compare(sim_record, progress=False)
    assert res.reference == "truth"
    m = res.models["passthrough"].overall
    assert m["abs_rel"] == 0.0 and m["sq_rel"] == 0.0 and m["rmse"] == 0.0 and m["rmse_log"] == 0.0
    assert m["a1"] == m["a2"] == m["a3"] == 1.0
    assert m["scale"] == 1.0
    assert res.models["passthrough"].frames_scored == 16


def test_worse_models_score_worse_and_temporal_consistency_sees_it(sim_record):
    res = compare(sim_record, progress=False)
    noisy = res.models["noisy"]
    assert 0.05 < noisy.overall["abs_rel"] < 0.15  # median scaling removed the 0.37 scale
    assert noisy.overall["scale"] == pytest.approx(1 / 0.37, rel=0.05)
    tc_truth = res.models["passthrough"].temporal_consistency["tc_abs_rel"]
    tc_noisy = noisy.temporal_consistency["tc_abs_rel"]
    assert tc_truth < 0.01  # exact depth + exact poses: only pixel quantisation
    assert tc_noisy > 5 * tc_truth
    assert res.reference_temporal_consistency == pytest.approx(tc_truth, abs=1e-6)
    assert res.models["halfres"].overall["abs_rel"] < 0.05
    assert res.models["passthrough"].latency_ms["mean"] == pytest.approx(21.0)
    assert res.models["passthrough"].fps_model == pytest.approx(1000 / 21.0)


def test_every_n_scores_a_subset(sim_record):
    res = compare(sim_record, every=4, progress=False)
    assert [p["index"] for p in res.models["noisy"].per_frame] == [0, 4, 8, 12]


def test_report_and_metrics_files(sim_record, tmp_path):
    metrics, report = run_compare(sim_record, out_dir=tmp_path / "rep", progress=False)
    data = json.loads(metrics.read_text())
    assert set(data["models"]) == set(MODELS)
    html = report.read_text()
    assert "Abs Rel" in html and "δ<1.25" in html and "data:image/png;base64," in html
    assert "Contact sheet" in html and "Error along the route" in html
    assert 'src="http' not in html  # self-contained
    for png in ("accuracy_vs_fps.png", "rmse_vs_fps.png", "error_along_route.png", "contact_sheet.png"):
        assert (tmp_path / "rep" / png).stat().st_size > 1000
    # pair counts beside temporal consistency, what ran each model, and the software versions
    assert "TC pairs" in html and "<th>backend</th>" in html and "<td>software</td>" in html
    pairs = data["models"]["noisy"]["temporal_consistency"]["pairs"]
    assert pairs > 0 and f"<td>{pairs}</td>" in html


def test_a_tie_is_not_bold(tmp_path):
    """Two models with the same scores: neither is "best" (bold would turn a tie into a ranking)."""
    from flights.report import accuracy_table

    path = write_synthetic_record(tmp_path / "tie.mcap", n_frames=4, models={"a": passthrough, "b": passthrough})
    assert "<b>" not in accuracy_table(compare(path, progress=False))
    path = write_synthetic_record(tmp_path / "two.mcap", n_frames=4, models={"a": passthrough, "b": scaled_noisy})
    # a wins five metrics; at δ<1.25² and δ<1.25³ both score 1.000, a tie, so no bold there
    assert accuracy_table(compare(path, progress=False)).count("<b>") == 5


def test_untrained_models_are_flagged_on_every_table(tmp_path):
    path = tmp_path / "u.mcap"
    write_synthetic_record(path, n_frames=4, models={"rtsmono-xs": scaled_noisy})
    # the card written by the synthetic record says "synthetic"; mark it untrained as perception's cards do
    res = compare(path, progress=False)
    res.models["rtsmono-xs"].untrained = True
    from flights.report import write_report

    html = write_report(res, tmp_path / "rep").read_text()
    assert html.count("untrained weights: rtsmono-xs") >= 3  # both tables and the plots


def test_record_without_truth_uses_the_reference_model(tmp_path):
    path = write_synthetic_record(tmp_path / "real.mcap", n_frames=6, models={"a": passthrough, "b": scaled_noisy}, truth=False)  # fmt: skip
    res = compare(path, progress=False)
    assert res.reference == "a" and list(res.models) == ["b"]
    assert res.models["b"].overall["abs_rel"] > 0.05
    with pytest.raises(UserError, match="no /truth/depth.*--reference MODEL.*a, b"):
        compare(path, reference="truth", progress=False)
    with pytest.raises(UserError, match="'zz': not in"):
        compare(path, reference="zz", progress=False)


def test_record_without_camera_frames(tmp_path):
    path = tmp_path / "empty.mcap"
    with RecordWriter(path) as w:
        w.log_telemetry(1, {"armed": False})
    with pytest.raises(UserError, match="no camera frames"):
        compare(path, progress=False)


def test_bench_times_every_known_model_alike_and_skips_an_unknown_one_with_its_reason(tmp_path):
    """compare --bench: each model the record names is timed here the same way; one this install lacks is named."""
    from flights.report import write_report
    from perception.registry import get_card

    path = write_synthetic_record(tmp_path / "b.mcap", n_frames=4, models={"rtsmono-xs": scaled_noisy, "mine": passthrough})  # fmt: skip
    res = compare(path, progress=False, bench_s=0.3)
    xs, mine = res.models["rtsmono-xs"].bench, res.models["mine"].bench
    assert xs["fps"] > 0 and xs["runs"] >= 1 and xs["skipped"] is None
    assert xs["latency_ms"]["p50"] <= xs["latency_ms"]["p95"]
    assert xs["fps"] == pytest.approx(1000 / xs["latency_ms"]["p50"])
    assert tuple(xs["input_size"]) == tuple(get_card("rtsmono-xs").input.size)
    assert mine["fps"] is None and "mine" in mine["skipped"]
    assert res.bench["seconds"] == 0.3 and res.bench["threads"] == 2 and "cores" in res.bench["machine"]
    # metrics.json and the report's deployment table carry it
    metrics, report = run_compare(path, out_dir=tmp_path / "rep", progress=False, bench_s=0.3)
    data = json.loads(metrics.read_text())
    assert data["models"]["rtsmono-xs"]["bench"]["fps"] > 0 and data["models"]["mine"]["bench"]["skipped"]
    html = report.read_text()
    deployment = html.split("<h2>Deployment</h2>", 1)[1].split("</table>", 1)[0]
    assert "timed for every model the same way" in deployment
    assert f"<td>{data['models']['rtsmono-xs']['bench']['fps']:.1f}</td>" in deployment
    assert f'title="{html_escape(mine["skipped"])}">–' in deployment  # the unknown model's dash says why
    # without a bench the table says so, and no model has bench figures
    html = write_report(compare(path, progress=False), tmp_path / "rep0").read_text()
    assert "No bench ran for this report" in html


def test_the_accuracy_table_shows_each_models_spread_over_frames(sim_record):
    """The middle half of each model's per-frame Abs Rel is printed beside its mean (no spread, no ranking)."""
    from flights.report import accuracy_table, spread

    res = compare(sim_record, progress=False)
    noisy = res.models["noisy"]
    lo, hi = spread(noisy, "abs_rel")
    per_frame = [p["abs_rel"] for p in noisy.per_frame]
    assert (lo, hi) == pytest.approx(tuple(np.percentile(per_frame, [25, 75])))
    assert lo < noisy.overall["abs_rel"] < hi
    assert spread(res.models["passthrough"], "abs_rel") == (0.0, 0.0)
    assert f"<td>{lo:.3f}–{hi:.3f}</td>" in accuracy_table(res)
