"""Hostile calibration logs: a displacement spike (one sample of 1e5 um in a sine or step log) or a
sample beyond the input limit (1e30) is refused by identify naming the file and the sample, before any
fit (a model fitted through it would be silently wrong: a Gamma_yy gain off by 10 % or by 1e25)."""

from __future__ import annotations

import os
import shutil

import pytest

import test_hostile as hostile
from piezo_uio.identification.checks import LOG_NAMES

refused = hostile.refused


def _spiked(src, dst, sample, column, value):
    """``src`` with the value in ``column`` (0-based) of data row ``sample`` (1-based) replaced."""
    with open(src) as f:
        lines = f.read().split("\n")
    head = next(i for i, line in enumerate(lines) if line.startswith("t,"))
    row = lines[head + sample].split(",")
    row[column] = value
    lines[head + sample] = ",".join(row)
    with open(dst, "w") as f:
        f.write("\n".join(lines))


@pytest.mark.parametrize("log,sample,column,value,says", [
    ("sine_y", 5000, 3, "1e5", "spike"),
    ("sine_y", 5000, 3, "-1e5", "spike"),
    ("sine_z", 7000, 4, "1e5", "spike"),
    ("sine_y", 5000, 3, "1e30", "invalid"),
    ("step_y", 1500, 3, "1e30", "invalid"),
    ("step_y", 2500, 3, "1e5", "spike"),
    ("push_y", 9000, 3, "1e5", "spike"),
    ("push_z", 9000, 6, "1e30", "invalid"),  # a reference force beyond the input limit
])
def test_a_spike_in_a_calibration_log_is_refused_naming_the_file_and_sample(
        tmp_path, capsys, lab_logs, log, sample, column, value, says):
    logs = {}
    for k in LOG_NAMES:
        logs[k] = str(tmp_path / f"{k}.csv")
        shutil.copy(lab_logs[k], logs[k])
    _spiked(lab_logs[log], logs[log], sample, column, value)
    args = ["identify"]
    for k in LOG_NAMES:
        args += ["--" + k.replace("_", "-"), logs[k]]
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        err = refused(tmp_path, args + ["-o", "m.json", "-q"], capsys, f"{log}.csv", f"sample {sample}", says)
    finally:
        os.chdir(cwd)
    assert not os.path.exists(tmp_path / "m.json"), err


def test_quantisation_and_steps_are_not_spikes():
    import numpy as np

    from piezo_uio.identification.checks import _spike

    d = np.zeros(5000)
    d[1234] = 0.003  # one code of a 16-bit sensor, away and back, on an axis at rest
    assert _spike(d) is None
    d = np.r_[np.zeros(100), 30.0 * np.ones(100)]  # a step response: one neighbour follows
    assert _spike(d) is None
    d[50] = 1e5
    assert _spike(d) == 50
