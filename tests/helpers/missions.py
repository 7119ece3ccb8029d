"""Where the repository and its mission files are, and small mission files for the simulator tests."""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]                 # the repository
MISSIONS = ROOT / "sparo_mission" / "missions"            # the packaged missions (missions/ links here)

# The branch is out of the way of the test flights (which go up and north from the origin).
MISSION_YAML = """\
name: test-branch
vehicle:
  mass_kg: 2.3
start_m: [0.0, 0.0, 1.5]
targets:
  - name: branch-1
    anchor_m: [-3.0, -3.0, 2.5]
    diameter_m: 0.04
"""
# A branch right above the take-off point: climbing into it perches.
PERCH_MISSION_YAML = MISSION_YAML.replace("[-3.0, -3.0, 2.5]", "[0.0, 0.0, 2.5]")
