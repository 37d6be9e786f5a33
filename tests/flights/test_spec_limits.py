"""Spec values and YAML documents that must be refused: NaN/inf anywhere, alias bombs, huge or deep files.

Each is one ConfigError naming the file, line and key path (``file:line: key.path: message``), fast.
"""

import time

import pytest

from flights.common.config import MAX_YAML_BYTES, ConfigError, load_yaml, parse_yaml
from flights.common.errors import UserError
from flights.spec import load_spec, parse_spec
from mission.spec import MAX_ROUTE_ITEMS

BASE = """\
mission:
  home: {lat: 47.0, lon: 8.0, alt: 400}
  cruise_speed: 6
  route:
    - {type: takeoff, alt: 20}
    - {type: waypoint, north: 10, east: 5, alt: 25, speed: 4}
    - {type: loiter, lat: 47.0001, lon: 8.0001, alt: 25, time: 5}
  rally:
    - {lat: 47.0002, lon: 8.0002}
  geofence:
    polygons:
      - points: [[46.99, 7.99], [47.01, 7.99], [47.01, 8.01]]
    circles:
      - {lat: 47.0, lon: 8.0, radius: 500}
vehicle: {connect_timeout: 20}
camera: {rate_hz: 15}
"""


@pytest.mark.parametrize(
    "old, new, path, line",
    [
        ("lat: 47.0, lon: 8.0, alt: 400", "lat: .nan, lon: 8.0, alt: 400", "mission.home.lat", 2),
        ("lat: 47.0, lon: 8.0, alt: 400", "lat: 47.0, lon: 8.0, alt: .inf", "mission.home.alt", 2),
        ("cruise_speed: 6", "cruise_speed: .nan", "mission.cruise_speed", 3),
        ("alt: 25, speed: 4", "alt: 25, speed: .nan", "mission.route[1].speed", 6),
        ("north: 10, east: 5", "north: -.inf, east: 5", "mission.route[1].north", 6),
        ("alt: 25, time: 5", "alt: .NaN, time: 5", "mission.route[2].alt", 7),
        ("lon: 8.0001, alt", "lon: .nan, alt", "mission.route[2].lon", 7),
        ("- {lat: 47.0002, lon: 8.0002}", "- {lat: .nan, lon: 8.0002}", "mission.rally[0].lat", 9),
        ("- {lat: 47.0002, lon: 8.0002}", "- {lat: 91, lon: 8.0002}", "mission.rally[0].lat", 9),
        ("[47.01, 8.01]]", "[47.01, .nan]]", "mission.geofence.polygons[0].points[2][1]", 12),
        ("[47.01, 8.01]]", "[91.5, 8.01]]", "mission.geofence.polygons[0].points[2][0]", 12),
        ("[46.99, 7.99], [47.01", "[46.99, 187.99], [47.01", "mission.geofence.polygons[0].points[0][1]", 12),
        ("radius: 500", "radius: .inf", "mission.geofence.circles[0].radius", 14),
        ("north: 10, east: 5", "north: 1.0e+9, east: 5", "mission.route[1].north", 6),  # would wrap round the Earth
        ("connect_timeout: 20", "connect_timeout: .nan", "vehicle.connect_timeout", 15),
        ("rate_hz: 15", "rate_hz: .nan", "camera.rate_hz", 16),
    ],
)
def test_non_finite_or_out_of_range_numbers_name_key_and_line(old, new, path, line):
    assert old in BASE
    with pytest.raises(ConfigError) as err:
        parse_spec(BASE.replace(old, new), "bad.yaml")
    assert (err.value.path, err.value.line) == (path, line), str(err.value)
    assert str(err.value).startswith(f"bad.yaml:{line}: {path}: ")
    assert any(w in str(err.value) for w in ("finite", "out of range")), str(err.value)


def test_survey_polygon_points_are_range_checked():
    survey = "    - {type: survey, polygon: [[47.0, 8.0], [47.001, 8.0], [95.0, 8.001]], alt: 30}\n"
    text = BASE.replace("  rally:\n", survey + "  rally:\n")
    with pytest.raises(ConfigError) as err:
        parse_spec(text, "s.yaml")
    assert err.value.path == "mission.route[3].polygon[2][0]" and "out of range [-90, 90]" in str(err.value)


def test_raw_mavlink_params_take_null_not_nan():
    text = BASE.replace("  rally:\n", "    - {type: mavlink, command: 183, params: [9, .nan, null, null]}\n  rally:\n")
    with pytest.raises(ConfigError) as err:
        parse_spec(text, "m.yaml")
    assert err.value.path == "mission.route[3].params[1]" and "finite" in str(err.value)


