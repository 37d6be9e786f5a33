"""sim: the simulated vehicle — JSBSim octocopter, controller, autopilot, MAVLink endpoint, world and camera.

It knows nothing of mission, perception or flights (apart from the shared
flights.common): it is reached only over MAVLink and its camera stream.
"""
