"""Flight spec loading: defaults, typed objects, and errors that name file, key path and line."""

import dataclasses

import pytest

from flights.common.config import ConfigError
from flights.spec import FlightSpec, load_demo_spec, parse_spec
from mission.spec import LoiterItem, TakeoffItem, WaypointItem

MINIMAL = """
mission:
  home: {lat: 47.0, lon: 8.0, alt: 400}
  route:
    - {type: takeoff, alt: 20}
    - {type: waypoint, north: 10, east: 5, alt: 25}
"""


def test_demo_spec_loads_and_flies_about_a_km_at_30_to_40_m():
    spec = load_demo_spec()
    assert isinstance(spec, FlightSpec)
    wps = [i for i in spec.mission.route if isinstance(i, (WaypointItem, LoiterItem))]
    assert all(30 <= w.alt <= 40 for w in wps)
    pts = [(0.0, 0.0)] + [(w.north, w.east) for w in wps] + [(0.0, 0.0)]
    length = sum(((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5 for a, b in zip(pts, pts[1:]))
    assert 800 <= length <= 1300
    assert spec.perception.models == ("rtsmono-xs",)
    assert spec.camera.source == "sim" and (spec.camera.width, spec.camera.height) == (480, 270)


def test_minimal_spec_gets_defaults_and_is_immutable():
    spec = parse_spec(MINIMAL, "mini.yaml")
    assert spec.mission.home.lat == 47.0
    assert spec.mission.route[0] == TakeoffItem(alt=20.0)
    assert spec.mission.route[1].north == 10.0
    assert spec.camera.mount.pitch_deg == -15.0
    assert spec.record.image_encoding == "jpeg"
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.mission.home.lat = 1.0  # type: ignore[misc]
    K = spec.camera.camera_intrinsics().K
    assert K[0, 2] == 240 and K[1, 2] == 135
    assert abs(K[0, 0] - 240.0) < 1e-9  # 90° horizontal field of view on 480 px


@pytest.mark.parametrize(
    "edit, path, line, words",
    [
        (("alt: 25}", "altt: 25}"), "mission.route[1].altt", 6, "did you mean 'alt'"),
        (("alt: 25}", "alt: high}"), "mission.route[1].alt", 6, "expected a number"),
        (("alt: 25}", "alt: 99999}"), "mission.route[1].alt", 6, "out of range"),
        (("type: waypoint", "type: wayponit"), "mission.route[1].type", 6, "did you mean 'waypoint'"),
        (("lat: 47.0", "lat: 147.0"), "mission.home.lat", 3, "out of range"),
        (("north: 10, east: 5", "north: 10"), "mission.route[1]", 6, "north and east must be given together"),
    ],
)
def test_bad_values_name_key_path_and_line(edit, path, line, words):
    text = MINIMAL.replace(*edit)
    with pytest.raises(ConfigError) as err:
        parse_spec(text, "bad.yaml")
    assert err.value.path == path
    assert err.value.line == line
    assert words in str(err.value)
    assert str(err.value).startswith(f"bad.yaml:{line}: {path}: ")


def test_missing_required_and_unknown_section():
    with pytest.raises(ConfigError, match=r"mission: required key is missing"):
        parse_spec("camera: {width: 640}\n", "x.yaml")
    with pytest.raises(ConfigError, match=r"x.yaml:4: camrea: unknown key \(did you mean 'camera'\?\)"):
        parse_spec("mission:\n  home: {lat: 1, lon: 2}\n\ncamrea: {}\n", "x.yaml")


def test_invalid_yaml_and_input_size():
    with pytest.raises(ConfigError, match="not valid YAML"):
        parse_spec("mission: [unclosed\n", "y.yaml")
    with pytest.raises(ConfigError, match="multiples of 16"):
        parse_spec(MINIMAL + "perception: {input_size: [641, 192]}\n", "y.yaml")


def test_input_size_defaults_to_each_models_card_size():
    assert load_demo_spec().perception.input_size is None  # demo.yaml leaves it to the cards
    assert parse_spec(MINIMAL).perception.input_size is None
    assert parse_spec(MINIMAL + "perception: {input_size: [320, 96]}\n").perception.input_size == (320, 96)
