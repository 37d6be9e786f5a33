"""The distributed engine of fleets: Ray, embedded on this machine or joined as a cluster, and its progress board.

``connect(address)`` starts Ray on this machine when ``address`` is None (all
its CPUs, the dashboard off unless asked for, on 127.0.0.1 when on), or joins
a running cluster (``auto``, ``HOST:PORT``, ``ray://HOST:PORT``).  Every node
of a cluster needs uavdepth installed in the same Python environment (its
workers import ``flights``): start them with this venv's ``ray start``.

:class:`Board` is a tiny Ray actor the tasks report their phase to ("flying:
mission item 3/7"), so the driver can draw one view of the whole batch while
the work runs anywhere.
"""

from __future__ import annotations

import os
import sys
import time

from flights.common.errors import UserError

DASHBOARD_PORT = 8265
LOOPBACK_NODE_IP = "127.0.0.2"


def connect(address: str | None = None, dashboard: bool = False, dashboard_host: str = "127.0.0.1",
            num_cpus: int | None = None):  # fmt: skip
    """Start or join Ray; returns a short description of where the work runs."""
    try:
        import ray
    except ImportError:
        raise UserError("fleets need Ray: pip install -e '.[fleet]' (make test installs it)") from None
    if ray.is_initialized():
        return _describe(ray)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports sent from a toolkit run
    kw = {"log_to_driver": False, "configure_logging": False}
    if address is None:
        kw |= {"num_cpus": num_cpus or os.cpu_count(), "include_dashboard": dashboard}
        if sys.platform.startswith("linux"):
            # The node on loopback, so its workers and the driver talk over it.  Ray swaps 127.0.0.1 for the
            # machine's network address; 127.0.0.2 is loopback too (Linux routes all of 127/8) and Ray keeps it.
            # (Ray's servers still listen on every interface: docs/fleet.md says so, and what to do about it.)
            kw["_node_ip_address"] = LOOPBACK_NODE_IP
        if dashboard:
            kw |= {"dashboard_host": dashboard_host, "dashboard_port": DASHBOARD_PORT}
    try:
        # "local": a new instance of our own, never one a `ray start` left on this machine (ray.init()'s default)
        ray.init(address=address or "local", **kw)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise UserError(f"--address {address}: cannot join a Ray cluster there ({exc})") from None
    return _describe(ray)


def _describe(ray) -> str:
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    cpus = sum(n.get("Resources", {}).get("CPU", 0) for n in nodes)
    return f"Ray {ray.__version__}: {len(nodes)} node(s), {cpus:g} CPUs"


def largest_node_cpus() -> float:
    """The most CPUs any one live node has: a task asking for more would wait forever."""
    import ray

    return max((n.get("Resources", {}).get("CPU", 0.0) for n in ray.nodes() if n.get("Alive")), default=0.0)


def node_info() -> dict:
    """Where this task runs: Ray's node ID and IP, the host and the process."""
    import socket

    import ray

    node_id = ray.get_runtime_context().get_node_id()
    # the address the node is known by in the cluster (ray.util.get_node_ip_address() guesses from the routes)
    ip = next((n["NodeManagerAddress"] for n in ray.nodes() if n["NodeID"] == node_id), None)
    return {"node_id": node_id, "node_ip": ip, "host": socket.gethostname(), "pid": os.getpid()}


def board():
    """A new progress board (a Ray actor); tasks call ``board.report.remote(key, phase)``."""
    import ray

    return ray.remote(num_cpus=0)(Board).remote()


class Board:
    """key -> (phase, node, since): what every task last said it was doing."""

    def __init__(self):
        self._phases: dict[str, tuple[str, str, float]] = {}

    def report(self, key: str, phase: str, node: str = "") -> None:
        old = self._phases.get(key)
        since = old[2] if old else time.time()
        self._phases[key] = (phase, node or (old[1] if old else ""), since)

    def snapshot(self) -> dict:
        return dict(self._phases)
