"""The flight model and its parts: our JSBSim octocopter, rotors, drag, battery, wind, parameters, faults, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flights.common.errors import UserError
from flights.common.frames import GeoPoint
from sim import SimConfig, Simulator, parse_fault
from sim.battery import Battery
from sim.faults import Fault
from sim.params import Params
from sim.vehicle import OCTO_X, Vehicle
from sim.wind import Wind, parse_wind

HOME = GeoPoint(47.397742, 8.545594, 488.0)
G = 9.80665


def _vehicle() -> Vehicle:
    from sim.vehicle import quiet_stdout as _quiet_stdout

    with _quiet_stdout():
        return Vehicle(HOME)


def test_jsbsim_loads_our_octocopter_with_the_documented_mass_and_inertia():
    v = _vehicle()
    assert v.fdm["inertia/mass-slugs"] * 14.5939 == pytest.approx(OCTO_X.mass, rel=1e-3)
    assert v.fdm["inertia/ixx-slugs_ft2"] / 0.737562 == pytest.approx(OCTO_X.inertia[0], rel=1e-3)
    assert v.fdm["inertia/izz-slugs_ft2"] / 0.737562 == pytest.approx(OCTO_X.inertia[2], rel=1e-3)
    assert len(OCTO_X.rotor_xy) == 8 and sum(OCTO_X.rotor_dir) == 0  # flat octo, alternating directions
    arms = np.hypot(*np.array(OCTO_X.rotor_xy).T)
    assert np.allclose(arms, 0.5)  # one ring of rotors: not a coaxial X8


def test_it_rests_on_its_feet_and_the_accelerometer_feels_the_ground():
    v = _vehicle()
    for _ in range(250):
        v.step([0.0] * 8)
    assert v.position_ned()[2] == pytest.approx(-0.243, abs=0.01)
    assert np.allclose(v.specific_force(), (0, 0, -G), atol=0.01)
    assert np.allclose(v.velocity_ned(), 0, atol=1e-3)


def test_rotor_thrust_is_kt_omega_squared_with_the_motor_lag():
    v = _vehicle()
    hover = math.sqrt(OCTO_X.hover_command_thrust)
    v.step([hover * 1.2] * 8)
    steps = round(OCTO_X.motor_tau / v.dt)
    for _ in range(steps - 1):
        v.step([hover * 1.2] * 8)
    target = hover * 1.2 * OCTO_X.omega_max
    assert v.omega[0] == pytest.approx(target * (1 - math.exp(-1)), rel=0.03)  # 63 % after one time constant
    for _ in range(250):
        v.step([hover * 1.2] * 8)
    # climbing at 1.44x hover thrust: about 0.44 g of upward acceleration until drag builds up
    thrust = 8 * OCTO_X.k_thrust * v.omega[0] ** 2
    assert thrust == pytest.approx(1.44 * OCTO_X.mass * G, rel=1e-3)
    assert v.velocity_ned()[2] < -2.0


def test_counter_clockwise_rotors_yaw_the_body_clockwise():
    v = _vehicle()
    hover = math.sqrt(OCTO_X.hover_command_thrust)
    cmds = [hover * (1.1 if d > 0 else 0.9) for d in OCTO_X.rotor_dir]
    for _ in range(100):
        v.step(cmds)
    assert v.rates()[2] > 0.05 and abs(v.rates()[0]) < 0.01


def test_body_drag_pushes_it_downwind():
    v = _vehicle()
    hover = math.sqrt(OCTO_X.hover_command_thrust)
    v.set_wind_ned((0.0, 10.0, 0.0))  # 10 m/s of air moving east
    for _ in range(250):
        v.step([hover] * 8)
    # 0.5 rho CdA v^2 / m = 0.5 * 1.17 * 0.08 * 100 / 8 ~ 0.58 m/s^2 eastward at first
    assert 0.3 < v.velocity_ned()[1] < 0.8


def test_battery_drains_with_rotor_power():
    b = Battery(16000, 6)
    omega_hover = math.sqrt(OCTO_X.mass * G / 8 / OCTO_X.k_thrust)
    power = 8 * OCTO_X.k_torque * omega_hover**3
    for _ in range(600):
        b.update(power, 1.0)
    assert 40 < b.current < 65  # amps at hover for an 8 kg octo on 6S
    assert 0.5 < b.remaining < 0.6  # ten minutes of a 16 Ah pack
    assert 21.0 < b.voltage < 23.5
    b.drop_to(0.1)
    assert b.remaining == 0.1


def test_wind_option_and_the_dryden_gusts():
    assert parse_wind("4@270") == (4.0, pytest.approx(math.radians(270)))
    calm = Wind(4.0, math.radians(270), gusts=False)
    assert np.allclose(calm.update(10, 0, 0.02), (0.0, 4.0, 0.0), atol=1e-9)  # from the west, blowing east
    w1, w2 = Wind(6.0, 0.0, True, seed=3), Wind(6.0, 0.0, True, seed=3)
    samples = np.array([w1.update(30.0, 0.0, 0.02) for _ in range(20000)])
    assert np.array_equal(samples[-1], w2_last(w2))  # seeded: reproducible
    assert samples[:, 0].mean() == pytest.approx(-6.0, abs=0.6)  # from the north: air moves south
    sigma_w = 0.1 * 6.0
    assert samples[:, 2].std() == pytest.approx(sigma_w, rel=0.35)
    assert samples[:, 0].std() > samples[:, 2].std()  # low-altitude Dryden: horizontal gusts are stronger
    for bad in ("4", "x@y", "40@10"):
        with pytest.raises(UserError):
            parse_wind(bad)


def w2_last(w: Wind):
    out = None
    for _ in range(20000):
        out = w.update(30.0, 0.0, 0.02)
    return np.array(out)


def test_parameters_refuse_unknown_names_and_bad_values():
    p = Params()
    assert p.set("MIS_TAKEOFF_ALT", 10.0) and p["MIS_TAKEOFF_ALT"] == 10.0
    assert not p.set("MIS_TAKEOFF_ALT", math.nan)
    assert not p.set("MIS_TAKEOFF_ALT", 1e6)
    assert not p.set("NAV_DLL_ACT", 1.5)  # INT32
    assert not p.set("NO_SUCH_PARAM", 1)
    with pytest.raises(ValueError):
        Params({"COM_DL_LOSS_T": 1})


def test_fault_specs():
    assert parse_fault("gps-loss@40") == parse_fault("gps-loss@40.0")
    f = parse_fault("motor-failure:3@20")
    assert (f.name, f.arg, f.at_s) == ("motor-failure", 3.0, 20.0)
    assert parse_fault("motor-failure 2").arg == 2.0
    assert parse_fault("link-loss").at_s is None
    assert parse_fault("motor-failure:3@arm+20") == Fault("motor-failure", 3.0, 20.0, after_arming=True)
    for bad in ("nope@1", "gps-loss@-1", "battery-drop:2", "motor-failure:0", "gps-loss@arm+", "gps-loss@arm-3"):
        with pytest.raises(UserError):
            parse_fault(bad)


def test_a_fault_at_arm_plus_t_counts_from_arming_and_one_at_t_from_sim_start():
    sim = Simulator(SimConfig(api_port=None, gcs_port=None, faults=("gps-loss@arm+2", "battery-drop:0.5@1")))
    sim.run_for(5.0)  # on the ground, disarmed: the sim-time fault fires, the one waiting for arming does not
    assert "battery-drop" in sim.active_faults and "gps-loss" not in sim.active_faults
    assert sim.autopilot.arm()[0]
    armed_at = sim.time_s
    assert sim.run_until(lambda s: "gps-loss" in s.active_faults, 10)
    assert 2.0 <= sim.time_s - armed_at <= 2.1  # 2 s after arming, at 5 s + 2 s (not at 2 s of sim time)
    sim.inject_fault("link-loss:1@arm+0.5")  # armed already: counts from that arming, so it is due at once
    sim.run_for(0.1)
    assert "link-loss" in sim.active_faults


def test_the_same_seed_flies_the_same_flight():
    def fly(seed):
        sim = Simulator(SimConfig(api_port=None, gcs_port=None, seed=seed, wind="5@90"))
        sim.run_for(1.0)
        sim.autopilot.arm()
        sim.autopilot.takeoff()
        sim.run_for(6.0)
        return sim.truth()

    a, b, c = fly(7), fly(7), fly(8)
    assert a.t_ns == b.t_ns == 7 * 1_000_000_000
    assert np.array_equal(a.position_ned, b.position_ned) and np.array_equal(a.q_ned_body, b.q_ned_body)
    assert not np.array_equal(a.position_ned, c.position_ned)
    assert a.in_air and a.armed and a.position_ned[2] < -2.0


def test_step_listeners_run_on_sim_time():
    sim = Simulator(SimConfig(api_port=None, gcs_port=None))
    stamps = []
    sim.add_step_listener(lambda tr: stamps.append(tr.t_ns), 30.0)
    sim.run_for(1.0)
    # 30 Hz rounds to whole 4 ms ticks: every 8 ticks = 32 ms
    assert len(stamps) == 31 and np.all(np.diff(stamps) == 32_000_000)


def test_the_estimators_scalar_conversions_agree_with_frames():
    from flights.common.frames import euler_from_quat, ned_to_body, quat_from_euler
    from sim.estimator import Estimator

    est = Estimator()
    rng = np.random.default_rng(0)
    for _ in range(50):
        est.q = tuple(quat_from_euler(*rng.uniform(-1.4, 1.4, 3)))
        est.v = list(rng.normal(0, 5, 3))
        assert np.allclose(est.euler(), euler_from_quat(est.q), atol=1e-12)
        assert np.allclose(est.velocity_body(), ned_to_body(est.q, est.v), atol=1e-12)


def test_telemetry_geodetic_inverse_matches_frames():
    from flights.common.frames import ned_to_geodetic
    from sim.mavlink.telemetry import GeodeticOfNed

    inv = GeodeticOfNed(HOME)
    rng = np.random.default_rng(1)
    point = np.zeros(3)
    for _ in range(200):  # a wandering flight, with a few long jumps
        point = point + (rng.normal(0, 2, 3) if rng.random() < 0.95 else rng.normal(0, 800, 3))
        exact = ned_to_geodetic(*point, HOME)
        got = inv(*point)
        # 0.1 mm, far below the 1e-7 degree (1 cm) resolution of MAVLink positions
        assert abs(got[0] - exact[0]) < 3e-9 and abs(got[1] - exact[1]) < 3e-9 and abs(got[2] - exact[2]) < 2e-4
