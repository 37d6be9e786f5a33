"""The flying machine: our JSBSim octocopter plus the rotor model that drives it.

:class:`Vehicle` owns one ``jsbsim.FGFDMExec`` loaded with
``sim/aircraft/octocopter/octocopter.xml`` and advances it with
:meth:`Vehicle.step` given eight normalised motor commands (0..1, what PX4
writes to its ESCs).  The rotor model lives here, not in JSBSim (see the XML
header for why): each motor's speed follows its command through a first-order
lag (time constant ``motor_tau``), thrust = kT * omega^2 along body -Z at the
rotor's arm, drag torque = kQ * omega^2 with alternating spin directions.

Truth is read straight from JSBSim (geodetic position, NED velocity, Euler
attitude, body rates, the total non-gravitational force = what an
accelerometer feels).  Reads go through cached property nodes: a string
property lookup costs ~1 us, which matters at 250 Hz x 50 real time.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import jsbsim
import numpy as np

from flights.common.frames import GeoPoint, geodetic_to_ned, quat_from_euler
from sim.control import G0

AIRCRAFT_ROOT = Path(__file__).resolve().parent / "aircraft"
FT = 0.3048
LBF = 4.4482216152605


@dataclass(frozen=True)
class Airframe:
    """The octocopter's physical constants (mirrors octocopter.xml; see its header for sources).

    Rotor ``i`` sits at ``rotor_xy[i]`` (body FRD metres) and spins ``rotor_dir[i]``:
    +1 = counter-clockwise seen from above, whose drag torque yaws the body
    clockwise (+z in FRD).  Motors are numbered 1..8 at the edges (MAVLink,
    faults); index 0..7 in code.
    """

    mass: float = 8.0  # kg
    inertia: tuple[float, float, float] = (0.35, 0.35, 0.62)  # kg m^2
    arm: float = 0.5  # m, CG to rotor axis
    omega_max: float = 1000.0  # rad/s (~9550 rpm, a 15-inch prop on a 6S 400 kV motor)
    k_thrust: float = 2.5e-5  # N/(rad/s)^2 -> 25 N per rotor at full speed, thrust/weight 2.5
    k_torque: float = 4.0e-7  # N m/(rad/s)^2 -> torque/thrust 0.016 m, typical of 15-inch props
    motor_tau: float = 0.035  # s, spin-up/down time constant of a 15-inch prop on its motor
    rotor_dir: tuple[int, ...] = (1, -1, 1, -1, 1, -1, 1, -1)
    rotor_xy: tuple[tuple[float, float], ...] = field(
        default_factory=lambda: tuple(
            (0.5 * math.cos(math.radians(22.5 + 45 * i)), 0.5 * math.sin(math.radians(22.5 + 45 * i))) for i in range(8)
        )
    )

    @property
    def thrust_max(self) -> float:
        """Thrust of one rotor at full command, N."""
        return self.k_thrust * self.omega_max**2

    @property
    def hover_command_thrust(self) -> float:
        """Normalised per-rotor thrust (0..1) that holds the airframe in hover."""
        return self.mass * G0 / (len(self.rotor_dir) * self.thrust_max)


OCTO_X = Airframe()


class Vehicle:
    """JSBSim 6-DoF octocopter on the WGS84 earth, starting on the ground at ``home`` facing ``yaw``."""

    def __init__(self, home: GeoPoint, dt: float = 1.0 / 250.0, airframe: Airframe = OCTO_X, yaw: float = 0.0):
        self.home = home
        self.dt = dt
        self.af = airframe
        fdm = jsbsim.FGFDMExec(str(Path(jsbsim.get_default_root_dir())), None)
        fdm.set_debug_level(0)
        fdm.set_aircraft_path(str(AIRCRAFT_ROOT))
        fdm.set_engine_path(str(Path(jsbsim.get_default_root_dir()) / "engine"))
        fdm.set_systems_path(str(Path(jsbsim.get_default_root_dir()) / "systems"))
        if not fdm.load_model("octocopter"):
            raise RuntimeError(f"JSBSim could not load {AIRCRAFT_ROOT / 'octocopter' / 'octocopter.xml'}")
        fdm.set_dt(dt)
        fdm["ic/lat-geod-deg"] = home.lat
        fdm["ic/long-gc-deg"] = home.lon
        fdm["ic/terrain-elevation-ft"] = home.alt / FT
        fdm["ic/h-agl-ft"] = 0.26 / FT  # feet 1 cm above the ground
        fdm["ic/psi-true-deg"] = math.degrees(yaw)
        fdm["ic/u-fps"] = fdm["ic/v-fps"] = fdm["ic/w-fps"] = 0.0
        fdm.run_ic()
        self.fdm = fdm
        pm = fdm.get_property_manager()

        def node(name):
            n = pm.get_node(name, False)
            if n is None:
                raise RuntimeError(f"JSBSim property {name} missing")
            return n

        self._rotor_nodes = [node(f"external_reactions/rotor{i + 1}/magnitude") for i in range(8)]
        self._yaw_node = node("external_reactions/yaw/magnitude-lbsft")
        self._reads = [
            node(n)
            for n in (
                "position/lat-geod-deg",
                "position/long-gc-deg",
                "position/h-sl-meters",
                "velocities/v-north-fps",
                "velocities/v-east-fps",
                "velocities/v-down-fps",
                "attitude/phi-rad",
                "attitude/theta-rad",
                "attitude/psi-rad",
                "velocities/p-rad_sec",
                "velocities/q-rad_sec",
                "velocities/r-rad_sec",
                "forces/fbx-total-lbs",
                "forces/fby-total-lbs",
                "forces/fbz-total-lbs",
            )
        ]
        self._wind_nodes = [node(f"atmosphere/wind-{c}-fps") for c in ("north", "east", "down")]
        self.omega = [0.0] * 8  # rad/s, the rotors' speeds
        self.failed: set[int] = set()  # motor indices 0..7 that produce nothing
        self.thrust_scale = 1.0  # battery sag: available speed scales with pack voltage
        self._alpha = 1.0 - math.exp(-dt / airframe.motor_tau)
        self.state: list[float] = []
        # Let the gear springs settle before the clock starts, so t = 0 is at rest on the ground.
        for _ in range(int(1.0 / dt)):
            self.step([0.0] * 8)
        self.settled_alt = self.state[2]

    def set_wind_ned(self, wind_ned) -> None:
        """Air velocity (m/s, NED: the direction the air moves) that JSBSim applies to drag."""
        for n, w in zip(self._wind_nodes, wind_ned):
            n.set_double_value(w / FT)

    def step(self, commands) -> None:
        """Advance ``dt`` with normalised motor commands (0..1; omega_cmd = command * omega_max)."""
        af = self.af
        omega = self.omega
        alpha = self._alpha
        wmax = af.omega_max * self.thrust_scale
        kt, kq = af.k_thrust, af.k_torque
        yaw_torque = 0.0
        for i in range(8):
            c = commands[i]
            c = 0.0 if c < 0.0 else (1.0 if c > 1.0 else c)
            # a failed motor (burnt ESC, lost prop) stops producing at once, it does not spin down
            w = 0.0 if i in self.failed else omega[i] + alpha * (c * wmax - omega[i])
            omega[i] = w
            w2 = w * w
            self._rotor_nodes[i].set_double_value(kt * w2 / LBF)
            yaw_torque += af.rotor_dir[i] * kq * w2
        self._yaw_node.set_double_value(yaw_torque / (LBF * FT))
        self.fdm.run()
        self.state = [n.get_double_value() for n in self._reads]

    # --- truth ---------------------------------------------------------------

    def position_ned(self) -> np.ndarray:
        lat, lon, alt = self.state[0:3]
        return geodetic_to_ned(lat, lon, alt, self.home)

    def geodetic(self) -> tuple[float, float, float]:
        return self.state[0], self.state[1], self.state[2]

    def velocity_ned(self) -> tuple[float, float, float]:
        s = self.state
        return s[3] * FT, s[4] * FT, s[5] * FT

    def euler(self) -> tuple[float, float, float]:
        return self.state[6], self.state[7], self.state[8]

    def quaternion(self) -> np.ndarray:
        return quat_from_euler(*self.state[6:9])

    def rates(self) -> tuple[float, float, float]:
        return self.state[9], self.state[10], self.state[11]

    def specific_force(self) -> tuple[float, float, float]:
        """Non-gravitational acceleration in body FRD, m/s^2 (what an ideal accelerometer reads)."""
        s = self.state
        k = LBF / self.af.mass
        return s[12] * k, s[13] * k, s[14] * k

    def height_above_ground(self) -> float:
        """Height of the CG above the settled resting height, m (0 on the ground)."""
        return self.state[2] - self.settled_alt


class quiet_stdout:
    """JSBSim's C++ side prints a banner on stdout; keep our stdout (the CLI's ready line) clean."""

    def __enter__(self):
        try:
            sys.stdout.flush()
            self._saved = os.dup(1)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.close(devnull)
        except OSError:
            self._saved = None
        return self

    def __exit__(self, *exc):
        try:  # C++ iostreams buffer: flush them into /dev/null before giving fd 1 back
            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):
            pass
        if self._saved is not None:
            os.dup2(self._saved, 1)
            os.close(self._saved)
