"""Exp. 2 of the paper: tile moving in the plane, velocity inputs (``sysid-deep reproduce tile``)."""

import sys

from _common import main

if __name__ == "__main__":
    sys.exit(main("tile"))
