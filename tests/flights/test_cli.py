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
