"""The simulator: one vehicle, its sensors, estimator, flight controller, autopilot and MAVLink endpoint, in one loop.

:class:`Simulator` is the in-process API (``with Simulator(cfg) as sim``)
and what ``uavdepth sim`` runs.  One tick is 1/250 s of sim time:

    sensors(IMU) -> estimator predict -> [every 5th tick, 50 Hz: GPS/baro/compass fusion,
    battery, wind, faults, autopilot, position controller] -> attitude/rate controller
    -> mixer -> JSBSim step -> step listeners -> [50 Hz: MAVLink in/out]

The sim clock (``time_ns``) is ticks * 4 ms; every MAVLink timestamp and
every :class:`TruthState` carries it.  Pacing: sim time follows wall time *
``speed``.  Without ``lockstep`` a loop that falls behind (slow listener,
busy machine) catches up by running ticks back to back, for at most 0.25 s
of debt (like PX4 SITL tied to real time); with ``lockstep`` sim time is the
only clock: it never catches up, it just runs slower, so a slow camera
listener gets every frame and the flight is the same whatever the host load.
Step listeners are always called on the sim thread and the sim waits for them.

Thread safety: the sim thread owns everything; other threads only read
:meth:`truth` (built from an immutable snapshot) and queue faults.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from flights.common.errors import UserError
from flights.common.frames import DEFAULT_HOME, GeoPoint, geodetic_to_ned, quat_from_euler
from sim.autopilot import Autopilot, Motors
from sim.battery import Battery
from sim.control import G0, FlightController
from sim.estimator import Estimator
from sim.faults import FAULTS, Fault, parse_fault  # noqa: F401 (FAULTS, Fault: re-exported)
from sim.params import Params
from sim.sensors import SensorNoise, Sensors
from sim.vehicle import FT, OCTO_X, Vehicle, quiet_stdout
from sim.wind import Wind, parse_wind

TICK_HZ = 250
DIVIDER = 5  # the 50 Hz loops run every 5th tick
TICK_NS = 1_000_000_000 // TICK_HZ
ESC_DETECT_S = 0.1  # how long until a stopped motor is reported by its ESC
_FLY, _IDLE = Motors.FLY, Motors.IDLE  # module-level: an enum member read through its class costs ~0.1 us a tick


def _fault_order(f: Fault) -> tuple[bool, float]:
    """Due faults first; those still waiting for the first arming last."""
    return (f.after_arming, f.at_s or 0.0)


@dataclass(frozen=True)
class TruthState:
    """The vehicle as it really is (not the estimate) at sim time ``t_ns``."""

    t_ns: int
    position_ned: np.ndarray  # m, local NED at the sim's home (origin)
    velocity_ned: np.ndarray  # m/s
    q_ned_body: np.ndarray  # (w, x, y, z)
    angular_velocity_body: np.ndarray  # rad/s, FRD
    armed: bool
    in_air: bool
    mode: str
    geodetic: tuple[float, float, float] = (0.0, 0.0, 0.0)  # lat deg, lon deg, alt m


@dataclass(frozen=True)
class SimConfig:
    home: GeoPoint = DEFAULT_HOME
    speed: float = 1.0
    lockstep: bool = False
    wind: str | None = None  # "SPEED@DIR", m/s @ degrees the wind comes from
    gusts: bool = True
    seed: int = 0
    faults: tuple[str, ...] = ()
    bind: str = "127.0.0.1"
    api_port: int | None = 14540  # None: no API link
    gcs_port: int | None = 14550  # None: no GCS link
    serial: str | None = None  # a serial MAVLink link: "pty" (a new pseudo-terminal) or a tty device path
    baud: int = 921600  # the serial link's rate
    tcp_port: int | None = None  # a TCP server link on bind:port (0: any free port)
    flavour: str = (
        "px4"  # how the vehicle shows on the wire: "px4" or "ardupilot" (ArduCopter), see sim.mavlink.flavours
    )
    signing_key: bytes | None = None  # MAVLink 2 signing: 32 bytes (sim.mavlink.signing_key_from_passphrase)
    estimator_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the local frame's origin, NED m from home
    sensor_noise: float = 1.0  # multiplies every sensor noise (0 = perfect sensors)
    params: dict = field(default_factory=dict)  # initial parameter values, PX4 names
    yaw_deg: float = 0.0  # initial heading

    def validate(self) -> None:
        if not (self.speed > 0 and math.isfinite(self.speed)):
            raise UserError(f"--speed {self.speed}: must be a positive number (1 = real time)")
        if not (0.0 <= self.sensor_noise <= 100.0):
            raise UserError(f"--sensor-noise {self.sensor_noise}: must be 0 (perfect sensors) .. 100")
        if self.wind:
            parse_wind(self.wind)
        for f in self.faults:
            parse_fault(f)
        for p in (self.api_port, self.gcs_port, self.tcp_port):
            if p is not None and not 0 <= p <= 65535:
                raise UserError(f"port {p}: must be 0..65535")
        from sim.mavlink import FLAVOURS

        if self.flavour not in FLAVOURS:
            raise UserError(f"--flavour {self.flavour!r}: choose {' or '.join(FLAVOURS)}")
        if self.serial is not None:
            from sim.mavlink import BAUD_RATES

            if self.baud not in BAUD_RATES:
                raise UserError(f"--baud {self.baud}: choose one of {', '.join(map(str, BAUD_RATES))}")


class Simulator:
    def __init__(self, config: SimConfig = SimConfig()):
        config.validate()
        self.cfg = config
        self.dt = 1.0 / TICK_HZ
        try:
            params = Params(config.params)
        except ValueError as e:
            raise UserError(str(e)) from None
        self.params = params
        with quiet_stdout():
            self.vehicle = Vehicle(config.home, self.dt, OCTO_X, yaw=math.radians(config.yaw_deg))
        self.sensors = Sensors(SensorNoise(scale=config.sensor_noise), seed=config.seed)
        self.estimator = Estimator()
        self.battery = Battery(params["BAT1_CAPACITY"], int(params["BAT1_N_CELLS"]))
        w = parse_wind(config.wind) if config.wind else (0.0, 0.0)
        self.wind = Wind(w[0], w[1], config.gusts, config.seed)
        self.controller = FlightController(OCTO_X)
        self.autopilot = Autopilot(params, config.home, self.estimator, self.battery)
        self.vehicle_status = self.autopilot.status  # what the loop reads every tick
        self._ticks = 0
        self._faults = sorted((parse_fault(f) for f in config.faults), key=_fault_order)
        self._armed_at: float | None = None  # sim time of the first arming ('@arm+T' faults count from it)
        self._fault_queue: queue.Queue = queue.Queue()
        self.active_faults: dict[str, float | None] = {}
        self._link_loss_until = math.inf
        self._listeners: list[list] = []  # [fn, period_ticks, next_tick]
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._wall0 = time.monotonic()
        self._gps_dt = 0.0
        self._failed_since: float | None = None
        self.last_gps = None
        self.endpoint = None
        if any(v is not None for v in (config.api_port, config.gcs_port, config.serial, config.tcp_port)):
            from sim.mavlink import MavlinkEndpoint

            try:
                self.endpoint = MavlinkEndpoint(
                    self.autopilot, self, config.bind, config.api_port, config.gcs_port, config.serial, config.baud, config.tcp_port,
                    config.flavour, config.signing_key, config.estimator_origin,
                )  # fmt: skip
            except OSError as e:  # a serial device that is not there, a TCP port in use
                what = (
                    f"serial {config.serial}" if config.serial and e.filename else f"MAVLink sockets on {config.bind}"
                )
                raise UserError(f"cannot open {what}: {e.strerror or e}") from None
        self._raw = self._raw_state()

    # --- public API ----------------------------------------------------------------

    @property
    def time_ns(self) -> int:
        return self._ticks * TICK_NS

    @property
    def time_s(self) -> float:
        return self._ticks / TICK_HZ

    def wall_s(self) -> float:
        return time.monotonic() - self._wall0

    @property
    def running(self) -> bool:
        """True while the background sim thread is alive (False before start(), after stop() or a crash)."""
        return self._thread is not None and self._thread.is_alive()

    def truth(self) -> TruthState:
        """Truth at the end of the latest 4 ms tick."""
        return _truth_from(self._raw, self.cfg.home)

    def telemetry_snapshot(self):
        """What the MAVLink endpoint reports besides the autopilot's status, as of now (sim.mavlink.Snapshot)."""
        from sim.mavlink import BatterySnapshot, EstimateSnapshot, Snapshot, TruthSnapshot

        v, b = self.vehicle, self.battery
        truth = lambda: TruthSnapshot(v.geodetic(), v.velocity_ned(), tuple(float(c) for c in v.quaternion()),  # noqa: E731
                                      v.rates(), v.specific_force())  # fmt: skip
        battery = lambda: BatterySnapshot(b.voltage, b.current, b.remaining, b.cells, b.capacity_as, b.consumed_mah)  # noqa: E731
        gps = self.last_gps if self.sensors.gps_ok else None
        throttle = self.controller.thrust / (8 * v.af.thrust_max)
        return Snapshot(self.time_ns, lambda: EstimateSnapshot.of(self.estimator), truth, battery, gps, throttle)

    def add_step_listener(self, fn, rate_hz: float) -> None:
        """Call ``fn(TruthState)`` on the sim thread every 1/rate_hz of sim time (rounded to whole 4 ms ticks)."""
        if not rate_hz > 0:
            raise ValueError("rate_hz must be positive")
        period = max(1, round(TICK_HZ / rate_hz))
        self._listeners.append([fn, period, self._ticks + period])

    def remove_step_listener(self, fn) -> None:
        self._listeners = [entry for entry in self._listeners if entry[0] is not fn]

    def inject_fault(self, spec: str) -> None:
        """Apply a fault now (or at its '@T'), same names as ``--fault``; safe from any thread."""
        self._fault_queue.put(parse_fault(spec))

    def start(self) -> Simulator:
        if self._thread is None:
            self._stop.clear()
            self._wall0 = time.monotonic()
            self._thread = threading.Thread(target=self._run, name="uavdepth-sim", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        if self.endpoint is not None:
            self.endpoint.close()
            self.endpoint = None
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    close = stop

    def __enter__(self) -> Simulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def run_for(self, seconds: float) -> None:
        """Step ``seconds`` of sim time right here, unpaced (tests, benchmarks; not while started)."""
        if self._thread is not None:
            raise RuntimeError("run_for() is for a simulator that is not started")
        for _ in range(int(round(seconds * TICK_HZ))):
            self.tick()

    def run_until(self, predicate, timeout_s: float) -> bool:
        """Step unpaced until ``predicate(sim)`` is true (checked at 50 Hz) or ``timeout_s`` sim seconds pass."""
        end = self._ticks + int(timeout_s * TICK_HZ)
        while self._ticks < end:
            self.tick()
            if self._ticks % DIVIDER == 0 and predicate(self):
                return True
        return False

    # --- the loop --------------------------------------------------------------------

    def _run(self) -> None:
        try:
            speed = self.cfg.speed
            base_wall = time.monotonic()
            base_tick = self._ticks
            ep = self.endpoint
            while not self._stop.is_set():
                now = time.monotonic()
                due = base_tick + int((now - base_wall) * speed * TICK_HZ)
                behind = due - self._ticks
                if behind > 0:
                    limit = 1 if self.cfg.lockstep else int(0.25 * speed * TICK_HZ) + DIVIDER
                    if behind > limit:  # give up the debt: re-base the schedule on now
                        base_wall, base_tick = now, self._ticks
                    for _ in range(min(behind, DIVIDER)):
                        self.tick()
                    if ep is not None:
                        ep.service_wall()
                else:
                    wait = (self._ticks + 1 - base_tick) / (speed * TICK_HZ) - (now - base_wall)
                    if ep is not None:
                        ep.wait(min(max(wait, 0.0), 0.02))
                        ep.service_wall()
                    else:
                        time.sleep(min(max(wait, 0.0), 0.02))
        except BaseException as e:  # surface crashes in stop() instead of a silent dead thread
            self._error = e

    def tick(self) -> None:
        """One 4 ms step of everything."""
        k = self._ticks
        v = self.vehicle
        est = self.estimator
        st = self.vehicle_status
        dt = self.dt
        gyro, acc = self.sensors.imu(v.rates(), v.specific_force())
        if est.initialised:
            est.predict_imu(gyro, acc, dt)
        slow = k % DIVIDER == 0
        if slow:
            self._slow_tick(gyro, acc)
        if st.motors is _FLY:
            cmds = self.controller.update_rates(est, dt, integrate=st.in_air)
        elif st.motors is _IDLE:
            cmds = [0.15] * 8
        else:
            cmds = [0.0] * 8
        v.step(cmds)
        self._ticks = k + 1
        self._raw = self._raw_state()
        truth = None  # built once per tick, and only when a listener is due
        for entry in self._listeners:
            if self._ticks >= entry[2]:
                entry[2] += entry[1]
                if truth is None:
                    truth = _truth_from(self._raw, self.cfg.home)
                entry[0](truth)
        if slow:
            if self.endpoint is not None:
                self.endpoint.service_sim()

    def _slow_tick(self, gyro, acc) -> None:
        v = self.vehicle
        est = self.estimator
        ap = self.autopilot
        sdt = self.dt * DIVIDER
        t = self._ticks * self.dt
        self._apply_faults(t)
        # sensors + fusion at 50 Hz (GPS at 10 Hz)
        baro = self.sensors.baro(v.state[2] - self.cfg.home.alt, sdt)  # height above the home altitude
        heading = self.sensors.heading(v.euler()[2])
        self._gps_dt += sdt
        gps = None
        gps_tick = self._ticks % (DIVIDER * 5) == 0  # 10 Hz
        if gps_tick:
            gps = self.sensors.gps(v.position_ned(), v.velocity_ned(), self._gps_dt)
            self._gps_dt = 0.0
            if gps is not None:
                self.last_gps = gps  # what GPS_RAW_INT reports: the receiver's fix, errors and all
        if not est.initialised:
            if gps is not None and t >= 0.2:
                est.initialise(acc, heading, gps[0], gps[1])
        else:
            est.propagate_covariance()
            if gps is not None:
                est.fuse_gps(*gps)
            est.fuse_baro(baro)
            if gps_tick:
                est.fuse_heading(heading)  # the compass at 10 Hz is plenty for a slowly drifting yaw
        # battery, wind
        af = v.af
        power = sum(af.k_torque * w * w * w for w in v.omega)
        self.battery.update(power, sdt)
        v.thrust_scale = min(1.0, self.battery.voltage / self.battery.nominal_voltage + 0.1)
        vel = v.velocity_ned()
        wind = self.wind.update(max(v.height_above_ground(), 0.0), math.sqrt(sum(c * c for c in vel)), sdt)
        v.set_wind_ned(wind)
        # motor failures become known to the autopilot (ESC telemetry) and the mixer
        # ... after ESC_DETECT_S: ESC telemetry (PX4's failure detector) needs a few samples to call it
        if v.failed != self.controller.mixer.failed:
            if self._failed_since is None:
                self._failed_since = t
            elif t - self._failed_since >= ESC_DETECT_S:
                self._failed_since = None
                self.controller.mixer.set_failed(v.failed)
                for i in v.failed:
                    ap.motor_failed(i)
        # link loss (the fault) is handled by the endpoint dropping traffic; the autopilot sees its verdict
        st = self.vehicle_status
        if self.endpoint is not None:
            st.gcs_lost = self.endpoint.gcs_link_lost()
        else:  # nobody drains the outgoing queues: keep only the latest (tests read them in-process)
            del st.statustext[:-200], st.reached[:-200]
        hover = af.mass * G0
        ap.thrust_ratio = self.controller.thrust / hover if st.motors is _FLY else 0.0
        was_flying = st.motors is _FLY
        ap.update(t, self.wall_s(), sdt)
        if st.motors is _FLY:
            if not was_flying:
                self.controller.reset()
            self.controller.update_position(st.setpoint, est, sdt)
        else:
            self.controller.reset()

    def _apply_faults(self, t: float) -> None:
        if self._armed_at is None and self.autopilot.status.armed:
            self._armed_at = t  # faults timed from arming ('@arm+T') get their sim time now
            self._faults = sorted(map(self._timed, self._faults), key=_fault_order)
        while True:
            try:
                self._faults.append(self._timed(self._fault_queue.get_nowait()))
                self._faults.sort(key=_fault_order)
            except queue.Empty:
                break
        while self._faults and not self._faults[0].after_arming and (self._faults[0].at_s or 0.0) <= t:
            self._fire(self._faults.pop(0))
        if self.active_faults.get("link-loss") and self.wall_s() > self._link_loss_until:
            self.active_faults.pop("link-loss", None)
            if self.endpoint is not None:
                self.endpoint.drop_incoming = False

    def _timed(self, f: Fault) -> Fault:
        """``f`` with its time in sim time, once the arming it counts from has happened."""
        if not f.after_arming or self._armed_at is None:
            return f
        return dataclasses.replace(f, at_s=self._armed_at + (f.at_s or 0.0), after_arming=False)

    def _fire(self, f: Fault) -> None:
        self.active_faults[f.name] = f.arg
        if f.name == "gps-loss":
            self.sensors.gps_ok = False
        elif f.name == "motor-failure":
            self.vehicle.failed = set(self.vehicle.failed) | {int(f.arg or 1) - 1}
        elif f.name == "battery-drop":
            p = self.params
            target = f.arg if f.arg is not None else (p["BAT_LOW_THR"] + p["BAT_CRIT_THR"]) / 2
            self.battery.drop_to(target)
        elif f.name == "link-loss":
            if self.endpoint is not None:
                self.endpoint.drop_incoming = True
            self._link_loss_until = self.wall_s() + f.arg if f.arg else math.inf

    # --- truth -----------------------------------------------------------------------

    def _raw_state(self) -> tuple:
        """An immutable snapshot, cheap to take; :func:`_truth_from` turns it into a TruthState when asked."""
        st = self.vehicle_status
        return (self.time_ns, tuple(self.vehicle.state), st.armed, st.in_air, st.mode)


def _truth_from(raw: tuple, home: GeoPoint) -> TruthState:
    t_ns, s, armed, in_air, mode = raw
    return TruthState(
        t_ns=t_ns,
        position_ned=geodetic_to_ned(s[0], s[1], s[2], home),
        velocity_ned=np.array(s[3:6]) * FT,
        q_ned_body=quat_from_euler(s[6], s[7], s[8]),
        angular_velocity_body=np.array(s[9:12]),
        armed=armed,
        in_air=in_air,
        mode=mode,
        geodetic=(s[0], s[1], s[2]),
    )
