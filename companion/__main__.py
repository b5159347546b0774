"""``python -m companion``: run the flight-side service."""

from __future__ import annotations

import sys

from companion.app import main

if __name__ == "__main__":
    sys.exit(main())
