"""``uavdepth sim`` as a user runs it: the ready line, MAVLink on the given ports, faults, clean exits, clear errors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from tests.helpers import free_udp_port

ROOT = Path(__file__).resolve().parents[2]
M = mavutil.mavlink


def _start(*args: str):
    api, gcs = free_udp_port(), free_udp_port()
    cmd = [sys.executable, "-m", "flights", "sim", "--api-port", str(api), "--gcs-port", str(gcs), *args]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    line = proc.stdout.readline()
    return proc, line, api, gcs


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_runs_like_px4_sitl_and_exits_cleanly_on_a_signal(sig):
    proc, line, api, gcs = _start("--speed", "5", "--fault", "gps-loss@10")
    try:
        assert line.startswith(f"uavdepth sim: MAVLink udp 127.0.0.1:{api} (API) / :{gcs} (GCS)"), line
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=255)
        hb = conn.wait_heartbeat(timeout=15)
        assert hb is not None and hb.type == M.MAV_TYPE_OCTOROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
        fixes = []
        end = time.monotonic() + 20
        while time.monotonic() < end:  # a 3D fix, then the injected gps-loss@10 (10 s of sim time, 2 s of wall)
            fix = conn.recv_match(type="GPS_RAW_INT", blocking=True, timeout=1)
            if fix is not None:
                fixes.append(fix.fix_type)
                if M.GPS_FIX_TYPE_3D_FIX in fixes and fix.fix_type < M.GPS_FIX_TYPE_2D_FIX:
                    break
        assert M.GPS_FIX_TYPE_3D_FIX in fixes and fixes[-1] < M.GPS_FIX_TYPE_2D_FIX, fixes[-5:]
        conn.close()
    finally:
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "stopped" in out and "Traceback" not in err


@pytest.mark.parametrize(
    "args, words",
    [
        (["--wind", "fast"], "--wind"),
        (["--wind", "50@270"], "0..30"),
        (["--fault", "meteor@3"], "unknown fault"),
        (["--fault", "motor-failure:9@3"], "1..8"),
        (["--fault", "gps-loss@soon"], "seconds"),
        (["--home", "91,8"], "--home"),
        (["--speed", "0"], "--speed"),
        (["--param", "NOT_A_PARAM=1"], "--param"),
        (["--param", "MIS_TAKEOFF_ALT=9999"], "MIS_TAKEOFF_ALT"),
        (["--bind", "203.0.113.7"], "203.0.113.7"),
        (["--sensor-noise", "-1"], "--sensor-noise"),
        (["--serial", "/dev/ttyNOPE0"], "cannot open serial /dev/ttyNOPE0: No such file or directory"),
        (["--serial", "pty", "--baud", "12345"], "--baud 12345: choose one of"),
        (["--tcp-port", "70000"], "port 70000"),
    ],
)
def test_bad_options_end_in_one_clear_line_and_exit_2(cli, args, words):
    res = cli("sim", "--api-port", str(free_udp_port()), "--gcs-port", str(free_udp_port()), *args, timeout=60)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert lines[0].startswith("uavdepth sim: error:") and words in lines[0]
