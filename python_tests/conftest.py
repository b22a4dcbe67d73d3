"""pytest options of the suite.

``pytest`` (the README's command) is the quick tier: the tests not marked ``slow``, at sizes that keep the
run short on a 2-core machine. ``pytest --full`` runs the sizes the issues name (reference comparisons over 1e5 samples,
more property-test examples) and the tests marked ``slow`` (the lab end-to-end on identify's full class
search, the complete C API build matrix, the benchmark tools' smoke runs); ``.ci/run`` runs both.
"""

from __future__ import annotations

import os

import pytest


def pytest_addoption(parser):
    parser.addoption("--full", action="store_true", default=False,
                     help="the sizes the issues name (1e5-sample comparisons, more fuzz examples) and the slow "
                          "tests too (default: the quick tier, without the tests marked slow)")


def pytest_configure(config):
    if config.getoption("full"):
        os.environ["PIEZO_UIO_FULL_TESTS"] = "1"  # read by sizes.py when the test modules are imported
        if config.option.markexpr == "not slow":  # addopts' default: the slow tests run too
            config.option.markexpr = ""


#: the modules that take longest on one worker (their module-scoped identify runs and C++ builds,
#: measured with ``pytest --durations=0``), longest first. ``--dist loadscope`` hands out whole modules in
#: collection order: started first, they leave the short modules to fill in at the end, so that both
#: workers finish together instead of one running a long module alone.
LONGEST_FIRST = ("test_labsim.py", "test_design.py", "test_reference.py", "test_hostile.py",
                 "test_export_front_end.py", "test_csv_cparser.py", "test_identify_cli.py", "test_front_end_core.py",
                 "test_identify.py", "test_logio.py", "test_packaging.py", "test_front_end_vs_reference.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # (stable: the rest as collected)


@pytest.fixture(scope="module")
def lab_logs(tmp_path_factory):
    """The lab simulator's six calibration logs (seed 0; {role: path}), one set per test module, on a short
    protocol: a 2 Hz decaying sine (2 periods, 0.1 s holds) keeps the tests short: the log checks accept
    quasi-static excitations up to 2 Hz, and its 10 monotone runs still give a held-out class selection."""
    from piezo_uio.sim.labsim import write_lab_logs

    return write_lab_logs(str(tmp_path_factory.mktemp("lab")), seed=0, sine_frequency=2.0, sine_periods=2,
                          hold=0.1)
