"""Sweep files: a base spec and overrides expanded into flights, each validated, keyed by its override set."""

from __future__ import annotations

import pytest
import yaml

from flights.common.errors import UserError
from flights.fleet.sweep import apply_override, flight_key, load_sweep

BASE = """
name: base
mission:
  home: {lat: 47.397742, lon: 8.545594, alt: 488.0}
  route:
    - {type: takeoff, alt: 10}
    - {type: waypoint, north: 30, east: 0, alt: 12}
    - {type: land}
vehicle:
  sim: {speed: 4}
"""


def _sweep(tmp_path, body: str):
    (tmp_path / "base.yaml").write_text(BASE)
    path = tmp_path / "sweep.yaml"
    path.write_text(body)
    return load_sweep(path)


def _specs(sweep):
    return [yaml.safe_load(j.spec_yaml) for j in sweep.jobs]


def test_a_grid_crossed_with_a_list_makes_every_combination_with_its_overrides_applied(tmp_path):
    sweep = _sweep(
        tmp_path,
        """
name: wind-alt
base: base.yaml
fly: {cpus: 1, models: []}
grid:
  vehicle.sim.wind: ["0@0", "6@270"]
  mission.route.*.alt: [20, 40]
flights:
  - {vehicle.sim.world_seed: 3}
  - {vehicle.sim.world_seed: 5, fly.timeout: 60}
""",
    )
    assert sweep.name == "wind-alt" and len(sweep.jobs) == 8
    combos = {(s["vehicle"]["sim"]["world_seed"], s["vehicle"]["sim"]["wind"], s["mission"]["route"][1]["alt"])
              for s in _specs(sweep)}  # fmt: skip
    assert combos == {(w, wind, alt) for w in (3, 5) for wind in ("0@0", "6@270") for alt in (20, 40)}
    for spec in _specs(sweep):
        # `*` set every route item that has an alt (take-off and waypoint), and left the land item alone
        route = spec["mission"]["route"]
        assert route[0]["alt"] == route[1]["alt"] and "alt" not in route[2]
        assert spec["vehicle"]["sim"]["speed"] == 4  # the base's own values stay
    seed5 = [j for j in sweep.jobs if j.overrides["vehicle.sim.world_seed"] == 5]
    assert all(j.fly["timeout"] == 60 and j.fly["cpus"] == 1 and j.fly["models"] == [] for j in seed5)
    assert all("fly.timeout" not in j.factors for j in seed5)  # how a flight is flown is no factor of the report
    assert len({j.name for j in sweep.jobs}) == 8


def test_a_flights_key_is_its_override_set_not_its_position(tmp_path):
    a = _sweep(tmp_path, "base: base.yaml\nflights:\n  - {vehicle.sim.seed: 1}\n  - {vehicle.sim.seed: 2}\n")
    b = _sweep(tmp_path, "base: base.yaml\nflights:\n  - {vehicle.sim.seed: 3}\n  - {vehicle.sim.seed: 2}\n"
                         "  - {vehicle.sim.seed: 1}\n")  # fmt: skip
    keys_a = {j.overrides["vehicle.sim.seed"]: j.key for j in a.jobs}
    keys_b = {j.overrides["vehicle.sim.seed"]: j.key for j in b.jobs}
    assert keys_a[1] == keys_b[1] and keys_a[2] == keys_b[2] and keys_b[3] not in keys_a.values()
    assert flight_key({"a": 1, "b": 2}) == flight_key({"b": 2, "a": 1})


