"""``python -m sim_bridge``: the fake ArduPilot Copter (same options as ``linelander sim``)."""

import sys

from sim_bridge.cli import main

if __name__ == "__main__":
    sys.exit(main())
