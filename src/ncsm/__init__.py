"""ncsm: nonholonomic camera-space manipulation."""

__version__ = "0.1.0"
