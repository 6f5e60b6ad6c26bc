"""The ``sitl-mock`` command line (the MAVLink mock autopilot)."""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    print("sitl-mock: the MAVLink server is not built yet", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
