"""Shared fixtures: the venv's ``uavdepth`` command, run as a subprocess like a user would."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# A shell without job control starts its background commands (`make test &`, nohup in a CI script) with SIGINT
# ignored, children inherit that, and Python then never raises KeyboardInterrupt: the tests that Ctrl-C a replay or
# a batch would see it run to the end. Give this process a handler, so the commands it starts get SIGINT's default.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def run_cli(
    *args: str, timeout: float = 120, cwd: Path | None = None, env: dict | None = None
) -> subprocess.CompletedProcess:
    """Run ``uavdepth ARGS`` in a fresh interpreter and capture its output."""
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "flights", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd or ROOT,
        env=full_env,
    )


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture
def s3_server(monkeypatch):
    """A real S3-compatible server (moto, loopback) with one bucket; see :mod:`tests.s3_server`."""
    from tests.s3_server import s3_server as start_s3_server

    with start_s3_server(monkeypatch) as server:
        yield server


def pytest_report_header(config):
    """The CPU the suite runs on: which kernels torch and oneDNN pick (and so bf16 or not) depend on it."""
    from flights.model_bench import cpu_model

    try:
        import torch

        from perception.train import cpu_has_bf16

        kernels = f"torch {torch.__version__} {torch.backends.cpu.get_cpu_capability()}, native bf16 {cpu_has_bf16()}"
    except Exception as exc:  # no torch ([train] not installed) or an older one
        kernels = f"torch: {type(exc).__name__}"
    return f"cpu: {cpu_model()} ({os.cpu_count()} cores); {kernels}"
