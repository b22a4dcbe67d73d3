"""The progress bar of the long commands (reading and estimating a log)."""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["progress"]


def progress(total: int | None, desc: str = "", quiet: bool = False, unit: str = "samples") -> Any:
    """A tqdm progress bar on stderr; disabled when ``quiet`` or when stderr is not a terminal.

    Use as a context manager and call ``.update(n)``; a disabled bar costs nothing.
    """
    from tqdm import tqdm

    disable = bool(quiet) or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty())
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True, disable=disable, file=sys.stderr,
                leave=False, dynamic_ncols=True)
