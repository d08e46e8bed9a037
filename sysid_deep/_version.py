"""The package's version, in the ground floor so that every layer can read it (setup.cfg does too)."""

__version__ = "0.6.0"
