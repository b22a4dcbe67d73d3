"""piezo-uio excitation (the calibration profiles), the generalised quasi-static log check, and the
estimate warning for a log outside the calibrated voltage range."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio.cli import main
from piezo_uio.errors import LogError
from piezo_uio.identification.excitation import PROFILES, quasistatic_profile

TS = 5e-5



def _table(path):
    with open(path) as f:
        lines = [ln for ln in f.read().splitlines() if not ln.startswith("#")]
    header = lines[0].split(",")
    return header, np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])


def test_quasistatic_profile_has_rest_holds_and_nested_turning_points():
    u = quasistatic_profile(1e-3, amplitude=7.0, frequency=0.5, periods=5, hold=0.5)
    assert np.all(u[:250] == 0.0) and u[-1] == 0.0
    assert np.max(u) == 7.0 and np.min(u) == -7.0  # the held steps reach +-A
    sine = u[250 + 4 * 500:]
    k = np.flatnonzero((np.diff(np.sign(np.diff(sine))) != 0)) + 1
    ext = sine[k]
    maxima, minima = ext[ext > 0], ext[ext < 0]
    assert np.all(np.diff(maxima) < 0) and np.all(np.diff(minima) > 0)  # nested: reversal curves
    assert maxima.size >= 4


def test_excitation_cli_writes_every_profile(tmp_path, capsys):
    out = tmp_path / "profiles"
    assert main(["excitation", "-o", str(out), "--frequency", "1", "--periods", "2", "--hold", "0.1"]) == 0
    for name in PROFILES:
        header, data = _table(out / f"{name}.csv")
        assert header[:3] == ["t", "Uy", "Uz"]
        np.testing.assert_allclose(np.diff(data[:, 0]), TS, rtol=1e-6)
    h, q = _table(out / "quasistatic_z.csv")
    assert np.all(q[:, 1] == 0) and np.max(np.abs(q[:, 2])) == 7.0
    h, p = _table(out / "push_y.csv")
    assert h == ["t", "Uy", "Uz", "Fy", "Fz"] and np.all(p[:, 1:3] == 0) and p[:, 3].max() == pytest.approx(15.0)
    one = tmp_path / "s.csv"
    assert main(["excitation", "-o", str(one), "--profile", "step-z", "--step", "4", "-q"]) == 0
    h, s = _table(one)
    assert s[-1, 2] == 4.0 and s[0, 2] == 0.0 and np.all(s[:, 1] == 0)
    capsys.readouterr()


def test_excitation_cli_bad_option_writes_nothing(tmp_path, capsys):
    one = tmp_path / "x.csv"
    assert main(["excitation", "-o", str(one), "--amplitude", "-1"]) == 1
    err = capsys.readouterr().err
    assert "amplitude must be in" in err and err.count("\n") == 1
    assert not one.exists()
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["excitation", "-o", str(f)]) == 1
    err = capsys.readouterr().err
    assert "not a folder" in err and f.read_text() == "x"
    assert ".mat" in err and ".npy" in err  # (every extension -o writes, not only .csv)


def _Chunk(U, delta, Ts=TS):
    from piezo_uio.logs import LogChunk

    return LogChunk(t=np.arange(U.shape[0]) * Ts, U=U, delta=delta, F=None, first_row=0)


def test_quasistatic_check_accepts_any_slow_excitation_and_refuses_fast_ones():
    from piezo_uio.identification.checks import check_sine_log

    t = np.arange(int(2.5 / 1e-3)) * 1e-3
    for u, kind in ((5 * np.sin(2 * np.pi * 0.5 * t), "sine"),
                    (quasistatic_profile(1e-3, 6.0, 0.5, 4, 0.3), "quasi-static excitation")):
        U = np.column_stack([u, np.zeros_like(u)])
        info = check_sine_log(_Chunk(U, 5 * U, 1e-3), "y", "log.csv")
        assert info["kind"] == kind and info["reversals"] >= 2
    fast = 5 * np.sin(2 * np.pi * 5.0 * t)
    with pytest.raises(LogError, match=r"log.csv: .*dominated by 5 Hz"):
        check_sine_log(_Chunk(np.column_stack([fast, 0 * t]), np.zeros((t.size, 2)), 1e-3), "y", "log.csv")
    ramp = np.linspace(0, 5, t.size)
    with pytest.raises(LogError, match=r"0 turning point"):
        check_sine_log(_Chunk(np.column_stack([ramp, 0 * t]), np.zeros((t.size, 2)), 1e-3), "y", "log.csv")


def test_estimate_warns_once_when_a_log_leaves_the_calibrated_range(tmp_path):
    from piezo_uio.logs import write_csv_atomic
    from piezo_uio.model.model import Model
    from piezo_uio.model.paper import paper_model
    from piezo_uio.observer.design import design_observer
    from piezo_uio.pipeline.estimate import estimate_log

    base = paper_model()
    m = Model(base.sample_time, dict(base.dynamics), base.compliance, dict(base.hysteresis),
              voltage_range={"Uy": (-5.0, 5.0), "Uz": (-5.0, 5.0)})
    obs = design_observer(m)
    n = 4000
    t = np.arange(n) * TS
    U = np.column_stack([6.0 * np.sin(2 * np.pi * 20 * t), np.zeros(n)])
    log = tmp_path / "run7.csv"
    write_csv_atomic(str(log), ["t", "Uy", "Uz", "y", "z"], [np.column_stack([t, U, np.zeros((n, 2))])])
    lines = []
    res = estimate_log(obs, str(log), str(tmp_path / "out.csv"), echo=lines.append)
    warn = [ln for ln in lines if ln.startswith("warning")]
    assert len(warn) == 1 and "run7.csv" in warn[0] and "Uy spans [-6, 6] V, outside [-5, 5] V" in warn[0]
    assert len(res["warnings"]) == 1
    # inside the range: no warning
    U[:, 0] *= 0.5
    write_csv_atomic(str(log), ["t", "Uy", "Uz", "y", "z"], [np.column_stack([t, U, np.zeros((n, 2))])])
    lines = []
    estimate_log(obs, str(log), str(tmp_path / "out2.csv"), echo=lines.append)
    assert not [ln for ln in lines if ln.startswith("warning")]


def test_demagnetising_profile_decays_to_rest_and_leaves_no_remanence():
    from piezo_uio.hysteresis.front_end import build_operator
    from piezo_uio.hysteresis.initial_state import excursion
    from piezo_uio.identification.excitation import demagnetise_profile
    from piezo_uio.model.hysteresis_params import PIParams

    u = demagnetise_profile(1e-3, amplitude=7.0)
    assert u.size == int(round(20 / 2.0 / 1e-3)) + 1 + 250 and np.all(u[-250:] == 0.0)
    k = np.flatnonzero(np.diff(np.sign(np.diff(u[:-250]))) != 0) + 1
    peaks = np.abs(u[k])
    assert np.all(np.diff(peaks) < 0) and peaks.size >= 38  # 20 cycles, each turning point lower
    # a PI left at its largest remanence by an earlier excursion comes back to within 5 % of it (the
    # last turning point is 1/40 of the amplitude: what is left is that small loop's remanence)
    r = 7.0 * np.arange(15) / 15
    op = build_operator(PIParams(r, np.r_[3.0, 0.4 * np.ones(14)]))
    op.run(excursion(0.0, 7.0))
    before = float(op.run(np.zeros(1))[0])
    after = float(op.run(u)[-1])
    assert abs(before) > 1.0 and abs(after) < 0.05 * abs(before)
