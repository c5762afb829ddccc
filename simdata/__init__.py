"""Synthetic driving data: SUMO towns, 3D worlds, rendered episodes."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("driveguard")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0"
