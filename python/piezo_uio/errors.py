"""Exceptions raised by piezo_uio's public functions.

Every error names what is wrong (file, line, column, key or parameter) in its message, so that the
command-line tool can print it as one line on stderr.
"""

from __future__ import annotations

__all__ = ["PiezoUIOError", "UsageError", "ModelError", "LogError", "DesignError", "NamingFile"]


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


class NamingFile:
    """``with NamingFile(path):`` an error while using the file ``path`` names it: a PiezoUIOError that does
    not yet name it gets it in front; a numerical failure (an overflow, a decomposition that does not
    converge on extreme coefficients) becomes one line naming the file instead of a traceback."""

    def __init__(self, path: str, numeric: bool = False):
        self.path = str(path)
        self._errstate = None
        if numeric:  # a design: an overflow is an error naming the file, not a raw RuntimeWarning
            import numpy as np

            self._errstate = np.errstate(over="raise", invalid="raise", divide="raise")

    def __enter__(self) -> "NamingFile":
        if self._errstate is not None:
            self._errstate.__enter__()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        import numpy as np

        if self._errstate is not None:
            self._errstate.__exit__(exc_type, exc, tb)
        if exc_type is None or self.path == "paper":
            return
        if isinstance(exc, PiezoUIOError):
            if self.path not in str(exc):
                raise type(exc)(f"{self.path}: {exc}") from None
            return
        if isinstance(exc, (np.linalg.LinAlgError, ArithmeticError, ValueError)):
            raise PiezoUIOError(f"{self.path}: cannot be used numerically ({type(exc).__name__}: "
                                f"{str(exc)[:100]})") from None
