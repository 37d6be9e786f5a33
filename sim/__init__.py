"""sim: the simulated vehicle — JSBSim octocopter, controller, autopilot, MAVLink endpoint, world and camera.

It knows nothing of mission, perception or flights (apart from the shared
flights.common): it is reached only over MAVLink and its camera stream.

Public API (imports stay lazy so ``import sim`` is cheap)::

    from sim import Simulator, SimConfig, TruthState
    with Simulator(SimConfig(speed=10.0)) as sim:   # MAVLink udpout to 127.0.0.1:14540 / :14550
        sim.truth()                                 # TruthState on the sim clock
        sim.add_step_listener(fn, rate_hz)          # fn(TruthState) on the sim thread
        sim.inject_fault("gps-loss")
"""

from __future__ import annotations

__all__ = ["Simulator", "SimConfig", "TruthState", "parse_fault"]


def __getattr__(name):
    if name in __all__:
        from sim import simulator

        return getattr(simulator, name)
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
