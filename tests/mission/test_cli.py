"""`uavdepth plan` and `uavdepth mission` as a user runs them: summaries, exports, and one-line errors with exit 2."""

import json

import pytest

from tests.helpers import free_udp_port

SPEC = """\
name: field
mission:
  home: {lat: 47.397742, lon: 8.545594, alt: 488.0}
  finish: rtl
  route:
    - {type: takeoff, alt: 40}
    - type: survey
      polygon_ne: [[20, 20], [20, 150], [120, 150], [120, 20]]
      alt: 40
  geofence:
    polygons:
      - points: [[47.3960, 8.5430], [47.4000, 8.5430], [47.4000, 8.5480], [47.3960, 8.5480]]
"""


def _no_traceback(out):
    assert "Traceback" not in out.stderr and "Traceback" not in out.stdout


def test_plan_prints_a_summary_and_exports_every_format(cli, tmp_path):
    spec = tmp_path / "field.yaml"
    spec.write_text(SPEC)
    files = [tmp_path / n for n in ("f.plan", "f.waypoints", "f.geojson", "f.yaml")]
    args = ["plan", str(spec), "--png", str(tmp_path / "f.png")]
    for f in files:
        args += ["--export", str(f)]
    out = cli(*args)
    assert out.returncode == 0, out.stderr
    for words in ("items", "length", "duration", "max altitude", "40.0 m above home", "fence", "check", "ok"):
        assert words in out.stdout
    assert all(f.stat().st_size > 100 for f in files) and (tmp_path / "f.png").stat().st_size > 10_000
    # The exported .plan plans back to the same summary.
    again = cli("plan", str(files[0]))
    assert again.returncode == 0, again.stderr
    n_items = lambda s: next(ln for ln in s.splitlines() if "items" in ln)  # noqa: E731
    assert n_items(again.stdout) == n_items(out.stdout)


def _plan_text(tmp_path, cli, edit):
    spec = tmp_path / "field.yaml"
    spec.write_text(SPEC)
    good = tmp_path / "good.plan"
    assert cli("plan", str(spec), "--export", str(good)).returncode == 0
    doc = json.loads(good.read_text())
    edit(doc)
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps(doc))
    return bad


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda d: d.update(fileType="Mission"), "QGroundControl's old .mission format"),
        (lambda d: d.update(version=3), "version: 3 is not supported"),
        (lambda d: d["mission"].pop("items"), "mission.items: required key is missing"),
    ],
)
def test_bad_plan_file_is_one_message_and_exit_2(cli, tmp_path, edit, words):
    bad = _plan_text(tmp_path, cli, edit)
    out = cli("plan", str(bad))
    assert out.returncode == 2
    _no_traceback(out)
    assert out.stderr.strip().count("\n") == 0
    assert out.stderr.startswith(f"uavdepth plan: error: {bad}: ") and words in out.stderr


def test_self_intersecting_polygon_and_waypoint_outside_fence_exit_2(cli, tmp_path):
    bowtie = tmp_path / "bowtie.yaml"
    bowtie.write_text(
        SPEC.replace("[[20, 20], [20, 150], [120, 150], [120, 20]]", "[[20, 20], [120, 150], [20, 150], [120, 20]]")
    )
    out = cli("plan", str(bowtie))
    assert out.returncode == 2
    _no_traceback(out)
    assert "survey: the polygon is not valid" in out.stderr and "self-intersecting" in out.stderr

    outside = tmp_path / "outside.yaml"
    outside.write_text(
        SPEC.replace("    - type: survey", "    - {type: waypoint, north: 900, east: 0, alt: 40}\n    - type: survey")
    )
    export = tmp_path / "never.plan"
    out = cli("plan", str(outside), "--export", str(export))
    assert out.returncode == 2
    _no_traceback(out)
    assert "error: item 2 at (47.40583" in out.stderr and "outside the geofence's inclusion zone" in out.stderr
    assert not export.exists()  # nothing is exported from a route with errors


def test_strict_turns_warnings_into_errors(cli, tmp_path):
    spec = tmp_path / "hover.yaml"
    spec.write_text(SPEC.replace("  finish: rtl\n", ""))
    ok = cli("plan", str(spec))
    assert ok.returncode == 0 and "hover at the end" in ok.stdout
    strict = cli("plan", str(spec), "--strict")
    assert strict.returncode == 2 and "error: item" in strict.stderr and "hover at the end" in strict.stderr


def test_bad_yaml_names_line_and_key(cli, tmp_path):
    spec = tmp_path / "typo.yaml"
    spec.write_text(SPEC.replace("alt: 40}", "altt: 40}"))
    out = cli("plan", str(spec))
    assert out.returncode == 2
    _no_traceback(out)
    assert f"{spec}:6: mission.route[0].altt: unknown key (did you mean 'alt'?)" in out.stderr