def test_huge_integer_for_a_float_is_a_message():
    with pytest.raises(ConfigError, match=r"mission\.home\.alt: .*too large"):
        parse_spec(BASE.replace("alt: 400", "alt: " + "9" * 400), "big.yaml")


def test_a_route_with_more_than_max_items_is_refused_before_building_them():
    items = "".join("    - {type: rtl}\n" for _ in range(MAX_ROUTE_ITEMS + 1))
    text = "mission:\n  home: {lat: 47.0, lon: 8.0}\n  route:\n" + items
    with pytest.raises(ConfigError) as err:
        parse_spec(text, "long.yaml")
    assert err.value.path == "mission.route"
    assert f"{MAX_ROUTE_ITEMS + 1} entries; at most {MAX_ROUTE_ITEMS}" in str(err.value)


# ---------------------------------------------------------------------------
# YAML documents that would hang or eat memory
# ---------------------------------------------------------------------------

BOMB = """\
a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]
b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]
c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]
d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]
e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]
f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]
g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]
h: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]
i: &i [*h,*h,*h,*h,*h,*h,*h,*h,*h]
mission: {home: {lat: 1, lon: 2}, route: *i}
"""


def test_an_alias_bomb_is_refused_quickly():
    assert len(BOMB) < 1024
    start = time.monotonic()
    with pytest.raises(ConfigError, match=r"bomb\.yaml:\d+: .*values once aliases are expanded"):
        parse_spec(BOMB, "bomb.yaml")
    assert time.monotonic() - start < 20


def test_a_recursive_alias_is_refused():
    with pytest.raises(ConfigError, match=r"nested deeper than"):
        parse_yaml("a: &a [*a]\n", "loop.yaml")


def test_yaml_nested_100k_deep_is_a_message():
    block = "".join(" " * i + "a:\n" for i in range(1500))
    for text in ("[" * 100_000 + "]" * 100_000, block, "[" * 100 + "]" * 100):
        with pytest.raises(ConfigError, match=r"deep\.yaml(:\d+)?: .*(nest|deep)"):
            parse_yaml(text, "deep.yaml")


def test_a_huge_file_is_refused_without_reading_it(tmp_path):
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:
        f.truncate(50 * 2**20)  # sparse: 50 MB on paper, nothing on disk
    with pytest.raises(UserError, match=rf"big\.yaml: .*more than the {MAX_YAML_BYTES // 2**20} MB"):
        load_spec(big)
    with pytest.raises(UserError, match=r"more than the"):
        load_yaml(big)
    with pytest.raises(ConfigError, match=r"more than the"):
        parse_yaml("#" * (MAX_YAML_BYTES + 1), "long.yaml")


@pytest.mark.parametrize(
    "text, words",
    [
        ("? [a, b]\n: 1\n", "mapping keys must be plain names"),
        ("a: !!python/object/apply:os.system [echo hi]\n", "cannot read this value"),
        ("a: !!float abc\n", "cannot read this value"),
        ("a: !!timestamp nope\n", "cannot read this value"),
        ("a: " + "1" * 5000 + "\n", "cannot read this value"),
    ],
)
def test_odd_yaml_values_are_messages(text, words):
    with pytest.raises(ConfigError, match=words):
        parse_yaml(text, "odd.yaml")


@pytest.mark.parametrize(
    "sim, words",
    [
        ('{wind: "abc@xyz"}', r"vehicle\.sim: wind 'abc@xyz': expected SPEED@DIR"),
        ('{faults: ["bogus@-1"]}', r"vehicle\.sim: fault 'bogus@-1': the time must be >= 0 s"),
        ('{faults: ["bogus@5"]}', r"unknown fault 'bogus'; choose from gps-loss"),
        ('{faults: ["motor-failure:9@5"]}', r"motor number must be 1\.\.8"),
    ],
)
def test_sim_options_only_the_sim_child_checked_are_refused_by_spec(sim, words):
    """Once a `fly` traceback from the sim child ('I/O operation on closed file'); now the spec's own message."""
    text = BASE.replace("vehicle: {connect_timeout: 20}", f"vehicle: {{connect_timeout: 20, sim: {sim}}}")
    with pytest.raises(ConfigError, match=words):
        parse_spec(text, "s.yaml")
    ok = BASE.replace("vehicle: {connect_timeout: 20}", 'vehicle: {sim: {wind: "4@270", faults: ["gps-loss@40"]}}')
    assert parse_spec(ok, "ok.yaml").vehicle.sim.faults == ("gps-loss@40",)


def test_spec_piped_into_head_is_not_a_traceback():
    """`uavdepth spec | head -1`: the reader is gone before we write (closed at once here, so it always is)."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "flights", "spec"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # long before the interpreter has started and written anything
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141  # as if killed by SIGPIPE, like any other tool in a pipe
    assert "Traceback" not in err and "BrokenPipe" not in err, err
