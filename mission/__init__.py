"""mission: what to fly (routes, planners, validation, file formats) and how to make an autopilot fly it."""

from mission.spec import Home, MissionSpec

__all__ = ["Home", "MissionSpec"]
