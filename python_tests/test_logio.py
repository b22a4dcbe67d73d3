"""Tests of piezo_uio.logs: log reading (CSV, .mat v5 / v7.3, .npy), checks, errors and writing."""

from __future__ import annotations

import gzip
import importlib.util
import logging
import os
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from piezo_uio import logs
from piezo_uio.errors import LogError

ROOT = Path(__file__).resolve().parents[1]
HEADER = "t,Uy,Uz,y,z"


def write(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def rows(n: int, ts: float = 1e-3, force: bool = False, start: float = 0.0) -> list[str]:
    out = []
    for k in range(n):
        t = start + k * ts
        vals = [repr(t), repr(0.5 + 0.01 * k), repr(-1.25 + 0.002 * k), repr(0.1 * k), repr(-0.3 * k)]
        if force:
            vals += [repr(0.25 * k), repr(-0.125 * k)]
        out.append(",".join(vals))
    return out


def csv_text(n: int = 10, **kw) -> str:
    header = HEADER + (",Fy,Fz" if kw.get("force") else "")
    return header + "\n" + "\n".join(rows(n, **kw)) + "\n"


def raises(path: Path, *parts: str, **kw) -> str:
    with pytest.raises(LogError) as info:
        logs.read_log(path, **kw)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(path) in msg
    for p in parts:
        assert p in msg, (p, msg)
    return msg


# ------------------------------------------------------------------------------------------- reading
def test_basic_csv_shapes_and_values(tmp_path):
    p = write(tmp_path / "a.csv", csv_text(10, force=True))
    with logs.open_log(p) as r:
        assert r.info.format == "csv"
        assert r.info.has_force
        assert r.info.sample_time == pytest.approx(1e-3)
        ch = r.read_all()
    assert ch.t.shape == (10,) and ch.U.shape == (10, 2) and ch.delta.shape == (10, 2) and ch.F.shape == (10, 2)
    assert ch.t.dtype == np.float64
    assert ch.first_row == 0
    assert list(ch.lines) == list(range(2, 12))
    assert ch.U[3, 0] == 0.5 + 0.03 and ch.delta[4, 1] == -0.3 * 4 and ch.F[2, 1] == -0.25
    assert r.info.n_samples == 10
    assert r.stats.n_samples == 10 and r.stats.n_invalid == 0
    assert r.warnings == []


def test_no_force_columns_gives_none(tmp_path):
    ch = logs.read_log(write(tmp_path / "a.csv", csv_text(5)))
    assert ch.F is None


def test_one_force_column_other_is_nan(tmp_path):
    text = "t,Uy,Uz,y,z,Fz\n" + "\n".join(r + ",1.5" for r in rows(4)) + "\n"
    ch = logs.read_log(write(tmp_path / "a.csv", text))
    assert np.isnan(ch.F[:, 0]).all() and (ch.F[:, 1] == 1.5).all()


def test_comments_before_and_after_header_blank_lines_bom_crlf(tmp_path):
    body = rows(6)
    text = ("\ufeff# exported by a script\n#\n\n" + HEADER + "\n# units: s, V, um\n" + body[0] + "\n\n"
            + body[1] + "\n# a comment in the middle\n" + "\n".join(body[2:]) + "\n# the end\n")
    ch = logs.read_log(write(tmp_path / "a.csv", text))
    ref = logs.read_log(write(tmp_path / "b.csv", csv_text(6)))
    np.testing.assert_array_equal(ch.t, ref.t)
    np.testing.assert_array_equal(ch.U, ref.U)
    assert list(ch.lines) == [6, 8, 10, 11, 12, 13]
    crlf = logs.read_log(write(tmp_path / "c.csv", text.replace("\n", "\r\n")))
    np.testing.assert_array_equal(crlf.delta, ref.delta)
    assert list(crlf.lines) == [6, 8, 10, 11, 12, 13]


def test_no_trailing_newline_spaces_quotes_and_extra_columns(tmp_path):
    text = 'note, t ,Uy,Uz,y,z,other\n"a", 0 ,1,2,3,4,x\nb,0.001,1, 2 ,"3",4,y'
    ch = logs.read_log(write(tmp_path / "a.csv", text))
    np.testing.assert_array_equal(ch.t, [0.0, 0.001])
    np.testing.assert_array_equal(ch.delta, [[3, 4], [3, 4]])


def test_semicolon_and_tab_delimiters(tmp_path):
    for d, name in ((";", "s.csv"), ("\t", "t.tsv")):
        text = csv_text(5).replace(",", d)
        ch = logs.read_log(write(tmp_path / name, text))
        assert ch.t.shape == (5,)


def test_nan_inf_empty_cells_are_invalid_samples_not_errors(tmp_path):
    text = (HEADER + ",Fy,Fz\n0,1,2,3,4,5,6\n0.001,nan,2,3,4,,6\n0.002,1,inf,3,4,5,6\n"
            "0.003,1,2,,4,5,-inf\n0.004,1,2,3,NaN,5,6\n0.005,1,2,3,4,5,6\n")
    with logs.open_log(write(tmp_path / "a.csv", text)) as r:
        ch = r.read_all()
    assert list(ch.valid) == [True, False, False, False, False, True]
    assert np.isnan(ch.U[1, 0]) and np.isposinf(ch.U[2, 1]) and np.isnan(ch.delta[3, 0])
    assert np.isnan(ch.F[1, 0]) and np.isneginf(ch.F[3, 1])
    assert r.stats.n_invalid == 4
    assert r.stats.non_finite == {"Uy": 1, "Uz": 1, "y": 1, "z": 1, "Fy": 1, "Fz": 1}


def test_voltage_beyond_10V_is_a_warning_not_an_error(tmp_path, caplog):
    text = HEADER + "\n0,1,2,3,4\n0.001,10.5,2,3,4\n0.002,1,-12,3,4\n0.003,-11,2,3,4\n"
    p = write(tmp_path / "a.csv", text)
    with caplog.at_level(logging.WARNING, logger="piezo_uio.logs.reader"):
        with logs.open_log(p) as r:
            r.read_all()
    assert r.stats.over_voltage == {"Uy": 2, "Uz": 1}
    assert r.stats.max_abs_voltage == {"Uy": 11.0, "Uz": 12.0}
    assert len(r.warnings) == 2
    assert "line 3" in r.warnings[0] and "Uy" in r.warnings[0] and str(p) in r.warnings[0]
    assert "line 4" in r.warnings[1] and "Uz" in r.warnings[1]
    assert any("10 V" in rec.getMessage() for rec in caplog.records)


def test_gzip_csv(tmp_path):
    p = tmp_path / "a.csv.gz"
    with gzip.open(p, "wt") as f:
        f.write(csv_text(20))
    ch = logs.read_log(p)
    ref = logs.read_log(write(tmp_path / "a.csv", csv_text(20)))
    np.testing.assert_array_equal(ch.U, ref.U)


# ----------------------------------------------------------------------------------- column mapping
def test_parse_column_map():
    assert logs.parse_column_map("y=disp_y,Uy=V1") == {"y": "disp_y", "Uy": "V1"}
    assert logs.parse_column_map(" y = disp y , Fz=F2 ") == {"y": "disp y", "Fz": "F2"}
    assert logs.parse_column_map("") == {} and logs.parse_column_map(None) == {}
    assert logs.parse_column_map({"z": "dz"}) == {"z": "dz"}


@pytest.mark.parametrize("text, part", [
    ("q=disp_y", "'q'"),
    ("y=a,y=b", "'y' is given twice"),
    ("y=a,z=a", "'a' is mapped twice"),
    ("y=", "'y='"),
    ("=a", "'=a'"),
    ("y=a,,z=b", "''"),
    ("y=a,", "''"),
    ("ya", "'ya'"),
    ("y=a=b", "'y=a=b'"),
])
def test_parse_column_map_errors(text, part):
    with pytest.raises(LogError) as info:
        logs.parse_column_map(text)
    assert part in str(info.value)


def test_column_mapping_is_applied(tmp_path):
    text = "time,V1,V2,disp_y,disp_z,y\n" + "\n".join(rows(5)) + "\n".replace("\n", "")
    text = "time,V1,V2,disp_y,disp_z,y\n" + "\n".join(r + ",99" for r in rows(5)) + "\n"
    p = write(tmp_path / "a.csv", text)
    ch = logs.read_log(p, columns="t=time,Uy=V1,Uz=V2,y=disp_y,z=disp_z")
    ref = logs.read_log(write(tmp_path / "b.csv", csv_text(5)))
    np.testing.assert_array_equal(ch.delta, ref.delta)
    with logs.open_log(p, columns={"t": "time", "Uy": "V1", "Uz": "V2", "y": "disp_y", "z": "disp_z"}) as r:
        assert r.info.columns["y"] == "disp_y"


def test_mapping_to_a_missing_column(tmp_path):
    p = write(tmp_path / "a.csv", csv_text(5))
    raises(p, "missing column", "V9 (for Uy)", "columns found", "'Uz'", columns="Uy=V9")
    raises(p, "Fy", columns="Fy=force")


# --------------------------------------------------------------------------------------- bad input
BAD = [
    ("missing", "t,Uy,y,z\n0,1,2,3\n", ["line 1", "missing column", "Uz", "columns found: 't', 'Uy', 'y', 'z'"]),
    ("nonnum", HEADER + "\n0,1,2,3,4\n0.001,1,2,abc,4\n", ["line 3", "column y", "'abc'"]),
    ("nonnum_t", HEADER + "\n0,1,2,3,4\n1e-3x,1,2,3,4\n", ["line 3", "column t", "'1e-3x'"]),
    ("space_only", HEADER + "\n0,1,2,3,4\n0.001,1, ,3,4\n", ["line 3", "column Uz", "' '"]),
    ("short", HEADER + "\n0,1,2,3,4\n0.001,1,2\n0.002,1,2,3,4\n", ["line 3", "short row", "expected 5", "found 3"]),
    ("long", HEADER + "\n0,1,2,3,4\n0.001,1,2,3,4,5\n", ["line 3", "expected 5", "found 6"]),
    ("empty", "", ["empty file"]),
    ("comments_only", "# nothing\n\n# here\n", ["empty file"]),
    ("header_only", "# c\n" + HEADER + "\n# c\n", ["no data rows", "line 2"]),
    ("backwards", HEADER + "\n0,1,2,3,4\n0.001,1,2,3,4\n0.0005,1,2,3,4\n", ["line 4", "column t", "backwards"]),
    ("repeat", HEADER + "\n0,1,2,3,4\n0.001,1,2,3,4\n0.001,1,2,3,4\n", ["line 4", "repeats", "line 3"]),
    ("t_nan", HEADER + "\n0,1,2,3,4\n0.001,1,2,3,4\nnan,1,2,3,4\n", ["line 4", "column t", "not finite"]),
    ("t_empty", HEADER + "\n0,1,2,3,4\n,1,2,3,4\n", ["line 3", "column t", "not finite"]),
    ("t_inf", HEADER + "\n0,1,2,3,4\ninf,1,2,3,4\n", ["line 3", "not finite"]),
    ("one_row", HEADER + "\n0,1,2,3,4\n", ["only 1 sample"]),
    ("binary", b"\x00\x01\x02\xff\xfe,\n\x00\x00", ["not a text CSV"]),
    ("dup_header", "t,Uy,Uz,y,z,y\n0,1,2,3,4,5\n0.001,1,2,3,4,5\n", ["column 'y' appears 2 times"]),
    ("gap", HEADER + "\n" + "\n".join(rows(5)) + "\n0.01,1,2,3,4\n", ["line 7", "sample interval", "gap"]),
]


@pytest.mark.parametrize("name, text, parts", BAD, ids=[b[0] for b in BAD])
def test_bad_input(tmp_path, name, text, parts):
    raises(write(tmp_path / f"{name}.csv", text), *parts)


def test_sample_time_mismatch_names_both_values(tmp_path):
    p = write(tmp_path / "a.csv", csv_text(50, ts=1e-3))
    msg = raises(p, "0.001 s", "0.00101 s", expected_ts=1.01e-3)
    assert "resample" in msg
    # within 0.1 %: accepted
    assert logs.read_log(p, expected_ts=1.0005e-3).t.shape == (50,)


def test_resample_onto_expected_grid(tmp_path):
    p = write(tmp_path / "a.csv", csv_text(11, ts=1e-3))
    with logs.open_log(p, expected_ts=5e-4, resample=True) as r:
        assert r.info.resampled and r.info.sample_time == 5e-4 and r.info.raw_sample_time == pytest.approx(1e-3)
        ch = r.read_all()
    assert ch.lines is None
    assert ch.t.shape == (21,)
    np.testing.assert_allclose(ch.t, np.arange(21) * 5e-4, rtol=0, atol=1e-15)
    ref = logs.read_log(p)
    np.testing.assert_array_equal(ch.U[::2], ref.U)  # grid points on samples copy them
    np.testing.assert_allclose(ch.U[1::2], 0.5 * (ref.U[:-1] + ref.U[1:]), rtol=1e-12)


def test_resample_streams_with_small_chunks(tmp_path):
    p = write(tmp_path / "a.csv", csv_text(400, ts=1e-3))
    whole = logs.read_log(p, expected_ts=3e-4, resample=True)
    with logs.open_log(p, expected_ts=3e-4, resample=True, chunk_size=7) as r:
        parts = list(r.iter_chunks())
    assert all(len(c) <= 7 for c in parts)
    np.testing.assert_array_equal(np.concatenate([c.t for c in parts]), whole.t)
    np.testing.assert_array_equal(np.concatenate([c.delta for c in parts]), whole.delta)
    r2 = logs.LogReader(p, expected_ts=3e-4, resample=True, chunk_size=5, _block_bytes=13)
    np.testing.assert_array_equal(r2.read_all().U, whole.U)


def test_resample_marks_gaps_and_invalid_neighbours_nan(tmp_path):
    lines = rows(10, ts=1e-3)
    lines = lines[:4] + lines[7:]  # a gap of 4 ms
    lines[1] = lines[1].split(",")[0] + ",nan,0,0,0"
    p = write(tmp_path / "a.csv", HEADER + "\n" + "\n".join(lines) + "\n")
    raises(p, "sample interval")  # without resampling the gap is an error
    ch = logs.read_log(p, expected_ts=1e-3, resample=True)
    assert ch.t.shape == (10,)
    assert list(ch.valid) == [True, False, True, True, False, False, False, True, True, True]


def test_ts_estimate_is_precise_with_quantised_absolute_time(tmp_path):
    t0 = 1.7e9  # absolute (unix) time stamps: each interval is quantised to 2.4e-7 s
    t = t0 + np.arange(5000) * 5e-5
    text = HEADER + "\n" + "\n".join(f"{float(x)!r},0,0,0,0" for x in t) + "\n"
    with logs.open_log(write(tmp_path / "a.csv", text), expected_ts=5e-5) as r:
        assert r.info.raw_sample_time == pytest.approx(5e-5, rel=1e-5)


def test_unknown_format_missing_file_directory(tmp_path):
    raises(write(tmp_path / "a.xlsx", b"PK\x03\x04junk"), "unknown log format", "'.xlsx'")
    raises(tmp_path / "nope.csv", "cannot open")
    with pytest.raises(LogError, match="directory"):
        logs.read_log(tmp_path)
    raises(write(tmp_path / "bad.npy", b"\x93NUMPY garbage"), "not a readable .npy")
    raises(write(tmp_path / "bad.mat", b"MATLAB 5.0 MAT-file garbage" + b"\0" * 200), "not a readable MATLAB")


def test_bad_arguments_are_value_errors(tmp_path):
    p = write(tmp_path / "a.csv", csv_text(5))
    with pytest.raises(ValueError):
        logs.open_log(p, chunk_size=0)
    with pytest.raises(ValueError):
        logs.open_log(p, expected_ts=-1.0)


# --------------------------------------------------------------------------- formats give one answer
def _reference_data(n=257, seed=3):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 5e-5 + 0.25
    cols = {"t": t, "Uy": rng.uniform(-9, 9, n), "Uz": rng.normal(0, 3, n), "y": rng.normal(0, 1e-3, n),
            "z": rng.normal(0, 100, n), "Fy": rng.normal(0, 1, n), "Fz": rng.normal(0, 1e-6, n)}
    cols["y"][17] = np.nan
    cols["Fz"][3] = np.inf
    return cols


def _write_csv(path, cols):
    names = list(cols)
    lines = [",".join(names)] + [",".join(repr(float(cols[c][k])) for c in names) for k in range(len(cols["t"]))]
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_mat73(path, cols, column_vectors=True):
    import h5py

    with h5py.File(path, "w", userblock_size=512) as f:
        for name, v in cols.items():
            # MATLAB stores an n x 1 column vector transposed, as a (1, n) dataset
            ds = f.create_dataset(name, data=v[None, :] if column_vectors else v[:, None])
            ds.attrs["MATLAB_class"] = np.bytes_("double")
    with open(path, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 .".ljust(116))
    return path


def test_csv_mat_v5_mat_v73_npy_give_identical_arrays(tmp_path):
    import scipy.io

    cols = _reference_data()
    csv_ch = logs.read_log(_write_csv(tmp_path / "a.csv", cols))
    p5 = tmp_path / "a5.mat"
    scipy.io.savemat(p5, {k: v[:, None] for k, v in cols.items()})  # column vectors
    p5r = tmp_path / "a5r.mat"
    scipy.io.savemat(p5r, dict(cols), oned_as="row")
    p5z = tmp_path / "a5z.mat"
    scipy.io.savemat(p5z, dict(cols), do_compression=True)
    p73 = _write_mat73(tmp_path / "a73.mat", cols)
    p73r = _write_mat73(tmp_path / "a73r.mat", cols, column_vectors=False)
    pn = tmp_path / "a.npy"
    logs.write_npy(pn, csv_ch)
    rs = np.empty(len(cols["t"]), dtype=[(k, "<f8") for k in cols])
    for k, v in cols.items():
        rs[k] = v
    ps = tmp_path / "s.npy"
    np.save(ps, rs)
    expect_fmt = {p5: "mat-v5", p5r: "mat-v5", p5z: "mat-v5", p73: "mat-v7.3", p73r: "mat-v7.3", pn: "npy", ps: "npy"}
    for p, fmt in expect_fmt.items():
        with logs.open_log(p, chunk_size=100) as r:
            assert r.info.format == fmt
            ch = r.read_all()
        for a, b in ((ch.t, csv_ch.t), (ch.U, csv_ch.U), (ch.delta, csv_ch.delta), (ch.F, csv_ch.F)):
            np.testing.assert_array_equal(a, b, err_msg=str(p))
            assert a.tobytes() == b.tobytes()  # bit for bit (NaN payload and -0.0 included)
    np.testing.assert_array_equal(csv_ch.U[:, 0], cols["Uy"])


def test_mat_v5_other_numeric_types_and_extra_variables(tmp_path):
    import scipy.io

    n = 9
    p = tmp_path / "m.mat"
    scipy.io.savemat(p, {"t": np.arange(n) * 0.5, "Uy": np.arange(n, dtype=np.int16), "Uz": np.ones(n, np.float32) / 3,
                         "y": np.arange(n, dtype=np.uint8), "z": np.zeros(n, bool), "note": "text",
                         "cfg": {"a": 1}, "cells": np.array([1, "x"], dtype=object)}, do_compression=True)
    ch = logs.read_log(p)
    np.testing.assert_array_equal(ch.U[:, 0], np.arange(n))
    np.testing.assert_array_equal(ch.U[:, 1], np.float32(1 / 3))
    assert ch.delta.dtype == np.float64 and ch.F is None


def test_mat_errors(tmp_path):
    import scipy.io

    cols = _reference_data(20)
    p = tmp_path / "m.mat"
    scipy.io.savemat(p, {k: v for k, v in cols.items() if k != "z"})
    msg = raises(p, "missing column", "z")
    assert "'Uy'" in msg
    bad = dict(cols)
    bad["y"] = bad["y"][:-1]
    scipy.io.savemat(p, bad)
    raises(p, "different lengths", "y (19)", "t (20)")
    bad = dict(cols)
    bad["Uz"] = "text"
    scipy.io.savemat(p, bad)
    raises(p, "'Uz'", "not a real numeric vector")
    bad = dict(cols)
    bad["Uz"] = np.ones((4, 5))
    scipy.io.savemat(p, bad)
    raises(p, "'Uz'", "not a vector")
    p73 = tmp_path / "m73.mat"
    c73 = dict(cols)
    c73["t"] = c73["t"][:10]
    _write_mat73(p73, c73)
    raises(p73, "different lengths")
    c73 = {k: v for k, v in cols.items() if k != "Uy"}
    _write_mat73(p73, c73)
    raises(p73, "missing column", "Uy")


def test_mat_time_errors_name_the_sample(tmp_path):
    import scipy.io

    cols = _reference_data(30)
    cols["t"] = cols["t"].copy()
    cols["t"][12] = cols["t"][11]
    p = tmp_path / "m.mat"
    scipy.io.savemat(p, cols)
    raises(p, "sample 13", "column t", "repeats")


def test_mat_column_mapping(tmp_path):
    import scipy.io

    cols = _reference_data(30)
    renamed = {("disp_y" if k == "y" else k): v for k, v in cols.items()}
    p = tmp_path / "m.mat"
    scipy.io.savemat(p, renamed)
    ch = logs.read_log(p, columns="y=disp_y")
    np.testing.assert_array_equal(ch.delta[:, 0], cols["y"])


def test_npy_layout_errors(tmp_path):
    p = tmp_path / "a.npy"
    np.save(p, np.zeros((10, 6)))
    raises(p, "(n, 5) or (n, 7)", "(10, 6)")
    np.save(p, np.zeros((10, 5)))
    raises(p, "missing signal(s) q (for y)", "data:1", columns="y=q")  # a plain array maps by column: data:k
    np.save(p, np.c_[np.arange(10) * 1e-3, np.zeros((10, 4))])
    assert logs.read_log(p).t.shape == (10,)


# ---------------------------------------------------------------------------------- chunked reading
def _messy_csv(n=120, bad_line=None):
    """Rows with comments and blank lines scattered, returned as (text, data line numbers)."""
    out = ["# header comment", HEADER]
    lines = []
    body = rows(n)
    for k, r in enumerate(body):
        if k % 7 == 3:
            out.append("# comment %d" % k)
        if k % 11 == 5:
            out.append("")
        if k % 13 == 2:
            r = r.split(",", 1)[0] + ",nan,," + r.split(",", 3)[3]
        out.append(r)
        lines.append(len(out))
    if bad_line is not None:
        out[bad_line - 1] = out[bad_line - 1] + ",extra"
    return "\n".join(out) + "\n", lines


@pytest.mark.parametrize("chunk_size", [1, 3, 7, 64, 1000, 10**6])
@pytest.mark.parametrize("block_bytes", [1, 5, 17, 64, 333, None])
def test_chunked_equals_whole(tmp_path, chunk_size, block_bytes):
    text, lines = _messy_csv()
    p = write(tmp_path / "a.csv", text)
    whole = logs.LogReader(p, chunk_size=10**7, _block_bytes=10**7).read_all()
    assert list(whole.lines) == lines
    r = logs.LogReader(p, chunk_size=chunk_size, _block_bytes=block_bytes)
    parts = list(r.iter_chunks())
    assert all(1 <= len(c) <= chunk_size for c in parts)
    assert [c.first_row for c in parts] == list(np.cumsum([0] + [len(c) for c in parts[:-1]]))
    for name in ("t", "U", "delta", "lines"):
        got = np.concatenate([getattr(c, name) for c in parts])
        np.testing.assert_array_equal(got, getattr(whole, name))
    assert r.stats.n_invalid == whole.valid.size - whole.valid.sum()


@pytest.mark.parametrize("block_bytes", [1, 9, 40, 100, 1000, None])
@pytest.mark.parametrize("chunk_size", [1, 4, 50, 10**6])
def test_error_line_is_right_whatever_the_chunking(tmp_path, block_bytes, chunk_size):
    n = 12_000  # beyond the sample-time window, so that the error is raised while streaming
    for bad in (5, 83, 12_010):
        text, lines = _messy_csv(n, bad_line=bad)
        p = write(tmp_path / f"a{bad}.csv", text)
        if block_bytes is not None and block_bytes <= 100 and bad > 1000:
            continue  # tiny blocks on a long file: slow and covered by the small cases
        with pytest.raises(LogError) as info:
            r = logs.LogReader(p, chunk_size=chunk_size, _block_bytes=block_bytes)
            for _ in r.iter_chunks():
                pass
        assert f"line {bad}:" in str(info.value), str(info.value)


def test_time_error_at_a_chunk_boundary(tmp_path):
    body = rows(30)
    body[20] = body[19].split(",")[0] + ",1,1,1,1"  # repeats the time of the line before
    text = HEADER + "\n" + "\n".join(body) + "\n"
    p = write(tmp_path / "a.csv", text)
    for cs, bb in ((1, 1), (20, 7), (21, 50), (5, None)):
        with pytest.raises(LogError, match="line 22, column t: time repeats"):
            logs.LogReader(p, chunk_size=cs, _block_bytes=bb).read_all()


def test_first_error_in_file_order_is_reported(tmp_path):
    body = rows(40)
    body[10] = body[10].split(",")[0] + ",1,2,3"  # short row, line 12
    body[5] = body[4]  # time repeats, line 7 (earlier)
    p = write(tmp_path / "a.csv", HEADER + "\n" + "\n".join(body) + "\n")
    for cs, bb in ((1, 1), (3, 30), (1000, None)):
        with pytest.raises(LogError, match="line 7"):
            logs.LogReader(p, chunk_size=cs, _block_bytes=bb).read_all()


def _load_tool():
    spec = importlib.util.spec_from_file_location("make_long_log", ROOT / "tools" / "make_long_log.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_streaming_a_long_csv_in_chunks(tmp_path):
    tool = _load_tool()
    p = tmp_path / "long.csv"
    n = 2_000_000
    tool.generate(str(p), n, "csv", 5e-5, False, [(10.0, 0.01)])
    size = p.stat().st_size
    cs = 100_000
    tracemalloc.start()
    try:
        total = 0
        with logs.open_log(p, chunk_size=cs, expected_ts=5e-5) as r:
            for ch in r.iter_chunks():
                assert len(ch) <= cs
                assert ch.first_row == total
                total += len(ch)
                del ch
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert total == n == r.stats.n_samples
    assert r.stats.n_invalid == 200  # the 10 ms NaN gap at 20 kHz
    # a few blocks (the byte buffer, two or three reused (rows, 7) parse buffers of 100 k rows: ~30 MB),
    # never the whole file (~110 MB of text, 112 MB as arrays)
    assert peak < size / 3, (peak, size)


def test_tool_writes_npy_and_benches(tmp_path, capsys):
    tool = _load_tool()
    p = tmp_path / "long.npy"
    assert tool.main(["--samples", "30000", "--format", "npy", "-o", str(p), "--force", "--bench"]) == 0
    out = capsys.readouterr().out
    assert "M samples/s" in out
    arr = np.load(p)
    assert arr.shape == (30000, 7)
    ch = logs.read_log(p)
    assert ch.F is not None and ch.t[1] == 5e-5


# ------------------------------------------------------------------------------------------ writing
def test_atomic_writer_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.csv"
    with pytest.raises(RuntimeError):
        with logs.AtomicWriter(target) as f:
            f.write("partial\n")
            raise RuntimeError("boom")
    assert not target.exists()
    assert os.listdir(tmp_path) == []
    target.write_text("old\n")
    with pytest.raises(KeyboardInterrupt):
        with logs.AtomicWriter(target, "wb") as f:
            f.write(b"new")
            raise KeyboardInterrupt
    assert target.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["out.csv"]
    with logs.AtomicWriter(target) as f:
        f.write("new\n")
    assert target.read_text() == "new\n"
    assert os.listdir(tmp_path) == ["out.csv"]


def test_atomic_writer_unwritable_directory_is_a_log_error(tmp_path):
    with pytest.raises(LogError, match="cannot write"):
        with logs.AtomicWriter(tmp_path / "no" / "such" / "dir.csv") as f:
            f.write("x")


def test_write_csv_atomic_failure_in_the_middle(tmp_path):
    target = tmp_path / "o.csv"

    def chunks():
        yield np.ones((3, 2))
        raise LogError("bad input found late")

    with pytest.raises(LogError):
        logs.write_csv_atomic(target, ["a", "b"], chunks())
    assert os.listdir(tmp_path) == []
    assert logs.write_csv_atomic(target, ["a", "b"], [np.ones((3, 2)), np.zeros((1, 2))]) == 4
    assert target.read_text().splitlines() == ["a,b", "1,1", "1,1", "1,1", "0,0"]


def test_estimate_writer_columns_and_values(tmp_path):
    rng = np.random.default_rng(0)
    n, nx = 1000, 12
    t = 3599.0 + np.arange(n) * 5e-5
    F = rng.normal(0, 5, (n, 2))
    d = rng.normal(0, 1e-3, (n, 2))
    x = rng.normal(0, 1, (n, nx)) * np.logspace(-12, 12, nx)
    valid = np.ones(n, bool)
    valid[[3, 500]] = False
    F[3] = np.nan
    x[500, 2] = np.inf
    p = tmp_path / "est.csv"
    with logs.EstimateWriter(p, nx, comments=["model: paper"]) as w:
        w.write(t[:400], F[:400], d[:400], x[:400], valid[:400])
        w.write(t[400:], F[400:], d[400:], x[400:], valid[400:], block_rows=77)
    text = p.read_text().splitlines()
    assert text[0] == "# model: paper"
    assert text[1].split(",") == logs.estimate_header(nx)
    assert text[1].startswith("t,Fy_hat,Fz_hat,y_hat,z_hat,x1,") and text[1].endswith(",x12,valid")
    back = np.array([[float(v) for v in line.split(",")] for line in text[2:]])
    assert back.shape == (n, 5 + nx + 1)
    np.testing.assert_allclose(back[:, 0], t, rtol=1e-12)
    np.testing.assert_allclose(back[:, 1:3], F, rtol=6e-9)
    np.testing.assert_allclose(back[:, 5:5 + nx], x, rtol=6e-9)
    assert list(np.flatnonzero(back[:, -1] == 0)) == [3, 500]


def test_estimate_writer_failure_leaves_no_file(tmp_path):
    p = tmp_path / "est.csv"
    with pytest.raises(LogError):
        with logs.EstimateWriter(p, 2) as w:
            w.write(np.zeros(3), np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)), np.ones(3))
            raise LogError("late error")
    assert os.listdir(tmp_path) == []


def test_format_csv_block_matches_printf_g():
    rng = np.random.default_rng(1)
    v = np.concatenate([rng.normal(0, 1, 2000) * 10.0 ** rng.integers(-300, 300, 2000),
                        [0.0, -0.0, 1.0, -1.0, 9.9999999995, 0.999999999951, 1e-310, 5e-324, 1.7976931348623157e308,
                         123456789.0, 1e100, 1e-100, np.nan, np.inf, -np.inf, 100.0, 0.1]])
    for digits in (1, 6, 9, 12, 15):
        text = logs.format_csv_block([v[:, None]], digits).decode()
        got = text.split("\n")[:-1]
        assert len(got) == v.size
        back = np.array([float(s) for s in got])
        ref = np.array([float("%.*g" % (digits, x)) for x in v])
        fin = np.isfinite(v)
        np.testing.assert_array_equal(np.isnan(back), np.isnan(v))
        np.testing.assert_array_equal(back[~fin & ~np.isnan(v)], v[~fin & ~np.isnan(v)])
        big = fin & (np.abs(v) > 1e-300) & (np.abs(v) < 1e307)
        np.testing.assert_allclose(back[big], ref[big], rtol=2 * 10.0 ** (1 - digits), atol=0)
        usual = (np.abs(v) >= 10.0 ** (digits - 22)) & (np.abs(v) < 1e22)  # where 10**s is exact
        # the shortest text of the rounded value has at most `digits` digits
        sig = [len(s.split("e")[0].lstrip("-").replace(".", "").strip("0")) for s in got]
        bad = [(s, x) for s, x, k, u in zip(got, v, sig, usual) if u and k > digits]
        assert not bad, bad[:5]
    with pytest.raises(ValueError):
        logs.format_csv_block([v[:, None]], 16)


def test_write_log_csv_is_exact_and_npy_roundtrip(tmp_path):
    cols = _reference_data(500)
    src = logs.read_log(_write_csv(tmp_path / "a.csv", cols))
    logs.write_log_csv(tmp_path / "b.csv", src)
    again = logs.read_log(tmp_path / "b.csv")
    assert again.U.tobytes() == src.U.tobytes() and again.F.tobytes() == src.F.tobytes()
    with logs.open_log(tmp_path / "a.csv", chunk_size=64) as r:
        logs.write_npy(tmp_path / "c.npy", r.iter_chunks())
    npy = logs.read_log(tmp_path / "c.npy")
    assert npy.delta.tobytes() == src.delta.tobytes()


# ----------------------------------------------------------------------------------------- progress
def test_progress_is_quiet_without_a_terminal():
    bar = logs.progress(100, "reading", quiet=False)  # pytest captures stderr: not a terminal
    assert bar.disable
    bar.update(10)
    bar.close()
    bar = logs.progress(100, "reading", quiet=True)
    assert bar.disable
    bar.close()


@pytest.mark.slow  # (six estimate runs in subprocesses; pytest --full runs it)
def test_bench_logs_tool_runs_every_case():
    """tools/bench_logs.py end to end on a small log (figures not checked: benchmarks print them; a timed
    test would fail on a slow shared machine)."""
    import json
    import subprocess
    import sys

    r = subprocess.run([sys.executable, str(ROOT / "tools" / "bench_logs.py"), "--samples", "20000", "--repeat", "1",
                        "--write-mb", "16", "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["samples"] == 20000 and len(res["cases"]) == 6
    assert all(c["msamples_per_s"] > 0 and c["peak_rss_mb"] > 0 for c in res["cases"].values())
