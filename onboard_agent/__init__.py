"""BatMobility onboard agent: radar-only flow, altitude and obstacle perception for PX4."""

__version__ = "0.1.0"
