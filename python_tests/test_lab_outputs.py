"""Outputs by extension: every command that writes a log writes .csv, .npy, .mat (v5, v7.3 beyond the v5
variable limit) and .parquet, each read back here by its own library (scipy.io.loadmat, h5py, pyarrow)
to the numbers of the .npy output; unknown extensions refused, no staging file left behind."""

from __future__ import annotations

import os

import numpy as np
import pytest

from piezo_uio import logs
from piezo_uio.cli import main
from piezo_uio.errors import UsageError
from piezo_uio.logs import LogChunk, write_log_csv
from piezo_uio.model.loader import load_model
from piezo_uio.runtime.plant import Plant


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    d = tmp_path_factory.mktemp("out")
    model = load_model("paper")
    n = 3000
    t = np.arange(n) * model.sample_time
    U = np.c_[4 * np.sin(2 * np.pi * 20 * t), 2 * np.cos(2 * np.pi * 13 * t)]
    delta = Plant(model).simulate(U, np.zeros_like(U))
    path = d / "run.csv"
    write_log_csv(path, LogChunk(t, U, delta, None, 0))
    return path


def test_estimate_outputs_by_extension(tmp_path, log):
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.npy"), "-q"]) == 0
    ref = np.load(tmp_path / "e.npy")
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.csv"), "-q"]) == 0
    with open(tmp_path / "e.csv") as f:
        header = f.readline().strip().split(",")
    assert len(header) == ref.shape[1]
    import scipy.io

    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.mat"), "-q"]) == 0
    m = scipy.io.loadmat(tmp_path / "e.mat")
    for j, name in enumerate(header):
        assert m[name].shape == (ref.shape[0], 1)  # a column vector, as MATLAB's load gives it
        assert m[name][:, 0].tobytes() == ref[:, j].tobytes()  # bit for bit
    import pyarrow.parquet as pq

    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.parquet"), "-q"]) == 0
    table = pq.read_table(tmp_path / "e.parquet")
    assert table.column_names == header
    for j, name in enumerate(header):
        assert table.column(name).to_numpy().tobytes() == ref[:, j].tobytes()
    assert sorted(os.listdir(tmp_path)) == ["e.csv", "e.mat", "e.npy", "e.parquet"]  # no staging file left


def test_mat_beyond_the_v5_limit_is_v73(tmp_path, log, monkeypatch):
    import h5py

    from piezo_uio.logs import table_writer

    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.npy"), "-q"]) == 0
    ref = np.load(tmp_path / "e.npy")
    monkeypatch.setattr(table_writer, "MAT5_VARIABLE_BYTES", 1000)  # stands for 2 GiB: 3000 rows exceed it
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.mat"), "-q"]) == 0
    raw = (tmp_path / "e.mat").read_bytes()
    assert raw.startswith(b"MATLAB 7.3 MAT-file") and raw[512:520] == b"\x89HDF\r\n\x1a\n"
    with h5py.File(tmp_path / "e.mat", "r") as f:
        assert f["Fy_hat"].shape == (1, ref.shape[0])  # MATLAB's layout of an n x 1 column
        assert f["Fy_hat"].attrs["MATLAB_class"] == b"double"
        assert f["Fy_hat"][0].tobytes() == ref[:, 1].tobytes()
    # and the tool reads its own v7.3 and v5 .mat outputs as logs (simulate's output here)
    for limit in (1000, (1 << 31) - (1 << 16)):  # v7.3, then v5
        monkeypatch.setattr(table_writer, "MAT5_VARIABLE_BYTES", limit)
        out = tmp_path / f"sim{limit}.mat"
        assert main(["simulate", "paper", str(log), "-o", str(out), "-q"]) == 0
        a, b = logs.read_log(out), logs.read_log(log)
        assert a.U.tobytes() == b.U.tobytes() and a.t.tobytes() == b.t.tobytes()


def test_simulate_parquet_reads_back(tmp_path, log):
    out = tmp_path / "sim.parquet"
    assert main(["simulate", "paper", str(log), "-o", str(out), "-q"]) == 0
    a, b = logs.read_log(out), logs.read_log(log)
    assert a.U.tobytes() == b.U.tobytes()


def test_excitation_mat_is_from_workspace_ready(tmp_path):
    import scipy.io

    out = tmp_path / "q.mat"
    assert main(["excitation", "-o", str(out), "--profile", "step-y", "-q"]) == 0
    assert out.is_file()
    m = scipy.io.loadmat(out)
    u = m["step_y"]
    assert u.shape[1] == 3  # [t Uy Uz]: a From Workspace block's matrix, time in the first column
    np.testing.assert_array_equal(u[:, 0], m["t"][:, 0])
    np.testing.assert_array_equal(u[:, 1:], np.c_[m["Uy"], m["Uz"]])
    assert np.all(np.diff(u[:, 0]) > 0) and np.max(np.abs(u[:, 1])) == pytest.approx(5.0, abs=1e-12)  # the 5 V step
    ch = logs.read_log(out, required=("t", "Uy", "Uz"))
    assert ch.U.tobytes() == np.ascontiguousarray(u[:, 1:]).tobytes()


