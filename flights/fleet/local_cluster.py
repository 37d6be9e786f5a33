"""A Ray cluster of several nodes on this machine, on loopback: for tests, benchmarks and trying a cluster out.

Each node is a ``ray start --block`` process of this Python environment in its
own session, on its own loopback address (``127.0.0.2``, ``127.0.0.3``, …: Ray
swaps ``127.0.0.1`` for the machine's network address, any other 127/8 address
it keeps), with the CPUs it is given.  ``stop()`` ends only this cluster's
processes — never ``ray stop``, which stops every Ray on the machine.

Ray 2.61 turned on token authentication for every cluster (``RAY_AUTH_MODE``,
docs.ray.io "Token authentication"): a ``ray start`` without a token refuses to
start.  Each cluster here makes its own random token and gives it to its nodes;
while it is entered (``with LocalCluster() as c``) this process's environment
carries it too (:attr:`env`: ``RAY_AUTH_MODE=token``, ``RAY_AUTH_TOKEN``), so a
``ray.init(address=c.address)`` here, or a ``uavdepth ... --address`` started
from here, joins it, and the user's ``~/.ray/auth_token`` is never touched.
Rays before 2.52 ignore both variables.
"""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from flights.common.net import free_port


class LocalCluster:
    def __init__(self, cpus_per_node: int = 1, log_dir: str | Path | None = None):
        self.cpus = cpus_per_node
        self.port = free_port(socket.SOCK_STREAM)
        self.address = f"127.0.0.2:{self.port}"
        self.log_dir = Path(log_dir) if log_dir else None
        self._procs: list[subprocess.Popen] = []
        # what a client of this cluster needs in its environment (see the module docstring)
        self.env = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
        self._saved_env: dict[str, str | None] = {}

    def __enter__(self) -> LocalCluster:
        self._saved_env = {k: os.environ.get(k) for k in self.env}
        os.environ.update(self.env)
        try:
            self.add_node()
        except BaseException:
            self._restore_env()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
        self._restore_env()

    def _restore_env(self) -> None:
        for k, v in self._saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        self._saved_env = {}

    def _node_env(self) -> dict[str, str]:
        return {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", **self.env}

    def add_node(self, timeout_s: float = 90.0) -> None:
        """Start the head (first call) or one more node, and wait until the cluster counts it alive."""
        n = len(self._procs)
        ray = str(Path(sys.executable).with_name("ray"))
        cmd = [ray, "start", f"--node-ip-address=127.0.0.{2 + n}", f"--num-cpus={self.cpus}", "--disable-usage-stats",
               "--block"]  # fmt: skip
        cmd += [f"--address={self.address}"] if n else ["--head", f"--port={self.port}", "--include-dashboard=false"]
        log = open(self.log_dir / f"node{n}.log", "w") if self.log_dir else subprocess.DEVNULL
        self._procs.append(
            subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self._node_env(), start_new_session=True)
        )
        deadline = time.monotonic() + timeout_s
        while self.alive_nodes() < n + 1:
            if self._procs[-1].poll() is not None or time.monotonic() > deadline:
                self.stop()
                said = ""
                if self.log_dir:  # Ray's own reason, e.g. a missing auth token
                    lines = (self.log_dir / f"node{n}.log").read_text(errors="replace").strip().splitlines()
                    said = f": {lines[-1]}" if lines else ""
                raise RuntimeError(f"ray start (node {n}) did not come up{said} ({' '.join(cmd)})")
            time.sleep(1.0)

    def alive_nodes(self) -> int:
        """Nodes the cluster's GCS counts alive (asked from a fresh process: no Ray state kept here)."""
        probe = f"import ray; ray.init(address={self.address!r}); print(sum(n['Alive'] for n in ray.nodes()))"
        try:
            r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60,
                               env=self._node_env())  # fmt: skip
        except subprocess.TimeoutExpired:
            return 0
        lines = r.stdout.strip().splitlines()
        return int(lines[-1]) if r.returncode == 0 and lines and lines[-1].isdigit() else 0

    def stop(self) -> None:
        for p in reversed(self._procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(5)  # `ray start --block` often outlives SIGTERM: its group is then killed outright
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
            except ProcessLookupError:
                pass
        self._procs.clear()
