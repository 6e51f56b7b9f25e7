"""The package version (one place: the face, the sweeps' stores and the wheel read it)."""

__version__ = "0.1.0"