def test_unknown_output_extensions_refused(tmp_path, log, capsys):
    assert main(["excitation", "-o", str(tmp_path / "q.xyz"), "--profile", "step-y"]) != 0
    assert "unknown output extension '.xyz'" in capsys.readouterr().err
    assert not (tmp_path / "q.xyz").exists()  # no folder made
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.xlsx")]) != 0
    assert "unknown output extension '.xlsx'" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


def test_estimate_out_dir_writes_the_format_asked(tmp_path, log, monkeypatch, capsys):
    import h5py
    import pyarrow.parquet as pq
    import scipy.io

    from piezo_uio.logs import table_writer

    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.npy"), "-q"]) == 0
    ref = np.load(tmp_path / "e.npy")
    npy_log = tmp_path / "run2.npy"
    logs.write_npy(npy_log, [logs.read_log(log)])
    both = [str(log), str(npy_log)]
    assert main(["estimate", "paper", *both, "--out-dir", str(tmp_path / "d"), "-q"]) == 0  # the default: CSV
    assert sorted(os.listdir(tmp_path / "d")) == ["run.estimate.csv", "run2.estimate.csv"]
    for fmt in ("npy", "mat", "parquet"):
        d = tmp_path / fmt
        assert main(["estimate", "paper", *both, "--out-dir", str(d), "--format", fmt, "-q"]) == 0
        assert sorted(os.listdir(d)) == [f"run.estimate.{fmt}", f"run2.estimate.{fmt}"]
        p = d / f"run.estimate.{fmt}"
        if fmt == "npy":
            assert np.load(p).tobytes() == ref.tobytes()
        elif fmt == "mat":
            assert scipy.io.loadmat(p)["Fy_hat"][:, 0].tobytes() == ref[:, 1].tobytes()
        else:
            assert pq.read_table(p).column("Fy_hat").to_numpy().tobytes() == ref[:, 1].tobytes()
    # "input": each log's own format where the outputs have it, else CSV (an HDF5 log)
    h5_log = tmp_path / "run3.h5"
    ch = logs.read_log(log)
    with h5py.File(h5_log, "w") as f:
        for name, v in (("t", ch.t), ("Uy", ch.U[:, 0]), ("Uz", ch.U[:, 1]), ("y", ch.delta[:, 0]), ("z", ch.delta[:, 1])):
            f.create_dataset(name, data=v)
    d = tmp_path / "own"
    assert main(["estimate", "paper", *both, str(h5_log), "--out-dir", str(d), "--format", "input", "-q"]) == 0
    assert sorted(os.listdir(d)) == ["run.estimate.csv", "run2.estimate.npy", "run3.estimate.csv"]
    # the smoother's outputs too, and .mat beyond the v5 limit switches to v7.3
    monkeypatch.setattr(table_writer, "MAT5_VARIABLE_BYTES", 1000)  # stands for 2 GiB: 3000 rows exceed it
    d = tmp_path / "sm"
    assert main(["estimate", "paper", str(log), "--out-dir", str(d), "--format", "mat", "--smooth", "-q"]) == 0
    raw = (d / "run.smoothed.mat").read_bytes()
    assert raw.startswith(b"MATLAB 7.3 MAT-file") and raw[512:520] == b"\x89HDF\r\n\x1a\n"
    with h5py.File(d / "run.smoothed.mat", "r") as f:
        assert f["Fy_hat"].shape == (1, ref.shape[0]) and f["Fy_hat"].attrs["MATLAB_class"] == b"double"
    # refusals: a format -o does not take, an unknown one
    capsys.readouterr()
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "x.csv"), "--format", "npy"]) == 2
    assert "--format is for --out-dir" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["estimate", "paper", str(log), "--out-dir", str(tmp_path / "y"), "--format", "xlsx"])
    assert exc.value.code == 2 and "invalid choice: 'xlsx'" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "y").exists()


def test_format_choices_are_the_pipelines():
    from piezo_uio.cli import _parser
    from piezo_uio.pipeline.outputs import OUT_DIR_FORMATS, out_dir_format

    (est,) = [a for a in _parser()._actions if getattr(a, "choices", None) and "estimate" in a.choices]
    (fmt,) = [a for a in est.choices["estimate"]._actions if "--format" in a.option_strings]
    assert tuple(fmt.choices) == OUT_DIR_FORMATS  # (the parser spells them out to stay light at start-up)
    assert [out_dir_format(p, "input") for p in ("a.csv.gz", "a.mat", "a.MF4", "a.dat", "-", "a.pq")] == \
        ["csv", "mat", "csv", "csv", "csv", "parquet"]
    with pytest.raises(UsageError, match="--format: expected one of"):
        out_dir_format("a.csv", "xlsx")
