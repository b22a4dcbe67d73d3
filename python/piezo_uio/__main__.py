"""``python -m piezo_uio``: the same command-line tool as ``piezo-uio``."""

from .cli import entry

entry()
