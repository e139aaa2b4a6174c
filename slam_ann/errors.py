"""The exception tree: every error the library raises on bad input is a ``SlamAnnError``.

Messages name the file, line, topic or field, what was expected and what was found, so a CLI can
print ``str(err)`` on one line and exit non-zero (see ``slam_ann.cli.common.run_app``).
"""

from __future__ import annotations


class SlamAnnError(Exception):
    """Base of every error slam-ann raises deliberately on bad input or configuration."""


class ConfigError(SlamAnnError, ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


class ShapeError(SlamAnnError, ValueError):
    """An array or tensor has the wrong shape or dtype (the message gives both shapes)."""


class LogFormatError(SlamAnnError, ValueError):
    """A log, bag or map file is malformed, truncated or lacks a required topic or field."""


class DataError(SlamAnnError, ValueError):
    """Input data are structurally fine but unusable (NaN rows, too few readings, ...)."""


class WorldError(SlamAnnError, ValueError):
    """A simulated world or route is invalid (no walls, unreachable waypoint, ...)."""


class ModelFileError(SlamAnnError, ValueError):
    """A model file (checkpoint or ONNX) is of the wrong shape or lacks its metadata."""


class AllocationError(SlamAnnError, MemoryError):
    """Memory for a computation could not be had (the message gives the size requested)."""


class MissingDependencyError(SlamAnnError, ImportError):
    """An optional dependency is not installed; the message gives the exact pip command."""