def test_the_embedded_demo_spec_is_a_base_and_one_flight_without_overrides(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("base: demo\n")
    sweep = load_sweep(path)
    assert len(sweep.jobs) == 1 and sweep.jobs[0].overrides == {} and "demo-urban-loop" in sweep.jobs[0].spec_yaml


@pytest.mark.parametrize("body, message", [
    ("base: base.yaml\ngrid: {vehicle.sim.speeed: [1, 2]}\n", "2 of the sweep's flights have a bad spec"),
    ("base: base.yaml\ngrid: {vehicle.sim.speed: [1, -5]}\n", "1 of the sweep's flights have a bad spec"),
    ("base: base.yaml\nflights: [{mission.route.7.alt: 3}]\n", "no index of it"),
    ("base: base.yaml\nflights: [{fly.cpu: 3}]\n", "no such fly option"),
    ("base: base.yaml\nflights: [{vehicle.sim.seed: 1}, {vehicle.sim.seed: 1}]\n", "the same overrides"),
    ("base: nothere.yaml\n", "no such spec file"),
    ("grid: {vehicle.sim.seed: [1]}\n", "base: FILE"),
    ("base: base.yaml\ngrid: {vehicle.sim.seed: []}\n", "non-empty list"),
    ("base: base.yaml\nsweep: 3\n", "unknown key"),
])  # fmt: skip
def test_a_bad_sweep_is_refused_before_anything_flies_naming_what_is_wrong(tmp_path, body, message):
    with pytest.raises(UserError, match=message):
        _sweep(tmp_path, body)


def test_a_bad_override_names_its_flight_and_the_spec_error(tmp_path):
    with pytest.raises(UserError) as err:
        _sweep(tmp_path, "base: base.yaml\ngrid: {vehicle.sim.speed: [1, -5]}\n")
    text = str(err.value)
    assert '"vehicle.sim.speed": -5' in text and "speed" in text.splitlines()[1]


def test_apply_override_creates_missing_sections_and_refuses_a_value_as_a_section():
    spec = {"mission": {"route": [{"alt": 1}]}}
    apply_override(spec, "vehicle.sim.wind", "3@90")
    assert spec["vehicle"] == {"sim": {"wind": "3@90"}}
    with pytest.raises(UserError, match="is a value"):
        apply_override(spec, "vehicle.sim.wind.speed", 3)
    with pytest.raises(UserError, match="no item"):
        apply_override(spec, "mission.route.*.speed", 3)


def test_the_example_sweep_is_valid_and_crosses_its_list_with_its_grid():
    from tests.conftest import ROOT

    sweep = load_sweep(ROOT / "examples" / "sweep_wind_altitude.yaml")
    assert len(sweep.jobs) == 8 and all(j.fly["models"] == ["rtsmono-xs"] for j in sweep.jobs)
    assert sum("vehicle.sim.faults" in j.overrides for j in sweep.jobs) == 4


def _record_with_summary(path, end: str | None):
    from flights.record import RecordWriter

    path.parent.mkdir(parents=True, exist_ok=True)
    rec = RecordWriter(path)
    if end is not None:
        rec.write_metadata("summary", {"end": end, "end_reason": f"ended {end}"})
    rec.close()
    return path


def test_a_flight_is_complete_by_its_flight_json_or_else_by_its_records_own_summary(tmp_path):
    """What --resume trusts: batch's flight.json, or (records flown into the layout by fly or training_data) the
    record's summary; a timed-out or unreadable record is not complete."""
    from flights.fleet.batch import complete_flight

    legacy = _record_with_summary(tmp_path / "legacy" / "record.mcap", "complete")
    assert complete_flight(legacy.parent)["status"] == "complete"
    assert complete_flight(_record_with_summary(tmp_path / "late" / "record.mcap", "timeout").parent) is None
    assert complete_flight(_record_with_summary(tmp_path / "bare" / "record.mcap", None).parent) is None
    cut = tmp_path / "cut" / "record.mcap"
    cut.parent.mkdir()
    cut.write_bytes(legacy.read_bytes()[:40])
    assert complete_flight(cut.parent) is None
    failed = _record_with_summary(tmp_path / "failed" / "record.mcap", "complete").parent
    (failed / "flight.json").write_text('{"status": "failed"}')  # batch's own verdict wins
    assert complete_flight(failed) is None
    assert complete_flight(tmp_path / "nothing") is None


def test_fly_tags_are_key_value_pairs():
    from flights.fly import parse_tags

    assert parse_tags(["site=field-3", "run=a=b"]) == {"site": "field-3", "run": "a=b"}
    for bad in ("novalue", "=x"):
        with pytest.raises(UserError, match="KEY=VALUE"):
            parse_tags([bad])


def test_the_batch_view_counts_flights_shows_each_running_ones_phase_and_prints_lines_in_a_log(tmp_path, capsys):
    from rich.console import Console

    from flights.fleet.batch import FlightResult
    from flights.fleet.view import BatchView

    sweep = _sweep(tmp_path, "base: base.yaml\nflights: [{vehicle.sim.seed: 1}, {vehicle.sim.seed: 2}, "
                             "{vehicle.sim.seed: 3}]\n")  # fmt: skip
    a, b, c = sweep.jobs
    with BatchView(sweep, sweep.jobs, "Ray: 2 node(s)", live=False) as view:
        assert view.eta_s() is None  # nothing finished: no estimate yet
        view.update({b.key: ("status: AUTO.MISSION | height 10.0 m", "abcd1234", 0.0),
                     a.key: ("complete", "abcd1234", 0.0)})  # fmt: skip
        view.finished(FlightResult(a.key, a.name, "complete", node_id="abcd1234ffff", wall_s=20.0))
        view.finished(FlightResult(c.key, c.name, "failed", error="fly exited 1: boom"))
        assert view.done == 1 and view.failed == 1 and set(view.phases) == {b.key}
        assert view.eta_s() is not None and view.eta_s() >= 0
        console = Console(record=True, width=200)
        console.print(view._render())
    table = console.export_text()
    assert "1 done · 1 running · 1 failed · 0 queued" in table and "AUTO.MISSION" in table and b.name in table
    out = capsys.readouterr().out
    assert "batch: 3 flight(s) to fly on Ray: 2 node(s)" in out
    assert (
        f"[1/3] {a.name}: complete on node abcd1234 in 20 s" in out and f"{c.name}: failed: fly exited 1: boom" in out
    )
