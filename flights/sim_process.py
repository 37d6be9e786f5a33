"""The simulator as a child process of a flight: ``uavdepth sim --camera`` on free loopback ports, stopped on exit."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from flights.common.errors import UserError
from flights.common.net import free_port
from flights.spec import SimOptions


def die_with_parent(sig: int = signal.SIGKILL) -> None:
    """In a child process (``preexec_fn``): get ``sig`` when the parent dies, even when it is SIGKILLed.

    The sim child of ``uavdepth fly`` takes SIGKILL: a sim whose flight is gone has nothing to save, and a
    graceful shutdown on a loaded machine can take long enough to look like a leak.  (``uavdepth batch``'s
    ``fly`` children take SIGTERM instead: they close their record.)
    """
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, sig)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: the parent's own cleanup still stops the child on every normal exit


class SimProcess:
    """``uavdepth sim --camera`` in a child process on free loopback ports; stopped on exit."""

    def __init__(self, spec, speed=None, seed=None, lockstep=False, ready_timeout_s: float = 120.0):
        self.api_port, self.gcs_port = free_port(), free_port()
        self.camera_port = free_port(socket.SOCK_STREAM)
        sim = spec.vehicle.sim or SimOptions()  # --sim with a spec for a real vehicle: the sim's defaults
        cam = spec.camera
        # what was asked, the arguments over the spec: fly's summary and its camera stream go by these
        self.speed = speed if speed is not None else sim.speed
        self.lockstep = bool(lockstep or sim.lockstep)
        args = [
            sys.executable, "-m", "flights", "sim",
            "--speed", str(self.speed),
            "--seed", str(seed if seed is not None else sim.seed),
            "--api-port", str(self.api_port), "--gcs-port", str(self.gcs_port),
            "--home", f"{spec.mission.home.lat},{spec.mission.home.lon},{spec.mission.home.alt}",
            "--camera", "--camera-port", str(self.camera_port),
            "--world", str(sim.world_seed),
            "--camera-size", f"{cam.width}x{cam.height}", "--camera-hfov", str(cam.hfov_deg),
            "--camera-rate", str(cam.rate_hz), "--camera-pitch", str(cam.mount.pitch_deg),
            "--camera-mount", f"{cam.mount.x},{cam.mount.y},{cam.mount.z},{cam.mount.yaw_deg},{cam.mount.roll_deg}",
        ]  # fmt: skip
        if self.lockstep:
            args.append("--lockstep")
        if sim.wind:
            args += ["--wind", sim.wind]
        if not sim.gusts:
            args.append("--no-gusts")
        for fault in sim.faults:
            args += ["--fault", fault]
        if sim.flavour != "px4":
            args += ["--flavour", sim.flavour]
        if sim.estimator_origin not in ("0,0", "0,0,0"):
            args += ["--estimator-origin", sim.estimator_origin]
        self.args = args
        self._stderr_path = Path(os.environ.get("TMPDIR", "/tmp")) / f"uavdepth-sim-{os.getpid()}-{self.api_port}.log"
        self._stderr = open(self._stderr_path, "w+")
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=self._stderr, text=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"}, preexec_fn=die_with_parent)  # fmt: skip
        self.ready_line = self._wait_ready(ready_timeout_s)
        self.started_epoch_ns = time.time_ns()  # wall-clock time of sim time ~0: the sim has just started

    @property
    def mavlink_url(self) -> str:
        return f"udpin://127.0.0.1:{self.api_port}"

    @property
    def camera_url(self) -> str:
        return f"tcp://127.0.0.1:{self.camera_port}"

    def _wait_ready(self, timeout_s: float) -> str:
        lines: list[str] = []
        done = threading.Event()

        def reader():
            for line in self.proc.stdout:
                lines.append(line.rstrip())
                if "ready" in line.lower():
                    done.set()
                    break
            done.set()

        threading.Thread(target=reader, daemon=True).start()
        if not done.wait(timeout_s) or self.proc.poll() is not None or not lines or "ready" not in lines[-1].lower():
            tail = self.stderr_tail()  # before stop(), which closes and removes the log
            self.stop()
            raise UserError(f"the simulator did not start ({' '.join(self.args[2:6])} …): {tail or 'no output'}")
        # Keep draining stdout so the child never blocks on a full pipe.
        threading.Thread(target=lambda: [None for _ in self.proc.stdout], daemon=True).start()
        return lines[-1]

    def stderr_tail(self, n: int = 3) -> str:
        try:
            self._stderr.flush()
            text = self._stderr_path.read_text()
        except OSError:
            return ""
        return " | ".join(text.strip().splitlines()[-n:])

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)  # in case it was stopped (a frozen sim is a lost link)
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(5)
        self._stderr.close()
        self._stderr_path.unlink(missing_ok=True)
