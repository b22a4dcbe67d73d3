"""``python -m piezo_uio``: the same command-line tool as ``piezo-uio``."""

import sys

from .cli import main

sys.exit(main())
