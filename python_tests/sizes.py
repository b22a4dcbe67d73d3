"""Sizes of the long comparisons: the issue's figure under ``pytest --full`` (conftest.py), a shorter run
in the default ``pytest``. The checks and tolerances are the same; a rounding error that grows with the
length is only smaller on the shorter run."""

from __future__ import annotations

import os

FULL = os.environ.get("PIEZO_UIO_FULL_TESTS") == "1"


def n_samples(full: int = 100_000, quick: int = 10_000) -> int:
    """``full`` under ``pytest --full``, else ``quick``."""
    return int(full if FULL else quick)


def n_examples(full: int, quick: int) -> int:
    """Examples per property test: ``LOGIO_FUZZ_EXAMPLES`` if set, else ``full`` / ``quick``."""
    env = os.environ.get("LOGIO_FUZZ_EXAMPLES")
    return int(env) if env else int(full if FULL else quick)
