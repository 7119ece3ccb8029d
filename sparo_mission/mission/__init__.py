"""Mission file -> validated configuration."""
from sparo_mission.mission.config import Mission, Obstacle, Target
from sparo_mission.mission.loader import MissionError, default_mission_path, from_dict, load

__all__ = ["Mission", "MissionError", "Obstacle", "Target", "default_mission_path", "from_dict", "load"]
