"""Anchors measured on site (`sparo-mission survey`): the tip's position read from the vehicle
(reading.py, pure), written into the mission file keeping its comments and layout (mission_edit.py),
over the flight's own MAVSDK link (command.py)."""
