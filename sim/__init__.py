"""sim: the simulated vehicle — JSBSim octocopter, controller, autopilot, MAVLink endpoint, world and camera.

It knows nothing of mission, perception or flights (apart from the shared
flights.common): it is reached only over MAVLink and its camera stream.

Public API (imports stay lazy so ``import sim`` is cheap)::

    from sim import Simulator, SimConfig, TruthState
    with Simulator(SimConfig(speed=10.0)) as sim:   # MAVLink udpout to 127.0.0.1:14540 / :14550
        sim.truth()                                 # TruthState on the sim clock
        sim.add_step_listener(fn, rate_hz)          # fn(TruthState) on the sim thread
        sim.inject_fault("gps-loss")

    from sim import build_city, Renderer, SimCamera, CameraStreamClient   # the world and the camera
    world = build_city(7)                                # procedural city, ENU metres around home
    cam = SimCamera(world)                               # 480x270, 90 deg, pitched down 15 deg, 10 Hz
    frame = cam.capture(t_ns, position_ned, q_ned_body)  # Frame with truth_depth and truth_pose
"""

from __future__ import annotations

from flights.common.lazy import lazy_getattr

# name -> the module that defines it
_API = {
    "Simulator": "sim.simulator",
    "SimConfig": "sim.simulator",
    "TruthState": "sim.simulator",
    "parse_fault": "sim.simulator",
    # the world and the camera
    "World": "sim.world",
    "build_city": "sim.city",
    "load_mesh_world": "sim.world",
    "WorldBuilder": "sim.world",
    "Renderer": "sim.render",
    "SimCamera": "sim.camera",
    "CameraStreamServer": "sim.camera_stream",
    "CameraStreamClient": "sim.camera_stream",
}
__all__ = list(_API)
__getattr__ = lazy_getattr(__name__, _API)
