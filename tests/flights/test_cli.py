"""The ``uavdepth`` command line as a user runs it: help, doctor, and spec errors (exit 2, no traceback)."""

from pathlib import Path


def test_help_lists_subcommands(cli):
    out = cli("--help")
    assert out.returncode == 0
    for name in ("doctor", "spec"):
        assert name in out.stdout


def test_doctor_passes_here(cli):
    out = cli("doctor")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "MAVSDK" in out.stdout and "EGL" in out.stdout


def test_misspelt_key_exits_2_with_path_and_line(cli, tmp_path: Path):
    spec = tmp_path / "typo.yaml"
    spec.write_text(
        "mission:\n"
        "  home: {lat: 47.0, lon: 8.0}\n"
        "  route:\n"
        "    - {type: takeoff, alt: 20}\n"
        "    - {type: waypoint, north: 1, east: 2, alt: 30}\n"
        "    - {type: waypoint, north: 5, east: 2, alt: 30}\n"
        "    - {type: waypoint, north: 9, east: 2, alt: 30}\n"
        "    - {type: waypoint, north: 9, east: 9, alt: 30, speeed: 5}\n"
    )
    out = cli("spec", str(spec))
    assert out.returncode == 2
    assert f"{spec}:8: mission.route[4].speeed: unknown key (did you mean 'speed'?)" in out.stderr
    assert "Traceback" not in out.stderr


def test_missing_spec_file_is_a_clear_error(cli, tmp_path):
    out = cli("spec", str(tmp_path / "nope.yaml"))
    assert out.returncode == 2
    assert "no such file" in out.stderr and "Traceback" not in out.stderr


def test_demo_spec_validates(cli):
    out = cli("spec")
    assert out.returncode == 0, out.stderr
    assert "valid" in out.stdout and "rtsmono-xs" in out.stdout
    # without a file it is the commented demo spec, as the README says: the file's text, comments and all
    from flights.spec import demo_spec_path

    text = demo_spec_path().read_text()
    assert out.stdout.split("\n", 1)[1] == text and sum(line.lstrip().startswith("#") for line in text.splitlines()) > 5


def test_spec_with_nan_is_not_called_valid(cli, tmp_path):
    spec = tmp_path / "nan.yaml"
    spec.write_text(
        "mission:\n"
        "  home: {lat: 47.0, lon: 8.0}\n"
        "  route:\n"
        "    - {type: takeoff, alt: 20}\n"
        "    - {type: waypoint, lat: .nan, lon: 8.001, alt: 30}\n"
    )
    out = cli("spec", str(spec))
    assert out.returncode == 2
    assert "valid" not in out.stdout and "Traceback" not in out.stderr
    assert out.stderr.strip() == (
        f"uavdepth spec: error: {spec}:5: mission.route[1].lat: expected a finite number, got nan"
    )


def test_spec_alias_bomb_is_one_line_and_quick(cli, tmp_path):
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"a{k}: &a{k} [" + ",".join([f"*a{k - 1}"] * 9) + "]" for k in range(1, 9)]
    lines.append("mission: {home: {lat: 1, lon: 2}, route: *a8}")
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(lines) + "\n")
    assert bomb.stat().st_size < 1024
    out = cli("spec", str(bomb), timeout=60)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1 and "values once aliases are expanded" in out.stderr
