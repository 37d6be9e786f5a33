"""This machine in words: its CPU's model name (for benchmark tables, training records and model cards)."""

from __future__ import annotations

import platform


def cpu_model() -> str:
    """This machine's CPU model name (/proc/cpuinfo's, else what ``platform`` knows)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
