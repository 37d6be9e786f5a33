"""The flight clock: every sample carries a capture time in integer nanoseconds on it.

Real flights use the host's monotonic clock; simulated flights use the
simulator's clock, which the sim stamps into every camera frame and MAVLink
``time_usec``.  Keeping one integer type (ns) avoids float rounding in
interpolation and in MCAP log times.
"""

import time

NS_PER_S = 1_000_000_000


def monotonic_ns() -> int:
    """The host flight clock, in nanoseconds."""
    return time.monotonic_ns()


def s_to_ns(seconds: float) -> int:
    return int(round(seconds * NS_PER_S))


def ns_to_s(ns: int) -> float:
    return ns / NS_PER_S
