import sys

from sparo_mission.cli import main

sys.exit(main())
