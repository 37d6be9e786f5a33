"""The companion-computer service file: its command line is one `uavdepth fly` understands, and it stops cleanly."""

from __future__ import annotations

import configparser
import shlex
from pathlib import Path

from flights.cli import build_parser

UNIT = Path(__file__).resolve().parents[2] / "docs" / "companion" / "uavdepth-fly.service"


def test_the_systemd_unit_runs_a_fly_command_our_parser_accepts_and_never_restarts_a_flight():
    unit = configparser.ConfigParser(interpolation=None, strict=False)
    unit.optionxform = str
    unit.read(UNIT)
    service = unit["Service"]
    argv = shlex.split(service["ExecStart"])
    assert argv[0].endswith("/uavdepth") and argv[1] == "fly"
    args = build_parser().parse_args(argv[1:])
    assert args.command == "fly" and args.connect.startswith("serial://") and args.force and args.live
    from mission.links import parse_url

    assert parse_url(args.connect).baud == 921600
    assert service["KillSignal"] == "SIGTERM" and "143" in service["SuccessExitStatus"].split()
    assert service["Restart"] == "no"
    assert "dialout" in service["Group"]  # the serial port's group
