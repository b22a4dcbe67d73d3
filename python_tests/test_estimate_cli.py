"""`piezo-uio design` and `piezo-uio estimate` end to end: outputs, summaries, many logs, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from piezo_uio.cli import main
from piezo_uio.logs import LogChunk, write_log_csv, write_npy
from piezo_uio.model.loader import load_model
from piezo_uio.sim import scenarios


@pytest.fixture(scope="module")
def lab_log(tmp_path_factory):
    """Pushes at zero voltage on the paper plant with 5 nm noise, as a CSV log with Fy, Fz."""
    d = tmp_path_factory.mktemp("logs")
    model = load_model("paper")
    exp = scenarios.fig6_pushes(model.sample_time, duration=1.2, starts=(0.1, 0.5))
    lab = scenarios.simulate_lab(model, exp, noise_rms=0.005, seed=1)
    chunk = LogChunk(t=exp["t"], U=exp["U"], delta=lab["delta"], F=exp["F"], first_row=0)
    path = d / "push.csv"
    write_log_csv(path, chunk)
    write_npy(d / "push.npy", chunk)
    return d, path, chunk


def test_design_then_estimate_with_summary_and_plot(tmp_path, lab_log, capsys):
    _, log, chunk = lab_log
    obs = tmp_path / "obs.json"
    assert main(["design", "paper", "-o", str(obs)]) == 0
    out = capsys.readouterr().out
    assert "invariant zeros" in out.lower() and "bandwidth" in out.lower()
    saved = json.loads(obs.read_text())
    assert saved["format"] == "piezo_uio.observer" and saved["method"] == "uio"
    rc = main(["estimate", str(obs), str(log), "-o", str(tmp_path / "est.csv"), "--summary", str(tmp_path / "s.json"),
               "--plot", str(tmp_path / "p.png"), "-q"])
    assert rc == 0
    est = np.genfromtxt(tmp_path / "est.csv", delimiter=",", names=True, comments="#")
    assert list(est.dtype.names[:5]) == ["t", "Fy_hat", "Fz_hat", "y_hat", "z_hat"]
    assert est.dtype.names[5] == "x1" and est.dtype.names[-1] == "valid" and len(est.dtype.names) == 5 + 12 + 1
    assert len(est) == len(chunk.t) and np.all(est["valid"] == 1)
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["samples"] == len(chunk.t) and s["invalid_samples"] == 0
    # Tracking on the exact plant: issue 3's target is RMS <= 0.15 mN per axis.
    for ax in ("Fy", "Fz"):
        assert s["errors"][ax]["rms_error_mN"] <= 0.15
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_estimate_designs_on_the_fly_from_a_model(tmp_path, lab_log):
    _, log, _ = lab_log
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.csv"), "--method", "kalman", "-q"]) == 0
    assert (tmp_path / "e.csv").exists()


def test_many_logs_in_parallel_give_the_same_numbers_from_csv_and_npy(tmp_path, lab_log):
    d, log, _ = lab_log
    out = tmp_path / "out"
    # Same base name "push" for both: the outputs would collide, so it is refused before anything runs.
    assert main(["estimate", "paper", str(log), str(d / "push.npy"), "--out-dir", str(out), "-q"]) == 1
    assert not out.exists() or not any(out.iterdir())
    (d / "copy").mkdir(exist_ok=True)
    npy2 = d / "copy" / "push_bin.npy"
    npy2.write_bytes((d / "push.npy").read_bytes())
    assert main(["estimate", "paper", str(log), str(npy2), "--out-dir", str(out), "--jobs", "2", "-q"]) == 0
    a = np.genfromtxt(out / "push.estimate.csv", delimiter=",", names=True, comments="#")
    b = np.genfromtxt(out / "push_bin.estimate.csv", delimiter=",", names=True, comments="#")
    np.testing.assert_array_equal(a["Fy_hat"], b["Fy_hat"])  # same float64 input, same operations


def _write(path, text):
    path.write_text(text)
    return path


HEADER = "t,Uy,Uz,y,z\n"


def _rows(n, start=0.0):
    return "".join(f"{start + k * 5e-5!r},0,0,0,0\n" for k in range(n))


@pytest.mark.parametrize(
    "name, text, needle",
    [
        ("missing_col.csv", "t,Uy,Uz,y\n" + "".join(f"{k * 5e-5!r},0,0,0\n" for k in range(10)), "missing column"),
        ("non_numeric.csv", HEADER + _rows(5) + "0.00025,0,zero,0,0\n", "line 7, column Uz"),
        ("short_row.csv", HEADER + _rows(5) + "0.00025,0,0\n", "line 7"),
        ("empty.csv", "", "empty"),
        ("backwards.csv", HEADER + _rows(5) + "0.0001,0,0,0,0\n", "line 7"),
        ("wrong_ts.csv", HEADER + "".join(f"{k * 1e-4!r},0,0,0,0\n" for k in range(20)), "0.0001"),
    ],
)
def test_bad_logs_one_line_error_no_output(tmp_path, capsys, name, text, needle):
    log = _write(tmp_path / name, text)
    out = tmp_path / "o.csv"
    rc = main(["estimate", "paper", str(log), "-o", str(out), "--summary", str(tmp_path / "s.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 1, err
    assert len(err.splitlines()) == 1 and name in err and needle in err, err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no output, no temporary file


def test_nan_samples_flagged_and_survived(tmp_path, lab_log):
    _, _, chunk = lab_log
    delta = chunk.delta.copy()
    delta[5000:5200, 0] = np.nan
    log = tmp_path / "gap.csv"
    write_log_csv(log, LogChunk(t=chunk.t, U=chunk.U, delta=delta, F=chunk.F, first_row=0))
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.csv"), "--summary", str(tmp_path / "s.json"),
                 "-q"]) == 0
    est = np.genfromtxt(tmp_path / "e.csv", delimiter=",", names=True, comments="#")
    assert np.all(est["valid"][5000:5200] == 0) and est["valid"].sum() == len(est) - 200
    assert np.all(np.isfinite(est["Fy_hat"]))
    assert json.loads((tmp_path / "s.json").read_text())["invalid_samples"] == 200


def test_over_voltage_is_a_warning_not_an_error(tmp_path, capsys):
    log = _write(tmp_path / "hv.csv", HEADER + "".join(f"{k * 5e-5!r},12.5,0,0,0\n" for k in range(200)))
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.csv")]) == 0
    captured = capsys.readouterr()
    assert "warning" in (captured.out + captured.err).lower() and "10" in (captured.out + captured.err)


@pytest.mark.parametrize("args,words", [
    (["-o", "e.csv", "--out-dir", "d"], "not both"),
    ([], "give -o OUT"),
    (["--out-dir", "d", "--jobs", "0"], "--jobs"),
    (["-o", "e.csv", "--smooth", "--jobs", "2"], "--smooth"),
])
def test_estimate_option_errors_are_usage_errors(tmp_path, lab_log, capsys, args, words):
    """The option rules are checked once (pipeline.outputs.check_options): bad usage, exit code 2, one
    line naming the options, nothing written."""
    _, log, _ = lab_log
    args = [str(tmp_path / a) if a in ("e.csv", "d") else a for a in args]
    assert main(["estimate", "paper", str(log), *args, "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0]
    assert list(tmp_path.iterdir()) == []
