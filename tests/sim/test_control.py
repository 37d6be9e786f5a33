"""Flight-control figures of the simulated octocopter: hover, 10 m steps, 8 m/s cruise, the mixer's priorities.

All in-process (``Simulator.run_for`` steps the real JSBSim model unpaced,
no MAVLink).  The control figures use perfect sensors so they measure the
controller; the estimator test uses the default sensor noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flights.common.frames import euler_from_quat, ned_to_geodetic, quat_conjugate, quat_multiply
from sim import SimConfig, Simulator
from sim.mixer import Mixer
from sim.vehicle import OCTO_X


def _hovering(noise: float = 0.0, alt: float = 10.0, **cfg) -> Simulator:
    sim = Simulator(SimConfig(api_port=None, gcs_port=None, sensor_noise=noise, params={"MIS_TAKEOFF_ALT": alt}, **cfg))
    sim.run_for(1.0)
    assert sim.autopilot.arm() == (True, "")
    assert sim.autopilot.takeoff() == (True, "")
    assert sim.run_until(lambda s: s.autopilot.mode == "HOLD" and s.autopilot.in_air, 20.0)
    sim.run_for(6.0)
    return sim


def _record(sim: Simulator, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Truth position every 20 ms for ``seconds``: (t, positions)."""
    t, p = [], []
    for _ in range(int(seconds * 50)):
        sim.run_for(0.02)
        tr = sim.truth()
        t.append(tr.t_ns * 1e-9)
        p.append(tr.position_ned)
    return np.array(t) - t[0], np.array(p)


def _goto(sim: Simulator, north: float, east: float, down: float, speed: float) -> None:
    lat, lon, alt = ned_to_geodetic(north, east, down, sim.cfg.home)
    assert sim.autopilot.reposition(float(lat), float(lon), float(alt), speed, math.nan) == (True, "")


def _step_figures(t, x, target, step):
    err = np.abs(x - target)
    outside = np.nonzero(err > 0.02 * abs(step))[0]  # settled = within 2 % of the step for good
    if len(outside) and outside[-1] == len(t) - 1:
        settle = math.inf  # never settled
    else:
        settle = t[outside[-1] + 1] if len(outside) else 0.0
    overshoot = max(0.0, float(np.max((x - target) * np.sign(step)))) / abs(step)
    return settle, overshoot


@pytest.fixture(scope="module")
def calm_hover():
    return _hovering()


def test_hover_holds_within_20_cm_in_calm_air(calm_hover):
    sim = calm_hover
    sp = np.array(sim.autopilot.setpoint.position)
    _, p = _record(sim, 20.0)
    dev = np.linalg.norm(p - sp, axis=1)
    assert dev.max() < 0.2, f"hover deviation up to {dev.max():.3f} m"
    roll, pitch, _ = euler_from_quat(sim.truth().q_ned_body)
    assert abs(roll) < math.radians(1) and abs(pitch) < math.radians(1)


def test_10_m_horizontal_step_settles_in_under_6_s_with_under_10_percent_overshoot(calm_hover):
    sim = calm_hover
    start = sim.truth().position_ned
    _goto(sim, start[0] + 10.0, start[1], start[2], 8.0)
    t, p = _record(sim, 12.0)
    settle, overshoot = _step_figures(t, p[:, 0], start[0] + 10.0, 10.0)
    assert settle < 6.0, f"settled after {settle:.2f} s"
    assert overshoot < 0.10, f"overshoot {overshoot * 100:.1f} %"
    assert np.abs(p[:, 1] - start[1]).max() < 0.3  # and it went straight


def test_10_m_climb_settles_in_under_6_s_with_under_10_percent_overshoot(calm_hover):
    sim = calm_hover
    start = sim.truth().position_ned
    _goto(sim, start[0], start[1], start[2] - 10.0, 8.0)
    t, p = _record(sim, 12.0)
    settle, overshoot = _step_figures(t, p[:, 2], start[2] - 10.0, -10.0)
    assert settle < 6.0, f"settled after {settle:.2f} s"
    assert overshoot < 0.10, f"overshoot {overshoot * 100:.1f} %"


