"""``python -m piezo_uio``: the same command-line tool as ``piezo-uio``."""

from piezo_uio.cli import entry

entry()
