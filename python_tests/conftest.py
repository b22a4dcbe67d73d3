"""pytest options of the suite.

``pytest`` (the README's command) is the quick tier: every test, at sizes that keep the run short on a
2-core machine. ``pytest --full`` runs the sizes the issues name (reference comparisons over 1e5 samples,
more property-test examples) and the tests marked ``slow`` (the lab end-to-end on identify's full class
search, the complete C API build matrix, the benchmark tools' smoke runs); ``.ci/run`` runs both.
"""

from __future__ import annotations

import os


def pytest_addoption(parser):
    parser.addoption("--full", action="store_true", default=False,
                     help="the sizes the issues name (1e5-sample comparisons, more fuzz examples) and the slow "
                          "tests too (default: the quick tier, without the tests marked slow)")


def pytest_configure(config):
    if config.getoption("full"):
        os.environ["PIEZO_UIO_FULL_TESTS"] = "1"  # read by sizes.py when the test modules are imported
        if config.option.markexpr == "not slow":  # addopts' default: the slow tests run too
            config.option.markexpr = ""
