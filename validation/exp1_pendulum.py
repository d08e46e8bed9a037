"""Exp. 1 of the paper: pendulum in the plane, torque input (``sysid-deep reproduce pendulum``)."""

import sys

from _common import main

if __name__ == "__main__":
    sys.exit(main("pendulum"))