def test_plan_checks_the_whole_flight_spec_as_spec_does(cli, tmp_path):
    """A misspelt top-level key of a flight spec is refused by `plan` exactly as by `uavdepth spec`."""
    spec = tmp_path / "typo.yaml"
    spec.write_text("mision_typo: 1\n" + SPEC)
    out = cli("plan", str(spec))
    assert out.returncode == 2
    _no_traceback(out)
    assert f"{spec}:1: mision_typo: unknown key (did you mean 'mission'?)" in out.stderr
    assert out.stderr.split(": ", 1)[1] == cli("spec", str(spec)).stderr.split(": ", 1)[1]


def test_unreachable_url_is_one_message_and_exit_2(cli, tmp_path):
    port = free_udp_port()
    url = f"udpin://127.0.0.1:{port}"
    out = cli("mission", "download", "--connect", url, "--timeout", "1")
    assert out.returncode == 2
    _no_traceback(out)
    assert out.stderr.strip().splitlines()[-1] == (
        f"uavdepth mission: error: no heartbeat on {url} after 1 s — is the vehicle or `uavdepth sim` running?"
    )
    missing = cli("mission", "upload", str(tmp_path / "none.plan"), "--connect", url, "--timeout", "1")
    assert missing.returncode == 2 and missing.stderr.strip().endswith("none.plan: no such file")
    spec = tmp_path / "field.yaml"
    spec.write_text(SPEC)
    bogus = cli("mission", "upload", str(spec), "--connect", "bogus://nowhere", "--timeout", "1")
    assert bogus.returncode == 2
    _no_traceback(bogus)
    assert "bogus://nowhere: not a MAVLink connection URL — use udpin://127.0.0.1:14540" in bogus.stderr


def _null_coordinate_plan(tmp_path, cli):
    def edit(doc):
        wp = next(it for it in doc["mission"]["items"] if it["command"] == 16)
        wp["params"][4] = wp["params"][5] = None  # what QGC writes for a NaN latitude/longitude

    return _plan_text(tmp_path, cli, edit)


def test_plan_refuses_a_route_with_null_coordinates_and_exports_nothing(cli, tmp_path):
    bad = _null_coordinate_plan(tmp_path, cli)
    doc = json.loads(bad.read_text())
    k = next(i for i, it in enumerate(doc["mission"]["items"]) if it["command"] == 16)
    exports = [tmp_path / n for n in ("never.plan", "never.waypoints", "never.yaml", "never.geojson")]
    args = ["plan", str(bad), "--png", str(tmp_path / "never.png")]
    for f in exports:
        args += ["--export", str(f)]
    out = cli(*args)
    assert out.returncode == 2
    _no_traceback(out)
    assert "check" not in out.stdout  # no summary of a route that cannot exist
    assert out.stderr.strip() == (
        f"uavdepth plan: error: {bad}: mission.items[{k}].params[4]: latitude is null "
        "— every item in a global frame needs a position"
    )
    assert not any(f.exists() for f in exports) and not (tmp_path / "never.png").exists()


def test_mission_upload_of_a_nan_route_fails_on_the_route_before_connecting(cli, tmp_path):
    url = f"udpin://127.0.0.1:{free_udp_port()}"
    bad = _null_coordinate_plan(tmp_path, cli)
    out = cli("mission", "upload", str(bad), "--connect", url, "--timeout", "1")
    assert out.returncode == 2
    _no_traceback(out)
    assert out.stderr.strip().count("\n") == 0
    assert f"{bad}: mission.items[" in out.stderr and "latitude is null" in out.stderr
    assert "heartbeat" not in out.stderr and url not in out.stderr  # refused on the route, not the link

    wpl = tmp_path / "nan.waypoints"
    good = tmp_path / "good.waypoints"
    spec = tmp_path / "field.yaml"
    assert cli("plan", str(spec), "--export", str(good)).returncode == 0
    lines = good.read_text().splitlines()
    n = max(i for i, ln in enumerate(lines) if ln.split("\t")[3:4] == ["16"])  # the last waypoint
    fields = lines[n].split("\t")
    fields[8] = "nan"
    lines[n] = "\t".join(fields)
    wpl.write_text("\n".join(lines) + "\n")
    out = cli("mission", "upload", str(wpl), "--connect", url, "--timeout", "1")
    assert out.returncode == 2
    _no_traceback(out)
    assert f"{wpl}:{n + 1}: latitude is nan" in out.stderr and "heartbeat" not in out.stderr
