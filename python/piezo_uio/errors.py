"""Exceptions raised by piezo_uio's public functions.

Every error names what is wrong (file, line, column, key or parameter) in its message, so that the
command-line tool can print it as one line on stderr.
"""

from __future__ import annotations

__all__ = ["PiezoUIOError", "UsageError", "ModelError", "LogError", "DesignError"]


class PiezoUIOError(ValueError):
    """Base class of every error raised on bad input by piezo_uio."""


class UsageError(PiezoUIOError):
    """Options that exclude each other, or a missing one (the command line exits with code 2)."""


class ModelError(PiezoUIOError):
    """A model file or model parameter is invalid (the message names the file and the key)."""


class LogError(PiezoUIOError):
    """A log file cannot be used (the message names the file, and the line and column if any)."""


class DesignError(PiezoUIOError):
    """An observer cannot be designed for this model (the message says which check failed and why)."""