def test_cruises_at_8_m_s_between_waypoints(calm_hover):
    sim = calm_hover
    start = sim.truth().position_ned
    _goto(sim, start[0] + 120.0, start[1] + 40.0, start[2], 8.0)
    sim.run_for(4.0)  # accelerate
    speeds = []
    for _ in range(50):
        sim.run_for(0.1)
        speeds.append(np.linalg.norm(sim.truth().velocity_ned[:2]))
    assert 7.6 < np.mean(speeds) < 8.3, f"cruise {np.mean(speeds):.2f} m/s"
    assert sim.run_until(lambda s: np.linalg.norm(s.truth().position_ned[:2] - (start[:2] + [120, 40])) < 0.3, 20.0)


def test_estimate_stays_within_1_m_of_truth_p95_with_default_noise():
    sim = _hovering(noise=1.0)
    est = sim.estimator
    pos_err, att_err = [], []
    for north, east in ((40, 0), (40, 40), (0, 0)):
        _goto(sim, north, east, -10.0, 8.0)
        for _ in range(12 * 25):
            sim.run_for(0.04)
            tr = sim.truth()
            pos_err.append(np.linalg.norm(np.array(est.p) - tr.position_ned))
            dq = quat_multiply(quat_conjugate(tr.q_ned_body), est.q)
            att_err.append(2 * math.degrees(math.acos(min(1.0, abs(dq[0])))))
    assert np.percentile(pos_err, 95) < 1.0, f"p95 position error {np.percentile(pos_err, 95):.2f} m"
    assert np.percentile(att_err, 95) < 2.0, f"p95 attitude error {np.percentile(att_err, 95):.2f} deg"


def test_mixer_hover_is_even_and_keeps_roll_pitch_before_yaw():
    mixer = Mixer()
    hover = OCTO_X.mass * 9.80665
    cmds = mixer.mix(0.0, 0.0, 0.0, hover)
    assert np.allclose(cmds, math.sqrt(OCTO_X.hover_command_thrust))
    # a roll demand plus a yaw demand beyond what is left: roll is delivered in full, yaw is cut
    roll, yaw = 4.0, 3.0
    u = np.array(mixer.mix(roll, 0.0, yaw, hover)) ** 2
    achieved = mixer.B @ u
    assert achieved[0] == pytest.approx(roll, rel=1e-3)
    assert achieved[3] == pytest.approx(hover, rel=1e-3)
    assert 0.0 < achieved[2] < yaw
    assert u.max() <= 1.0 + 1e-9 and u.min() >= -1e-9


def test_mixer_reallocates_around_a_failed_motor():
    mixer = Mixer()
    mixer.set_failed({2})
    hover = OCTO_X.mass * 9.80665
    u = np.array(mixer.mix(0.3, -0.2, 0.05, hover)) ** 2
    assert u[2] == 0.0
    achieved = mixer.B @ u
    assert achieved == pytest.approx([0.3, -0.2, 0.05, hover], abs=1e-3)


def test_holds_position_in_8_m_s_wind_with_gusts_leaning_into_it():
    sim = _hovering(wind="8@270")  # from the west
    sim.run_for(10.0)
    sp = np.array(sim.autopilot.setpoint.position)
    rolls = []
    for _ in range(20 * 25):
        sim.run_for(0.04)
        tr = sim.truth()
        assert np.linalg.norm(tr.position_ned - sp) < 0.2
        rolls.append(euler_from_quat(tr.q_ned_body)[0])
    # drag 0.5 rho CdA v^2 ~ 3 N pushes east; the thrust leans west (left wing down) by ~2 deg to hold
    assert -3.5 < math.degrees(np.mean(rolls)) < -1.2
    assert np.std(rolls) > 1e-4  # the gusts move it around
