"""pymavlink's ardupilotmega dialect, MAVLink 2 (the env var must be set before pymavlink loads)."""

import os

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

__all__ = ["mavlink"]
